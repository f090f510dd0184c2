"""Every world a run names with ``--world``, by family, in one table that the teacher registry,
the config and the report read (each family's own table holds how to build and draw its worlds):

- ``maze``: the MiniGrid maze (``zone.envs.maze``), for the on-policy loop;
- the goal worlds (``zone.envs.goals.worlds``): the point mazes and the ants of rllab's Goal GAN,
  for the goal-list loop;
- the goal domains (``zone.envs.domains.worlds``): CuSP's dm_control domains with SAC students,
  for the off-policy goal loop (PAIRED) and the goal-round loop (Goal GAN).

A world of one's own whose tasks are maze levels joins the maze's family with
``register_maze_world`` (from a module ``ZONE_PLUGINS`` names: ``zone.teachers.registry``), so
that every maze teacher proposes its tasks and the on-policy loop trains on it.
"""

from __future__ import annotations

from typing import Any, Callable

from zone.envs.domains import worlds as domain_worlds
from zone.envs.goals import worlds as goal_worlds

MAZE: tuple[str, ...] = ("maze",)
GOAL_WORLDS: tuple[str, ...] = goal_worlds.NAMES
GOAL_DOMAINS: tuple[str, ...] = domain_worlds.NAMES
WORLDS: tuple[str, ...] = MAZE + GOAL_WORLDS + GOAL_DOMAINS

# Worlds of one's own in the maze's family: name -> build(config, max_steps) -> the world.
MAZE_BUILDERS: dict[str, Callable[[Any, int], Any]] = {}


def register_maze_world(name: str, build: Callable[[Any, int], Any]) -> None:
    """Adds a world whose tasks are maze levels (``zone.envs.maze.Level``) under
    ``--world name``: ``build(config, max_steps)`` returns it (``zone.envs.base.World`` with
    ``reset_to_level(key, level)`` and ``task_metrics(levels)``, observations the maze
    students read). A name already taken stops."""
    global MAZE, WORLDS
    if name in WORLDS:
        raise ValueError(f"--world {name} is already a world; choose another name")
    MAZE_BUILDERS[name] = build
    MAZE = MAZE + (name,)
    WORLDS = MAZE + GOAL_WORLDS + GOAL_DOMAINS
