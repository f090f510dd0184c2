"""Domain randomisation: levels from uniformly random editor actions; the teacher never learns.

As in ucl-dark/paired's DR baseline: ``num_walls`` (25, half the adversary's 50) random wall
placements, then the goal and the agent on random cells, with the editor's placement rules
(``zone.envs.maze.editor``).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from zone.envs.maze.editor import Editor


@dataclass(frozen=True)
class DRConfig:
    num_walls: int = 25


class DomainRandomisation:
    """A teacher whose proposals are random and whose update does nothing."""

    def __init__(self, height: int, width: int, config: DRConfig = DRConfig()):
        self.editor = Editor(height, width, config.num_walls)

    def init(self, key):
        return ()

    def propose(self, key, state, n: int):
        cells_key, build_key = jax.random.split(key)
        cells = jax.random.randint(cells_key, (n, self.editor.num_steps), 0, self.editor.num_cells)
        levels = jax.vmap(self.editor.build)(jax.random.split(build_key, n), cells)
        return levels, ()

    def reward(self, scores):
        """DR is never paid: its own reward is 0 for every task."""
        return jnp.zeros_like(scores.regret)

    def update(self, key, state, proposal, scores):
        return state, {}
