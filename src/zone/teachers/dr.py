"""Domain randomisation: levels from uniformly random editor actions; the teacher never learns.

As in ucl-dark/paired's DR baseline: ``num_walls`` (25, half the adversary's 50) random wall
placements, then the goal and the agent on random cells, with the editor's placement rules
(``zone.envs.maze.editor``). ucl-dark draws a new random level after every finished episode
(``reset_random`` in its runner): ``new_level_per_episode``, the paper preset's rule. Off, each
of the K levels is replayed for the whole rollout, as dcd's DR does.
"""

from __future__ import annotations

from dataclasses import dataclass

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


class DomainRandomisation:
    """A teacher whose proposals are random and whose update does nothing."""

    def __init__(self, height: int, width: int, config: DRConfig = DRConfig()):
        self.editor = Editor(height, width, config.num_walls)
        self.new_level_per_episode = config.new_level_per_episode

    def init(self, key):
        return ()

    def sample_level(self, key: jax.Array, state) -> Level:
        """One random level (what follows a finished episode under ``new_level_per_episode``)."""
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
