"""Every world a run names with ``--world``, by family, in one table that the teacher registry,
the config and the report read (each family's own table holds how to build and draw its worlds):

- ``maze``: the MiniGrid maze (``zone.envs.maze``), for the on-policy loop;
- the goal worlds (``zone.envs.goals.worlds``): the point mazes and the ants of rllab's Goal GAN,
  for the goal-list loop;
- the goal domains (``zone.envs.domains.worlds``): CuSP's dm_control domains with SAC students,
  for the off-policy goal loop (PAIRED) and the goal-round loop (Goal GAN).
"""

from __future__ import annotations

from zone.envs.domains import worlds as domain_worlds
from zone.envs.goals import worlds as goal_worlds

MAZE = ("maze",)
GOAL_WORLDS: tuple[str, ...] = goal_worlds.NAMES
GOAL_DOMAINS: tuple[str, ...] = domain_worlds.NAMES
WORLDS: tuple[str, ...] = MAZE + GOAL_WORLDS + GOAL_DOMAINS
