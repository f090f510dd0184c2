"""A world of one's own: the maze on ice. Each step, with probability ``slip`` the agent's action
is replaced by one drawn uniformly, so a plan must survive mistakes. Its tasks are the maze's
levels, so every maze teacher (DR, PAIRED, the replay teachers) proposes them, and its
observations are the maze's, so the maze's students read them.

Train DR on it from the command line, with no edit of zone:

    ZONE_PLUGINS=examples/slippery_maze.py zone train --algo dr --world slippery-maze
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from zone.envs import catalog
from zone.envs.maze.env import Maze
from zone.envs.maze.level import Level

SLIP = 0.2   # the chance that a step's action is replaced by a random one


@dataclass(frozen=True)   # frozen: equal worlds hash equal, so a world can be a static argument
class SlipperyMaze:
    """The world protocol (``zone.envs.base.World``) over the maze's levels, states and
    observations: the maze does everything but choose the action."""

    maze: Maze
    slip: float = SLIP

    @property
    def observation_space(self):
        return self.maze.observation_space

    @property
    def action_space(self):
        return self.maze.action_space

    def example_observation(self):
        return self.maze.example_observation()

    def reset_to_level(self, key: jax.Array, level: Level):
        return self.maze.reset_to_level(key, level)

    def restart(self, key: jax.Array, state):
        return self.maze.restart(key, state)

    def step(self, key: jax.Array, state, action: jax.Array):
        slip_key, random_key, step_key = jax.random.split(key, 3)
        slipped = jax.random.bernoulli(slip_key, self.slip)
        random_action = jax.random.randint(random_key, jnp.shape(action), 0, self.action_space.n)
        return self.maze.step(step_key, state, jnp.where(slipped, random_action, action))

    def task_metrics(self, levels: Level) -> dict:
        return self.maze.task_metrics(levels)


catalog.register_maze_world("slippery-maze", lambda config, max_steps: SlipperyMaze(
    Maze(max_steps=max_steps, view_size=config.maze.view_size)))
