"""Domain randomisation: random levels; the teacher never learns.

Two placements (``DRConfig.placement``), each a reference's:

- ``editor``, ucl-dark/paired's DR baseline: ``num_walls`` (25, half the adversary's 50) random
  wall placements, then the goal and the agent on random cells, with the editor's placement
  rules (``zone.envs.maze.editor``: a goal or agent placed on a wall clears it).
- ``free-cells``, JaxUED's level generator (``make_level_generator``): ``num_walls`` cells drawn
  uniformly with replacement become walls, then the agent goes on a uniform free cell facing a
  uniform direction, then the goal on a uniform free cell; walls are never removed. The draws
  are made as JaxUED makes them, so a key gives JaxUED's level.

ucl-dark draws a new random level after every finished episode (``reset_random`` in its runner;
JaxUED's DR the same, through its auto-reset wrapper): ``new_level_per_episode``, the paper
preset's rule. Off, each of the K levels is replayed for the whole rollout, as dcd's DR does.
JaxUED's DR also carries its episodes across updates (``continue_episodes``): an episode running
when an update's rollout ends goes on in the next one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import jax
import jax.numpy as jnp

from zone.envs.maze.editor import Editor
from zone.envs.maze.level import Level


@dataclass(frozen=True)
class DRConfig:
    num_walls: int = 25
    new_level_per_episode: bool = True
    """a new random level after every finished episode (ucl-dark/paired's DR); off, each level is
    replayed for the whole rollout (dcd's DR)"""
    continue_episodes: bool = False
    """each update's rollout goes on where the last one ended, episodes and LSTM states carried
    across updates (JaxUED's DR), instead of K fresh levels started at every update"""
    placement: Literal["editor", "free-cells"] = "editor"
    """how a level is drawn: ``editor`` (ucl-dark/paired's: random editor steps, the goal and
    the agent clearing a wall they land on) or ``free-cells`` (JaxUED's: walls drawn with
    replacement, then the agent and the goal on free cells)"""


class DomainRandomisation:
    """A teacher whose proposals are random and whose update does nothing."""

    def __init__(self, height: int, width: int, config: DRConfig = DRConfig()):
        self.editor = Editor(height, width, config.num_walls)
        self.new_level_per_episode = config.new_level_per_episode
        self.continue_episodes = config.continue_episodes
        self.placement = config.placement

    def init(self, key):
        return ()

    def sample_level(self, key: jax.Array, state) -> Level:
        """One random level (what follows a finished episode under ``new_level_per_episode``)."""
        if self.placement == "free-cells":
            return free_cells_level(key, self.editor.height, self.editor.width,
                                    self.editor.num_walls)
        cells_key, build_key = jax.random.split(key)
        cells = jax.random.randint(cells_key, (self.editor.num_steps,), 0, self.editor.num_cells)
        return self.editor.build(build_key, cells)

    def propose(self, key, state, n: int):
        levels = jax.vmap(self.sample_level, in_axes=(0, None))(jax.random.split(key, n), state)
        return levels, ()

    def reward(self, scores, proposal=None):
        """DR is never paid: its own reward is 0 for every task."""
        return jnp.zeros_like(scores.regret)

    def update(self, key, state, proposal, scores):
        return state, {}


def free_cells_level(key: jax.Array, height: int, width: int, num_walls: int) -> Level:
    """JaxUED's random level: ``num_walls`` cells drawn uniformly with replacement are walls
    (fewer when a cell is drawn twice), the agent on a uniform free cell with a uniform
    direction, the goal on a uniform free cell beside it. Each draw is made as JaxUED's
    generator makes it (one split into four keys; ``choice`` over every cell, with weights), so
    the same key gives the same level. Returns a Level of shape (height, width)."""
    cells = height * width
    walls_key, agent_key, direction_key, goal_key = jax.random.split(key, 4)
    # JaxUED draws one cell per grid cell, weighted, and keeps the first num_walls draws.
    drawn = jax.random.choice(walls_key, cells, shape=(cells,), p=jnp.ones(cells), replace=True)
    occupied = jnp.zeros(cells, bool).at[drawn[:num_walls]].set(True)
    wall_map = occupied.reshape(height, width)
    agent = jax.random.choice(agent_key, cells, shape=(1,), p=(~occupied).astype(jnp.float32))[0]
    occupied = occupied.at[agent].set(True)
    direction = jax.random.choice(direction_key, 4)
    goal = jax.random.choice(goal_key, cells, shape=(1,), p=(~occupied).astype(jnp.float32))[0]
    position = lambda cell: jnp.stack([cell % width, cell // width]).astype(jnp.int32)
    return Level(wall_map=wall_map, goal_pos=position(goal), agent_pos=position(agent),
                 agent_dir=direction.astype(jnp.int32))
