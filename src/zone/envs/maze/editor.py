"""The level editor's rules: how a sequence of cell choices becomes a level.

This is PAIRED's "GoalLast" adversary episode (ucl-dark/paired): ``num_walls`` steps each place a
wall on the chosen interior cell (choosing a wall cell again changes nothing), the next step
places the goal (clearing a wall there), the last places the agent (clearing a wall there; if
the chosen cell holds the goal, the agent goes to a uniformly random free cell instead). The
agent's start direction is uniformly random. Cells are indexed ``x + y * width`` over the
interior. Domain randomisation and the PAIRED teacher both build their levels with these rules.

For the PAIRED teacher the editor is also a world with the usual interface: ``reset(key) ->
(obs, state)`` and ``step(key, state, cell) -> (obs, state, reward, done, info)``. Its
observation is what ucl-dark/paired's adversary sees: the whole grid, border included, in
MiniGrid's (object, colour, state) encoding indexed ``[x, y, channel]``; the step count; and
fresh U(0, 1) noise every step. Its reward is always 0 (the curriculum pays the teacher at the
end), and ``done`` is set on the last placement.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from zone.envs.base import Box, Discrete
from zone.envs.maze.rules import EMPTY, GOAL, GREEN, GREY, NUM_DIRECTIONS, WALL
from zone.envs.maze.level import Level

# Marks the goal and agent as not yet placed.
UNPLACED = -1
# MiniGrid's object id and colour for the agent (its state channel holds the direction).
AGENT, RED = 10, 0


@struct.dataclass
class EditorState:
    """wall_map (H, W) bool; goal_pos, agent_pos (2,) int32 or UNPLACED; agent_dir, time () int32."""

    wall_map: jax.Array
    goal_pos: jax.Array
    agent_pos: jax.Array
    agent_dir: jax.Array
    time: jax.Array


@struct.dataclass
class EditorObservation:
    """image (W + 2, H + 2, 3) uint8 indexed [x, y, channel]; time () int32, the placements
    made so far; noise (noise_dim,) float32, fresh U(0, 1) values."""

    image: jax.Array
    time: jax.Array
    noise: jax.Array


class Editor:
    """The editor for an ``height x width`` interior and ``num_walls`` wall placements, with
    ``noise_dim`` noise values in each observation."""

    def __init__(self, height: int = 13, width: int = 13, num_walls: int = 50, noise_dim: int = 50):
        if not 0 <= num_walls <= height * width - 2:
            # The agent needs a free cell besides the goal's whatever the walls chosen.
            raise ValueError(f"num_walls must be between 0 and {height * width - 2} for a "
                             f"{height}x{width} interior, got {num_walls}")
        self.height, self.width, self.num_walls = height, width, num_walls
        self.noise_dim = noise_dim
        self.num_cells = height * width
        self.num_steps = num_walls + 2
        self.action_space = Discrete(self.num_cells)
        self.observation_space = EditorObservation(
            image=Box((width + 2, height + 2, 3), 0, 255), time=Discrete(self.num_steps + 1),
            noise=Box((noise_dim,), 0.0, 1.0))

    def example_observation(self) -> EditorObservation:
        """A zero observation with the editor's shapes and dtypes (for network initialisation)."""
        return EditorObservation(
            image=jnp.zeros((self.width + 2, self.height + 2, 3), jnp.uint8),
            time=jnp.zeros((), jnp.int32), noise=jnp.zeros((self.noise_dim,), jnp.float32))

    def cell_xy(self, cell: jax.Array) -> jax.Array:
        """Cell index -> (x, y) int32."""
        return jnp.stack([cell % self.width, cell // self.width]).astype(jnp.int32)

    def start(self, key: jax.Array) -> EditorState:
        """An empty interior; the start direction is drawn now, as the reference does."""
        return EditorState(
            wall_map=jnp.zeros((self.height, self.width), jnp.bool_),
            goal_pos=jnp.full((2,), UNPLACED, jnp.int32),
            agent_pos=jnp.full((2,), UNPLACED, jnp.int32),
            agent_dir=jax.random.randint(key, (), 0, NUM_DIRECTIONS, jnp.int32),
            time=jnp.zeros((), jnp.int32),
        )

    def place(self, key: jax.Array, state: EditorState, cell: jax.Array) -> EditorState:
        """Applies the placement rule of this step to ``cell`` (an interior cell index)."""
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
        """The level a whole episode of ``num_steps`` cell choices writes, with ``place``'s rules
        applied at once: the walls, then the goal (clearing its cell), then the agent (clearing
        its cell, or on the goal a uniformly random free cell). The same level as stepping
        through ``place``, with one random draw instead of one per step: DR builds a level after
        every finished episode inside its rollouts, where stepping measured 0.96 s of a 2.3 s
        update. ``key`` splits into the start direction's key (``start``) and the free cell's."""
        start_key, cell_key = jax.random.split(key)
        walls, goal, agent = cells[:self.num_walls], cells[self.num_walls], cells[self.num_walls + 1]
        flat = jnp.zeros((self.num_cells,), jnp.bool_).at[walls].set(True)
        flat = flat.at[goal].set(False).at[agent].set(False)
        free = ~flat & (jnp.arange(self.num_cells) != goal)
        random_cell = jax.random.categorical(cell_key, jnp.where(free, 0.0, -jnp.inf))
        return Level(
            wall_map=flat.reshape(self.height, self.width),
            goal_pos=self.cell_xy(goal),
            agent_pos=self.cell_xy(jnp.where(agent == goal, random_cell, agent)),
            agent_dir=self.start(start_key).agent_dir,
        )

    # -- the editor as the teacher's world ---------------------------------------------------

    def observe(self, key: jax.Array, state: EditorState) -> EditorObservation:
        """What the teacher sees before choosing its next cell."""
        objects = jnp.where(state.wall_map, WALL, EMPTY).astype(jnp.uint8)
        colours = jnp.where(state.wall_map, GREY, 0).astype(jnp.uint8)
        states = jnp.zeros_like(objects)
        rows, cols = jnp.meshgrid(jnp.arange(self.height), jnp.arange(self.width), indexing="ij")
        is_goal = (cols == state.goal_pos[0]) & (rows == state.goal_pos[1])
        is_agent = (cols == state.agent_pos[0]) & (rows == state.agent_pos[1])
        objects = jnp.where(is_goal, GOAL, jnp.where(is_agent, AGENT, objects))
        colours = jnp.where(is_goal, GREEN, jnp.where(is_agent, RED, colours))
        states = jnp.where(is_agent, state.agent_dir.astype(jnp.uint8), states)
        border = jnp.array([WALL, GREY, 0], jnp.uint8)
        grid = jnp.stack([objects, colours, states], axis=-1)
        grid = jnp.pad(grid, ((1, 1), (1, 1), (0, 0)))
        edge = jnp.zeros((self.height + 2, self.width + 2), jnp.bool_)
        edge = edge.at[0].set(True).at[-1].set(True).at[:, 0].set(True).at[:, -1].set(True)
        grid = jnp.where(edge[..., None], border, grid)
        return EditorObservation(
            image=grid.swapaxes(0, 1),
            time=state.time,
            noise=jax.random.uniform(key, (self.noise_dim,), jnp.float32),
        )

    def reset(self, key: jax.Array) -> tuple[EditorObservation, EditorState]:
        """An empty grid and the teacher's first observation."""
        start_key, noise_key = jax.random.split(key)
        state = self.start(start_key)
        return self.observe(noise_key, state), state

    def step(self, key: jax.Array, state: EditorState, cell: jax.Array):
        """One placement. Returns (obs, state, reward, done, info) like the maze; the reward is
        0 and ``done`` is True after the last placement."""
        place_key, noise_key = jax.random.split(key)
        state = self.place(place_key, state, cell)
        done = state.time >= self.num_steps
        info = {"solved": jnp.bool_(False), "truncated": jnp.bool_(False)}
        return self.observe(noise_key, state), state, jnp.float32(0.0), done, info


def to_level(state: EditorState) -> Level:
    """The level an editor episode has written (goal and agent must be placed)."""
    return Level(
        wall_map=state.wall_map,
        goal_pos=state.goal_pos,
        agent_pos=state.agent_pos,
        agent_dir=state.agent_dir,
    )
