"""A teacher of one's own: a dial on the maze's wall density, turned by the student's success.

Every cell is a wall with probability ``density``; the goal and the agent go on two distinct free
cells, the agent facing a random way. After each update the teacher moves the dial towards the
density at which the student solves about half its levels: up when it solves more, down when
less. It learns from its reward (each level's success), so GRAD can pay it; with REJECT it sees
only the levels in the zone.

Train it from the command line, with no edit of zone:

    ZONE_PLUGINS=examples/wall_dial.py zone train --algo wall-dial --zone reject
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from zone.envs.maze.level import Level
from zone.teachers.registry import TeacherEntry, register

TARGET_SUCCESS = 0.5    # the success the dial aims the student at
STEP = 0.05             # how far one update turns the dial per unit of success off the target
START, LOWEST, HIGHEST = 0.1, 0.0, 0.6   # the dial's start and range (densities)


class WallDial:
    """The teacher protocol of the maze's loop (``zone.teachers.base.Teacher``)."""

    def __init__(self, height: int, width: int):
        self.height, self.width = height, width

    def init(self, key: jax.Array) -> jax.Array:
        return jnp.asarray(START, jnp.float32)      # the state: the density, a scalar

    def propose(self, key: jax.Array, density: jax.Array, n: int) -> tuple[Level, None]:
        return jax.vmap(self._level, in_axes=(0, None))(jax.random.split(key, n), density), None

    def _level(self, key: jax.Array, density: jax.Array) -> Level:
        wall_key, room_key, goal_key, agent_key, direction_key = jax.random.split(key, 5)
        cells = self.height * self.width
        walls = jax.random.bernoulli(wall_key, density, (cells,))
        # Two distinct cells kept free, so that the goal and the agent always fit.
        first, offset = jax.random.randint(room_key, (2,), 0, jnp.array([cells, cells - 1]))
        walls = walls.at[first].set(False).at[(first + 1 + offset) % cells].set(False)
        free = jnp.where(walls, -jnp.inf, 0.0)
        goal = jax.random.categorical(goal_key, free)
        agent = jax.random.categorical(agent_key, free.at[goal].set(-jnp.inf))
        return Level(wall_map=walls.reshape(self.height, self.width), goal_pos=self._xy(goal),
                     agent_pos=self._xy(agent),
                     agent_dir=jax.random.randint(direction_key, (), 0, 4, jnp.int32))

    def _xy(self, cell: jax.Array) -> jax.Array:
        return jnp.stack([cell % self.width, cell // self.width]).astype(jnp.int32)

    def reward(self, scores, proposal) -> jax.Array:
        """Each level's success rate (K,); GRAD adds the student's gradient norm to it."""
        return scores.protagonist.solve_rate

    def update(self, key, density, proposal, scores) -> tuple[jax.Array, dict]:
        """Turn the dial by the reward of the levels the teacher learns from (REJECT's kept ones
        where it filters the teacher): their success, plus the gradient norm with GRAD."""
        mask = scores.teacher_mask.astype(jnp.float32)
        reward = (scores.teacher_reward * mask).sum() / jnp.maximum(mask.sum(), 1.0)
        density = jnp.clip(density + STEP * (reward - TARGET_SUCCESS), LOWEST, HIGHEST)
        return density, {"wall_density": density, "reward_seen": reward}


register("wall-dial", TeacherEntry(
    build=lambda config: WallDial(config.maze.height, config.maze.width),
    learns=True, antagonist=False, zones=("none", "reject", "grad", "reject+grad"),
    base="wall-dial"))
