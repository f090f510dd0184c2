"""ACCEL: Robust PLR plus an editor, as JaxUED's ``maze_plr.py --use_accel`` runs it.

Updates are Robust PLR's (``zone.teachers.plr``) with a third kind: after every replay update
the next one plays mutants of the levels just replayed, each ``num_edits`` random edits away
from its parent (``zone.envs.maze.mutations``: flip a wall, move the goal, or nothing). The
mutants are scored and offered to the buffer as new levels are; the students do not train on
them. ZONE applies as to PLR: with REJECT only the mutants in the zone may enter the buffer, and
GRAD enters their scores.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from zone import tree, zpd
from zone.envs.maze import mutations
from zone.teachers.dr import DRConfig
from zone.teachers.plr import MUTATE, NEW, REPLAY, PLRConfig, PLRState, PLRTeacher


class ACCELTeacher(PLRTeacher):
    """Robust PLR whose replayed levels are mutated on the following update."""

    def __init__(self, height: int, width: int, num_levels: int, config: PLRConfig = PLRConfig(),
                 dr: DRConfig = DRConfig()):
        super().__init__(height, width, num_levels, config, dr, robust=True)

    def init(self, key: jax.Array) -> PLRState:
        state = super().init(key)
        parents = zpd.select(state.buffer.levels, jnp.zeros((self.num_levels,), jnp.int32))
        return state.replace(parents=parents, last_kind=jnp.int32(NEW))

    def choose_kind(self, key: jax.Array, state: PLRState) -> jax.Array:
        """MUTATE after a replay update, else PLR's choice."""
        return jnp.where(state.last_kind == REPLAY, MUTATE,
                         super().choose_kind(key, state)).astype(jnp.int32)

    def candidates(self, key: jax.Array, state: PLRState, n: int) -> dict:
        new_key, edit_key = jax.random.split(key)
        mutants = jax.vmap(mutations.mutate, in_axes=(0, 0, None))(
            jax.random.split(edit_key, n), state.parents, self.config.num_edits)
        return {**super().candidates(new_key, state, n), MUTATE: mutants}

    def update(self, key, state: PLRState, proposal, scores):
        """PLR's update (mutants are offered as new levels are); the replayed levels become the
        next mutation's parents."""
        updated, metrics = super().update(key, state, proposal, scores)
        replay = proposal.kind == REPLAY
        parents = tree.where(replay, proposal.levels, state.parents)
        metrics["mutated"] = (proposal.kind == MUTATE).astype(jnp.float32)
        return updated.replace(parents=parents, last_kind=proposal.kind), metrics
