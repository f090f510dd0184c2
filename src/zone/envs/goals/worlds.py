"""The goal worlds a run names with ``--world``, in one table: what each is, how to build it, and
how to draw it.

- ``point-umaze``, ``point-spiral``: the point mass in Goal GAN's U-maze and spiral maze
  (``zone.envs.goals.point``, pure JAX).
- ``ant``, ``ant-maze``: the free Ant and the Ant in the U-maze (``zone.envs.goals.ant``), on
  native MuJoCo stepped on the host (``native``, the CPU default) or in MJX (``mjx``, compiled
  end to end: the GPU path).

The ants' modules load MuJoCo, so they are imported when an ant world is built, not here.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import numpy as np

from zone.envs.goals import maps

POINT_WORLDS = {"point-umaze": "u-maze", "point-spiral": "spiral"}
ANT_WORLDS = ("ant", "ant-maze")
NAMES = tuple(POINT_WORLDS) + ANT_WORLDS
BACKENDS = ("native", "mjx")


def task(name: str):
    """The task a world sets (``maps.GoalTask`` or ``ant.AntTask``): its goal box, eps, horizon,
    the coverage evaluation's episode length and rollouts per goal."""
    if name in POINT_WORLDS:
        return maps.POINT_TASKS[POINT_WORLDS[name]]
    if name in ANT_WORLDS:
        from zone.envs.goals.ant import ANT_TASKS
        return ANT_TASKS[name]
    raise ValueError(f"unknown goal world {name!r}; known: {', '.join(NAMES)}")


@functools.lru_cache(maxsize=None)
def make(name: str, horizon: int | None = None, *, backend: str = "native",
         wall_contacts: bool = True):
    """The world called ``name`` with episodes of ``horizon`` steps (None: the task's).

    backend: the ants' physics, ``native`` or ``mjx``; wall_contacts: the point's contacts with
    the walls (``point.PointMaze``). Each applies only to its kind of world.

    Built once per settings and shared: a world is stateless for its callers (pure functions;
    the native ants' host pool only caches), and an ant world costs a model compilation, a pool
    of threads and a forward pass, which every evaluation would otherwise pay again.
    """
    if name in POINT_WORLDS:
        from zone.envs.goals.point import PointMaze
        return PointMaze(maze=POINT_WORLDS[name], max_steps=horizon, wall_contacts=wall_contacts)
    ant_task = task(name)
    if horizon is not None:
        ant_task = dataclasses.replace(ant_task, horizon=horizon)
    if backend == "native":
        from zone.envs.goals.native import AntNative
        return AntNative(ant_task)
    if backend == "mjx":
        from zone.envs.goals.ant import AntMJX
        return AntMJX(ant_task)
    raise ValueError(f"unknown ant backend {backend!r}; known: {', '.join(BACKENDS)}")


@dataclass(frozen=True)
class Scene:
    """What a picture of a world shows: its wall boxes (W, 4) as (x_min, x_max, y_min, y_max),
    the drawn area's corners (2,) each, and the side of a coverage goal's square."""

    walls: np.ndarray
    low: tuple[float, float]
    high: tuple[float, float]
    coverage_cell: float


def scene(name: str) -> Scene:
    """The picture of world ``name``: a maze's walls and bounds, or the free Ant's goal box."""
    world_task = task(name)
    maze = POINT_WORLDS.get(name) or getattr(world_task, "maze", None)
    if maze is not None:
        layout = maps.get(maze)
        low, high = layout.bounds
        return Scene(walls=layout.wall_boxes(), low=tuple(low), high=tuple(high),
                     coverage_cell=layout.scale / maps.COVERAGE_SUBDIVISIONS)
    from zone.envs.goals.ant import FREE_COVERAGE_SPACING
    return Scene(walls=np.zeros((0, 4), np.float32), low=world_task.goal_low,
                 high=world_task.goal_high, coverage_cell=FREE_COVERAGE_SPACING)
