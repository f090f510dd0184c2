"""Sampling For Learnability (SFL), as its reference runs it on the maze (``minigrid_sfl.py``).

Every ``refresh_every`` updates, between updates, the teacher draws ``candidates`` random levels
(domain randomisation's), lets the protagonist play ``rollout_steps`` steps on each (episodes
replayed, nothing trained) and keeps the ``buffer_size`` levels of highest learnability p(1 - p),
p the protagonist's success rate over its finished episodes there (``zone.scores.learnability``).
Each update then trains on ``buffer_share`` of its K levels drawn uniformly from that set and
the rest fresh random levels. The scoring rollouts are the teacher's, not training: as in the
reference they are not counted in the run's steps (``teacher/scoring_steps`` logs them).

Learnability and REJECT's success band are nearly one criterion: p(1 - p) >= 0.09 exactly when
p lies in [0.1, 0.9], the band's default. SFL ranks by it and keeps the top of a large sample;
REJECT thresholds it. With ZONE, REJECT's band filters the students' batch as for any teacher,
and (``filter_teacher``) keeps the candidates outside it out of the set (drawn from only if no
candidate is in the zone); GRAD enters the ranking: learnability combined with each candidate's
gradient norm on its scoring rollout, added or multiplied as PAIRED's reward is.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
from flax import struct

from zone import scores as scores_lib
from zone import zpd
from zone.teachers.dr import DomainRandomisation, DRConfig


@dataclass(frozen=True)
class SFLConfig:
    """The learnability sampling (the reference's maze settings by default)."""

    candidates: int = 25_000
    """random levels scored per refresh (the reference: 5 batches of 5,000)"""
    batch_size: int = 5_000
    """candidates played at once"""
    rollout_steps: int = 2_000
    """the protagonist's steps on each candidate (its episodes replayed)"""
    buffer_size: int = 1_000
    """the most learnable candidates kept"""
    buffer_share: float = 0.5
    """the share of each update's levels drawn from the kept set (the rest are new random ones)"""
    refresh_every: int = 100
    """updates between refreshes (the reference's EVAL_FREQ)"""


@struct.dataclass
class SFLState:
    """The kept levels (N, ...), their scores (N,), and which may be drawn (N,) bool: those in
    the zone where REJECT filters the teacher (all of them otherwise)."""

    levels: object
    scores: jax.Array
    valid: jax.Array


class SFLTeacher:
    """SFL over random maze levels with ``num_levels`` levels per update."""

    def __init__(self, height: int, width: int, num_levels: int, config: SFLConfig = SFLConfig(),
                 dr: DRConfig = DRConfig()):
        self.config, self.refresh_every = config, config.refresh_every
        self.generator = DomainRandomisation(height, width, dr)
        self.from_buffer = round(num_levels * config.buffer_share)

    def random_levels(self, key: jax.Array, n: int):
        return self.generator.propose(key, (), n)[0]

    def init(self, key: jax.Array) -> SFLState:
        """Random levels, all valid, until the first refresh replaces them."""
        size = self.config.buffer_size
        return SFLState(levels=self.random_levels(key, size), scores=jnp.zeros((size,)),
                        valid=jnp.ones((size,), jnp.bool_))

    def propose(self, key: jax.Array, state: SFLState, n: int):
        draw_key, new_key = jax.random.split(key)
        # Uniform over the valid levels (over all of them if none is).
        valid = state.valid | ~state.valid.any()
        slots = jax.random.categorical(draw_key, jnp.where(valid, 0.0, -jnp.inf),
                                       shape=(self.from_buffer,))
        kept = zpd.select(state.levels, slots)
        new = self.random_levels(new_key, n - self.from_buffer)
        return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), kept, new), ()

    def reward(self, scores, proposal=None) -> jax.Array:
        """Each level's learnability (K,) (GRAD combines with it)."""
        return scores_lib.learnability(scores.protagonist.solve_rate)

    def update(self, key, state: SFLState, proposal, scores):
        """The kept set changes only at a refresh."""
        return state, {}

    def refresh(self, key: jax.Array, state: SFLState, evaluate):
        """Scores ``candidates`` random levels by the protagonist's play and keeps the best
        ``buffer_size`` (``zone.curricula.on_policy.Curriculum.refresh`` supplies ``evaluate``)."""
        config = self.config
        levels_key, play_key = jax.random.split(key)
        candidates = self.random_levels(levels_key, config.candidates)
        scores = evaluate(play_key, candidates, config.rollout_steps, config.batch_size)
        ranked = jnp.where(scores.teacher_mask, scores.teacher_reward, -jnp.inf)
        best = jnp.argsort(ranked)[-config.buffer_size:]
        learnable = scores_lib.learnability(scores.protagonist.solve_rate)
        state = SFLState(levels=zpd.select(candidates, best),
                         scores=scores.teacher_reward[best], valid=scores.teacher_mask[best])
        metrics = {
            "kept_learnability": learnable[best].mean(),
            "learnable_share": (learnable > 0).mean(),
            "kept_valid": state.valid.mean(),
            "scoring_steps": jnp.float32(config.candidates * config.rollout_steps),
        }
        return state, metrics
