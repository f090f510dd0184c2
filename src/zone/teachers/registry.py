"""Every teacher zone trains, in one table: how to build it from a run's config, whether it
learns from a reward (so GRAD can pay it), whether it brings PAIRED's antagonist, which ZONE
variants apply to it, and which algorithm the report compares its variants with.

A new teacher is its module plus one entry here; the config's validation, the run factory
(``zone.run.factory``) and the report read this table and nothing else. A teacher of your own
needs no edit of zone: its module calls ``register(name, TeacherEntry(...))``, and the
environment variable ``ZONE_PLUGINS`` (module names or ``.py`` files, comma-separated) names the
modules zone imports when this table is first read, so that ``--algo name`` exists on the
command line, in sweeps and in the report (``docs/guides/own-teacher.md``).
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional

from zone.envs import catalog
from zone.teachers.base import Teacher
from zone.teachers.dr import DomainRandomisation
from zone.teachers.goalgan import GoalGAN
from zone.teachers.paired import PAIREDTeacher

ZONES = ("none", "reject", "grad", "reject+grad")
# Du et al.'s goal domains, where PAIRED's teacher is SAC.
DOMAINS = catalog.GOAL_DOMAINS


@dataclass(frozen=True)
class TeacherEntry:
    """build: ``TrainConfig -> Teacher``. learns: what it proposes follows its reward (a
    network trained on it, or a replay buffer ranked by it), so GRAD can pay it. log_norms: the
    diagnostics' gradient norms are computed by default (PAIRED's own update dwarfs their cost;
    a replay teacher's students' update does not). antagonist: the
    curriculum trains an antagonist and scores regret. zones: the ZONE variants that apply.
    base: the algorithm this one's variants are compared with (the report's probability of
    improvement). grad_mode: a GRAD reward combination the teacher always uses (GRAD-only).
    why_not: why the variants not in ``zones`` do not apply, for the one-line refusal.
    worlds: the worlds (``TrainConfig.world``) it proposes tasks for."""

    build: Callable[[Any], Teacher]
    learns: bool
    antagonist: bool
    zones: tuple[str, ...]
    base: str
    grad_mode: Optional[str] = None
    why_not: str = ""
    worlds: tuple[str, ...] = ("maze",)
    log_norms: bool = False


def _dr(config) -> Teacher:
    return DomainRandomisation(config.maze.height, config.maze.width, config.dr)


def _paired(config) -> Teacher:
    if config.is_domain_world:
        return _goal_sac(config)
    return PAIREDTeacher(config.maze.height, config.maze.width, config.paired)


def _goal_sac(config):
    """PAIRED's goal-emitting SAC teacher on a goal domain (``zone.teachers.goal_sac``)."""
    from zone.envs.domains import worlds  # the domains load only for the runs that use them
    from zone.teachers.goal_sac import GoalTeacher
    world = worlds.make(config.world, config.domains.horizon, config.domains.backend)
    state_dim = world.observation_space.shape[0] - len(world.goal_low)
    return GoalTeacher(config.goal_teacher, state_dim, world.goal_low, world.goal_high)


def _plr(config, robust: bool) -> Teacher:
    from zone.teachers.plr import PLRTeacher
    return PLRTeacher(config.maze.height, config.maze.width, config.num_levels, config.plr,
                      config.dr, robust=robust)


def _accel(config) -> Teacher:
    from zone.teachers.accel import ACCELTeacher
    return ACCELTeacher(config.maze.height, config.maze.width, config.num_levels, config.plr,
                        config.dr)


def _sfl(config) -> Teacher:
    from zone.teachers.sfl import SFLTeacher
    return SFLTeacher(config.maze.height, config.maze.width, config.num_levels, config.sfl,
                      config.dr)


def _goalgan(config) -> Teacher:
    if config.is_domain_world:
        from zone.envs.domains import worlds as domains
        from zone.teachers.domain_gan import DomainGAN
        world = domains.make(config.world, config.domains.horizon, config.domains.backend)
        return DomainGAN(config.domain_gan, world.goal_low, world.goal_high)
    from zone.envs.goals import worlds  # the goal worlds load only for the runs that use them
    task = worlds.task(config.world)
    return GoalGAN(config.gan, task.goal_low, task.goal_high)


TEACHERS: dict[str, TeacherEntry] = {
    "dr": TeacherEntry(build=_dr, learns=False, antagonist=False, zones=("none", "reject"),
                       base="dr", why_not="DR's teacher does not learn, so GRAD has nothing to reward"),
    "paired": TeacherEntry(build=_paired, learns=True, antagonist=True, zones=ZONES, base="paired",
                           worlds=("maze",) + DOMAINS, log_norms=True),
    "grad-only": TeacherEntry(build=_paired, learns=True, antagonist=True, zones=("none", "reject"),
                              base="paired", grad_mode="grad_only",
                              why_not="GRAD-only already pays the teacher GRAD alone",
                              worlds=("maze",) + DOMAINS, log_norms=True),
    "goalgan": TeacherEntry(build=_goalgan, learns=False, antagonist=False,
                            zones=("none", "reject"), base="goalgan",
                            why_not="Goal GAN's teacher learns from labels, not a reward, so GRAD "
                                    "has nothing to reward",
                            worlds=catalog.GOAL_WORLDS + DOMAINS),
    # The replay teachers: GRAD enters their level scores (zone.teachers.plr).
    "plr": TeacherEntry(build=lambda config: _plr(config, robust=False), learns=True,
                        antagonist=False, zones=ZONES, base="plr"),
    "robust-plr": TeacherEntry(build=lambda config: _plr(config, robust=True), learns=True,
                               antagonist=False, zones=ZONES, base="robust-plr"),
    "accel": TeacherEntry(build=_accel, learns=True, antagonist=False, zones=ZONES, base="accel"),
    "sfl": TeacherEntry(build=_sfl, learns=True, antagonist=False, zones=ZONES, base="sfl"),
}
PLUGINS_VARIABLE = "ZONE_PLUGINS"


def register(name: str, teacher: TeacherEntry) -> None:
    """Adds a teacher to the table under ``--algo name`` (from a module ``ZONE_PLUGINS`` names,
    so that it is in the table before the config reads it). A name already taken stops."""
    if name in TEACHERS:
        raise ValueError(f"--algo {name} is already a teacher; choose another name")
    if not set(teacher.zones) <= set(ZONES) or "none" not in teacher.zones:
        raise ValueError(f"teacher {name!r}: zones must include 'none' and be among "
                         f"{', '.join(ZONES)}, got {teacher.zones}")
    TEACHERS[name] = teacher


def _load_plugins(names: str) -> None:
    """Imports each module of ``ZONE_PLUGINS``: a module name, or the path of a ``.py`` file."""
    for name in filter(None, (n.strip() for n in names.split(","))):
        try:
            if name.endswith(".py"):
                path = Path(name).resolve()
                spec = importlib.util.spec_from_file_location(f"zone_plugin_{path.stem}", path)
                if spec is None or not path.is_file():
                    raise FileNotFoundError(f"no such file {path}")
                module = importlib.util.module_from_spec(spec)
                sys.modules[spec.name] = module
                spec.loader.exec_module(module)
            else:
                importlib.import_module(name)
        except (ImportError, OSError) as err:
            raise ImportError(f"{PLUGINS_VARIABLE}: cannot import {name!r}: {err}") from None


_load_plugins(os.environ.get(PLUGINS_VARIABLE, ""))
ALGOS = tuple(TEACHERS)


def entry(algo: str) -> TeacherEntry:
    """The table's entry for ``algo``; an unknown name stops with the known ones."""
    if algo not in TEACHERS:
        raise ValueError(f"unknown algo {algo!r}; expected one of {', '.join(TEACHERS)}")
    return TEACHERS[algo]
