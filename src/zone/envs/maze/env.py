"""The student's world: MiniGrid's maze navigation, as pure JAX functions.

The rules are MiniGrid's (Farama ``minigrid``, the environment PAIRED and its successors use),
and a test drives both side by side:

- 7 actions; only left, right and forward act (pickup, drop, toggle and done change nothing).
- Forward moves into a free cell or onto the goal; a wall blocks it.
- Reaching the goal ends the episode with reward ``1 - 0.9 * t / max_steps``, ``t`` counted from
  1; the episode is cut at ``max_steps`` with reward 0.
- The observation is the egocentric ``view x view`` window with the agent at the bottom centre
  facing up, walls see-through, cells beyond the border seen as walls, encoded as MiniGrid's
  (object, colour, state) triple and indexed ``image[x, y, channel]`` exactly as MiniGrid
  returns it. The agent's own cell reads as empty, as in MiniGrid.

``step`` returns the state the step reached, also when it ends the episode; ``restart``
begins the level again (MiniGrid's auto-reset, which rollouts apply through
``zone.envs.base.with_new_episodes``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from zone.envs.base import Box, Discrete
from zone.envs.maze.level import Level
from zone.envs.maze.rules import (DIR_TO_VEC, EMPTY, GOAL, GOAL_REWARD_DECAY, NUM_ACTIONS,
                                  NUM_DIRECTIONS, OBJECT_COLOUR, WALL, Actions)
from zone.envs.maze.solver import level_metrics


@struct.dataclass
class Observation:
    """image: (view, view, 3) uint8, indexed [x, y, channel]; agent_dir: () int32."""

    image: jax.Array
    agent_dir: jax.Array


@struct.dataclass
class State:
    """The world state. ``grid`` holds object ids of the whole level, walled and padded."""

    level: Level
    grid: jax.Array
    agent_pos: jax.Array
    agent_dir: jax.Array
    time: jax.Array


class Maze:
    """The maze world for a fixed view size and episode limit (any grid size).

    Args:
        max_steps: the episode limit (PAIRED: 250 on training levels, 2 * size**2 on held-out).
        view_size: the side of the agent's square view (odd).
    """

    def __init__(self, max_steps: int = 250, view_size: int = 5):
        if view_size % 2 != 1:
            raise ValueError(f"view_size must be odd, got {view_size}")
        self.max_steps = max_steps
        self.view_size = view_size
        # Enough padding that every view window stays inside the padded grid.
        self.pad = view_size
        centre = view_size // 2
        vx, vy = jnp.meshgrid(jnp.arange(view_size), jnp.arange(view_size), indexing="ij")
        # View cell (vx, vy) lies `right` cells to the agent's right and `ahead` cells ahead.
        self._view_right = vx - centre
        self._view_ahead = view_size - 1 - vy
        self._agent_view_cell = (centre, view_size - 1)
        self.action_space = Discrete(NUM_ACTIONS)
        self._settings = (max_steps, view_size)
        self.observation_space = Observation(image=Box((view_size, view_size, 3), 0, 255),
                                             agent_dir=Discrete(NUM_DIRECTIONS))

    def __eq__(self, other) -> bool:
        return isinstance(other, Maze) and self._settings == other._settings

    def __hash__(self) -> int:
        # Equal settings give the same functions, so compiled programs can be shared.
        return hash(self._settings)

    def example_observation(self) -> Observation:
        """A zero observation with the world's shapes and dtypes (for network initialisation)."""
        return Observation(image=jnp.zeros((self.view_size, self.view_size, 3), jnp.uint8),
                           agent_dir=jnp.zeros((), jnp.int32))

    def task_metrics(self, levels: Level) -> dict:
        """Wall share, solvable share and mean shortest path of a batch of levels."""
        return level_metrics(levels)

    def _padded_grid(self, level: Level) -> jax.Array:
        interior = jnp.where(level.wall_map, WALL, EMPTY).astype(jnp.uint8)
        interior = interior.at[level.goal_pos[1], level.goal_pos[0]].set(GOAL)
        # The level's own border and everything beyond it read as walls, as in MiniGrid.
        return jnp.pad(interior, self.pad, constant_values=WALL)

    def observe(self, state: State) -> Observation:
        forward = DIR_TO_VEC[state.agent_dir]
        right = DIR_TO_VEC[(state.agent_dir + 1) % NUM_DIRECTIONS]
        x = state.agent_pos[0] + self.pad + self._view_right * right[0] + self._view_ahead * forward[0]
        y = state.agent_pos[1] + self.pad + self._view_right * right[1] + self._view_ahead * forward[1]
        objects = state.grid[y, x].at[self._agent_view_cell].set(EMPTY)
        image = jnp.stack(
            [objects, OBJECT_COLOUR[objects], jnp.zeros_like(objects)], axis=-1
        )
        return Observation(image=image, agent_dir=state.agent_dir)

    def reset_to_level(self, key: jax.Array, level: Level) -> tuple[Observation, State]:
        """Starts an episode on ``level``. ``key`` is unused: the level fixes everything."""
        del key
        state = State(
            level=level,
            grid=self._padded_grid(level),
            agent_pos=level.agent_pos.astype(jnp.int32),
            agent_dir=level.agent_dir.astype(jnp.int32),
            time=jnp.zeros((), jnp.int32),
        )
        return self.observe(state), state

    def restart(self, key: jax.Array, state: State) -> tuple[Observation, State]:
        """A new episode on the level ``state`` is playing (the grid is kept, not rebuilt)."""
        del key
        level = state.level
        state = state.replace(agent_pos=level.agent_pos.astype(jnp.int32),
                              agent_dir=level.agent_dir.astype(jnp.int32),
                              time=jnp.zeros((), jnp.int32))
        return self.observe(state), state

    def step(self, key: jax.Array, state: State, action: jax.Array):
        """One step. The episode ends on the goal or at the time limit.

        Returns:
            (obs, state, reward, done, info): ``reward`` float32, ``done`` bool, and ``info`` a
            dict with ``solved`` (the goal was reached) and ``truncated`` (the time limit ended
            it without reaching the goal).
        """
        del key
        ahead = state.agent_pos + DIR_TO_VEC[state.agent_dir]
        ahead_object = state.grid[ahead[1] + self.pad, ahead[0] + self.pad]
        moves = (action == Actions.FORWARD) & (ahead_object != WALL)
        turn = jnp.where(action == Actions.LEFT, -1, jnp.where(action == Actions.RIGHT, 1, 0))
        time = state.time + 1
        solved = moves & (ahead_object == GOAL)
        truncated = ~solved & (time >= self.max_steps)
        done = solved | truncated
        reward = jnp.where(solved, 1.0 - GOAL_REWARD_DECAY * time / self.max_steps, 0.0)

        state = state.replace(
            agent_pos=jnp.where(moves, ahead, state.agent_pos),
            agent_dir=(state.agent_dir + turn) % NUM_DIRECTIONS,
            time=time,
        )
        info = {"solved": solved, "truncated": truncated}
        return self.observe(state), state, reward.astype(jnp.float32), done, info
