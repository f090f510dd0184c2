"""The level editor's rules: how a sequence of cell choices becomes a level.

This is PAIRED's "GoalLast" adversary episode (ucl-dark/paired): ``num_walls`` steps each place a
wall on the chosen interior cell (choosing a wall cell again changes nothing), the next step
places the goal (clearing a wall there), the last places the agent (clearing a wall there; if
the chosen cell holds the goal, the agent goes to a uniformly random free cell instead). The
agent's start direction is uniformly random. Cells are indexed ``x + y * width`` over the
interior. Domain randomisation and the PAIRED teacher both build their levels with these rules.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from zone.envs.maze.level import Level
from zone.envs.maze.env import NUM_DIRECTIONS

# Marks the goal and agent as not yet placed.
UNPLACED = -1


@struct.dataclass
class EditorState:
    """wall_map (H, W) bool; goal_pos, agent_pos (2,) int32 or UNPLACED; agent_dir, time () int32."""

    wall_map: jax.Array
    goal_pos: jax.Array
    agent_pos: jax.Array
    agent_dir: jax.Array
    time: jax.Array


class Editor:
    """The editor for an ``height x width`` interior and ``num_walls`` wall placements."""

    def __init__(self, height: int = 13, width: int = 13, num_walls: int = 50):
        self.height, self.width, self.num_walls = height, width, num_walls
        self.num_cells = height * width
        self.num_steps = num_walls + 2

    def cell_xy(self, cell: jax.Array) -> jax.Array:
        """Cell index -> (x, y) int32."""
        return jnp.stack([cell % self.width, cell // self.width]).astype(jnp.int32)

    def reset(self, key: jax.Array) -> EditorState:
        """An empty interior; the start direction is drawn now, as the reference does."""
        return EditorState(
            wall_map=jnp.zeros((self.height, self.width), jnp.bool_),
            goal_pos=jnp.full((2,), UNPLACED, jnp.int32),
            agent_pos=jnp.full((2,), UNPLACED, jnp.int32),
            agent_dir=jax.random.randint(key, (), 0, NUM_DIRECTIONS, jnp.int32),
            time=jnp.zeros((), jnp.int32),
        )

    def step(self, key: jax.Array, state: EditorState, cell: jax.Array) -> EditorState:
        """Applies the placement for this step's ``cell``."""
        x, y = self.cell_xy(cell)
        t = state.time
        is_wall_step = t < self.num_walls
        is_goal_step = t == self.num_walls
        is_agent_step = t == self.num_walls + 1

        wall_here = state.wall_map[y, x]
        clear_here = is_goal_step | is_agent_step
        wall_map = state.wall_map.at[y, x].set(
            jnp.where(is_wall_step, True, jnp.where(clear_here, False, wall_here))
        )
        goal_pos = jnp.where(is_goal_step, jnp.stack([x, y]), state.goal_pos)

        on_goal = jnp.all(jnp.stack([x, y]) == goal_pos)
        free = ~wall_map
        free = free.at[goal_pos[1], goal_pos[0]].set(False)
        random_cell = jax.random.categorical(key, jnp.where(free.reshape(-1), 0.0, -jnp.inf))
        agent_xy = jnp.where(on_goal, self.cell_xy(random_cell), jnp.stack([x, y]))
        agent_pos = jnp.where(is_agent_step, agent_xy, state.agent_pos)
        return state.replace(wall_map=wall_map, goal_pos=goal_pos, agent_pos=agent_pos, time=t + 1)

    def build(self, key: jax.Array, cells: jax.Array) -> Level:
        """Plays a whole episode of ``num_steps`` cell choices and returns the level."""
        reset_key, step_key = jax.random.split(key)
        state = self.reset(reset_key)

        def body(state, inputs):
            k, cell = inputs
            return self.step(k, state, cell), None

        keys = jax.random.split(step_key, self.num_steps)
        state, _ = jax.lax.scan(body, state, (keys, cells))
        return to_level(state)


def to_level(state: EditorState) -> Level:
    """The level an editor episode has written (goal and agent must be placed)."""
    return Level(
        wall_map=state.wall_map,
        goal_pos=state.goal_pos,
        agent_pos=state.agent_pos,
        agent_dir=state.agent_dir,
    )
