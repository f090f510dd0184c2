"""Prioritized Level Replay and its robust form, as JaxUED's ``maze_plr.py`` runs them.

Each update is one of two kinds, drawn when it starts:

- **replay** (with probability ``replay_prob`` once the buffer is ``min_fill`` full): K levels
  drawn from the buffer by rank and staleness (``zone.teachers.level_buffer``); the students
  train on them, and their scores in the buffer are replaced by the new ones;
- **new**: K random levels (domain randomisation's, ``zone.teachers.dr``), scored and offered to
  the buffer. PLR trains the students on them too; Robust PLR does not (``trains_student``):
  its students learn only from replayed levels.

A level's score is its positive value loss or MaxMC (``zone.scores``), from the protagonist's
rollout of the update: the curriculum's ``TaskScores``. MaxMC's best return is the best the
student ever reached on the level (kept in the buffer), not only in this rollout.

ZONE applies as it does to any teacher. REJECT's criterion (the success band: these teachers have
no antagonist) filters the students' batch, and with ``filter_teacher`` (the default) what the
buffer learns: only levels in the zone enter it, and only those replayed levels in the zone are
rescored. GRAD enters the level score: the curriculum combines ``reward`` (the score) with the
per-task gradient norm, added or multiplied (``zone.zpd.teacher_reward``), and the buffer ranks
by what comes out, so the levels that move the student most are replayed most.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import jax
import jax.numpy as jnp
from flax import struct

from zone import scores as scores_lib
from zone import tree, zpd
from zone.envs.maze import mutations
from zone.teachers import level_buffer
from zone.teachers.dr import DomainRandomisation, DRConfig

# The kinds of update (ACCEL adds MUTATE, ``zone.teachers.accel``).
NEW, REPLAY, MUTATE = 0, 1, 2


@dataclass(frozen=True)
class PLRConfig:
    """The level buffer and its sampling (JaxUED's ``maze_plr.py`` defaults)."""

    capacity: int = 4000
    replay_prob: float = 0.8
    """the chance that an update replays buffer levels (once the buffer is min_fill full)"""
    min_fill: float = 0.5
    """the share of the buffer that must be filled before anything is replayed"""
    temperature: float = 0.3
    """rank prioritisation: a level's weight is (1 / rank) ** (1 / temperature)"""
    staleness_coef: float = 0.3
    """the weight of staleness (updates since a level was last drawn) against score"""
    score: Literal["maxmc", "pvl"] = "maxmc"
    """the level score: MaxMC (best return minus value) or positive value loss"""
    duplicate_check: bool = True
    """a level already in the buffer is rescored in place instead of stored twice"""
    num_edits: int = mutations.NUM_EDITS
    """ACCEL: edits per mutation of a replayed level (``zone.envs.maze.mutations``)"""


@struct.dataclass
class PLRState:
    """The level buffer; ACCEL adds the last replayed batch (K, ...) and the last update's kind."""

    buffer: level_buffer.LevelBuffer
    parents: object = None
    last_kind: object = None


@struct.dataclass
class PLRProposal:
    """What an update's levels are: kind () int32, the levels (K, ...), the buffer slots they
    were drawn from (K,) int32 (replay), the buffer after the draw (its staleness stamps), and
    the best return reached so far on each level (K,) (0 for a level not from the buffer)."""

    kind: jax.Array
    levels: object
    slots: jax.Array
    drawn: level_buffer.LevelBuffer
    best_return: jax.Array


class PLRTeacher:
    """PLR over random maze levels; ``robust`` keeps the students off new levels."""

    def __init__(self, height: int, width: int, num_levels: int, config: PLRConfig = PLRConfig(),
                 dr: DRConfig = DRConfig(), robust: bool = True):
        self.config, self.robust, self.num_levels = config, robust, num_levels
        self.generator = DomainRandomisation(height, width, dr)

    def init(self, key: jax.Array) -> PLRState:
        return PLRState(buffer=level_buffer.empty(self.generator.sample_level(key, ()),
                                                  self.config.capacity))

    def choose_kind(self, key: jax.Array, state: PLRState) -> jax.Array:
        """REPLAY with probability ``replay_prob`` once the buffer is ``min_fill`` full, else NEW."""
        ready = level_buffer.fill_ratio(state.buffer) >= self.config.min_fill
        return jnp.where(ready & (jax.random.uniform(key) < self.config.replay_prob),
                         REPLAY, NEW).astype(jnp.int32)

    def candidates(self, key: jax.Array, state: PLRState, n: int) -> dict:
        """The levels each kind of update would play, {kind: (K, ...) levels}."""
        return {NEW: self.generator.propose(key, (), n)[0]}

    def propose(self, key: jax.Array, state: PLRState, n: int):
        """This update's kind and its n levels: drawn from the buffer (REPLAY) or new. Every
        kind's levels are built and the chosen one kept, which costs microseconds and keeps
        the program one branch-free piece. Returns (levels (n, ...), ``PLRProposal``)."""
        kind_key, draw_key, levels_key = jax.random.split(key, 3)
        kind = self.choose_kind(kind_key, state)
        drawn, slots = level_buffer.sample(draw_key, state.buffer, n, self.config.temperature,
                                           self.config.staleness_coef)
        options = {**self.candidates(levels_key, state, n),
                   REPLAY: zpd.select(state.buffer.levels, slots)}
        levels = options[NEW]
        for option, option_levels in options.items():
            levels = tree.where(kind == option, option_levels, levels)
        replay = kind == REPLAY
        best = jnp.where(replay, state.buffer.max_returns[slots], 0.0)
        return levels, PLRProposal(kind=kind, levels=levels, slots=slots, drawn=drawn,
                                   best_return=best)

    def trains_student(self, proposal: PLRProposal):
        """Robust PLR trains the students on replayed levels only; PLR on every batch (None)."""
        return proposal.kind == REPLAY if self.robust else None

    def best_returns(self, scores, proposal: PLRProposal) -> jax.Array:
        """The best return reached on each level so far, this rollout included (K,)."""
        return jnp.maximum(proposal.best_return, scores.protagonist.max_return)

    def reward(self, scores, proposal: PLRProposal) -> jax.Array:
        """Each level's score (K,): MaxMC or positive value loss (GRAD combines with it)."""
        if self.config.score == "pvl":
            return scores.positive_value_loss
        best = scores.protagonist.max_return if proposal is None else self.best_returns(scores, proposal)
        return scores_lib.max_mc(best, scores.mean_value)

    def update(self, key, state: PLRState, proposal: PLRProposal, scores):
        """Rescores the replayed levels, or offers the new ones to the buffer; the levels the
        teacher learns from are ``scores.teacher_mask``'s (all, unless REJECT filters them)."""
        level_scores, admit = scores.teacher_reward, scores.teacher_mask
        best = self.best_returns(scores, proposal)
        config = self.config

        def rescore(_):
            return level_buffer.update(proposal.drawn, proposal.slots, level_scores, best, admit)

        def offer(_):
            buffer, _ = level_buffer.insert(state.buffer, proposal.levels, level_scores, best,
                                            admit, config.temperature, config.staleness_coef,
                                            config.duplicate_check)
            return buffer

        replay = proposal.kind == REPLAY
        buffer = jax.lax.cond(replay, rescore, offer, None)
        metrics = {
            "replayed": replay.astype(jnp.float32),
            "buffer_size": buffer.size.astype(jnp.float32),
            "level_score": level_scores.mean(),
            "buffer_score": _mean_filled(buffer),
        }
        return state.replace(buffer=buffer), metrics


def _mean_filled(buffer: level_buffer.LevelBuffer) -> jax.Array:
    """The mean score over the buffer's filled slots (0 when empty)."""
    filled = jnp.arange(buffer.scores.shape[0]) < buffer.size
    return jnp.where(filled, buffer.scores, 0.0).sum() / jnp.maximum(buffer.size, 1)
