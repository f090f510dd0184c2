"""The goal domains a run names with ``--world`` (Du et al. 2022's, yuqingd/cusp), in one table:
how to build each and how to draw it.

- ``point-mass``: dm_control's point mass (``zone.envs.domains.point_mass``, pure JAX);
- ``walker``: dm_control's planar walker (``zone.envs.domains.walker``, native MuJoCo);
- ``reach``, ``toss``: dm_control's manipulator with the ball in the grasp
  (``zone.envs.domains.manipulator``, native MuJoCo).

The MuJoCo domains load their models when built, so their modules are imported then.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

NAMES = ("point-mass", "walker", "reach", "toss")


BACKENDS = ("native", "mjx")
# The domains with an MJX world besides the native one.
MJX_DOMAINS = ("walker",)


@functools.lru_cache(maxsize=None)
def make(name: str, horizon: int | None = None, backend: str = "native"):
    """The domain called ``name`` with episodes of ``horizon`` steps (None: the domain's), its
    MuJoCo physics native (the CPU default) or, for the walker, in MJX (``backend="mjx"``, the
    GPU path; the point mass is pure JAX either way).

    Built once per settings and shared (a MuJoCo domain costs a model compilation and a pool of
    threads; its functions are pure, the pool only caches)."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown domain backend {backend!r}; known: {', '.join(BACKENDS)}")
    if backend == "mjx" and name not in MJX_DOMAINS + ("point-mass",):
        raise ValueError(f"--domains.backend mjx: {name} has no MJX world (only "
                         f"{', '.join(MJX_DOMAINS)}); use native")
    if name == "point-mass":
        from zone.envs.domains.point_mass import PointMassDomain
        return PointMassDomain(horizon=horizon)
    if name == "walker":
        import dataclasses

        from zone.envs.domains.walker import WalkerDomain, WalkerTask
        task = WalkerTask() if horizon is None else dataclasses.replace(WalkerTask(),
                                                                        horizon=horizon)
        if backend == "mjx":
            from zone.envs.domains.walker_mjx import WalkerMJX
            return WalkerMJX(task)
        return WalkerDomain(task)
    if name in ("reach", "toss"):
        from zone.envs.domains import manipulator
        return manipulator.make(name, horizon)
    raise ValueError(f"unknown goal domain {name!r}; known: {', '.join(NAMES)}")


@dataclass(frozen=True)
class DomainScene:
    """What a picture of a domain shows, in goal coordinates: the teacher's box, the
    out-of-domain test regions as boxes ((low, high) each), the fixed test goals, and the drawn
    area; ``axes`` names the two goal coordinates."""

    box: tuple[tuple[float, float], tuple[float, float]]
    test_regions: tuple[tuple[tuple[float, float], tuple[float, float]], ...]
    fixed_goals: tuple[tuple[float, float], ...]
    low: tuple[float, float]
    high: tuple[float, float]
    axes: tuple[str, str]


def _bands(box_low, box_high, full_low, full_high):
    """CuSP's left, right and top out-of-domain bands around a box inside a full space."""
    (bx0, bz0), (bx1, bz1), (fx0, _), (fx1, fz1) = box_low, box_high, full_low, full_high
    return (((fx0, bz0), (bx0, bz1)), ((bx1, bz0), (fx1, bz1)), ((bx0, bz1), (bx1, fz1)))


def scene(name: str) -> DomainScene:
    """The picture of domain ``name``."""
    if name == "point-mass":
        from zone.envs.domains import point_mass as pm
        low, high = pm.TEST_GOAL_MAGNITUDE
        corners = tuple(((sx * high if sx < 0 else sx * low, sy * high if sy < 0 else sy * low),
                         (sx * low if sx < 0 else sx * high, sy * low if sy < 0 else sy * high))
                        for sx in (-1, 1) for sy in (-1, 1))
        bound = pm.GOAL_BOUND
        return DomainScene(box=((-bound, -bound), (bound, bound)), test_regions=corners,
                           fixed_goals=(), low=(-high, -high), high=(high, high), axes=("x", "y"))
    if name == "walker":
        from zone.envs.domains.walker import WalkerTask
        task = WalkerTask()
        return DomainScene(box=(task.goal_low, task.goal_high),
                           test_regions=((task.test_low, task.test_high),),
                           fixed_goals=task.test_cases,
                           low=(task.goal_low[0], task.goal_low[1]),
                           high=(task.test_high[0], task.test_high[1]), axes=("x", "z"))
    if name in ("reach", "toss"):
        from zone.envs.domains import manipulator
        task = manipulator.TASKS[name]
        return DomainScene(box=(task.goal_low, task.goal_high),
                           test_regions=_bands(task.goal_low, task.goal_high, task.full_low,
                                               task.full_high),
                           fixed_goals=task.fixed_test_goals, low=task.full_low,
                           high=task.full_high, axes=("x", "z"))
    raise ValueError(f"unknown goal domain {name!r}; known: {', '.join(NAMES)}")
