"""The level buffer of Prioritized Level Replay (PLR, Robust PLR, ACCEL), as pure functions.

A ``LevelBuffer`` is a pytree of fixed shapes: every function here jits and vmaps (a leading
seed axis over the whole buffer), with no Python branching on array values. It holds any level
pytree, every leaf with a leading capacity axis.

The semantics are those of JaxUED's ``LevelSampler`` (``src/jaxued/level_sampler.py``):

- replay weights mix a rank prioritisation of the scores, h(rank) = 1/rank raised to
  1/temperature, with staleness, episode_count - timestamp: (1 - c) * score + c * staleness,
  each part normalised over the filled slots;
- ``sample`` draws one level after the other, and each draw stamps its slot's timestamp with the
  next episode count, so a level drawn once is less stale for the later draws of the same batch;
- ``insert`` takes one level after the other: a new level goes into the next free slot, or, once
  the buffer is full, replaces the slot of lowest replay weight when its score is higher than
  that slot's. Every admitted level counts as an episode, taken in or not. With the duplicate
  check an equal stored level is rescored in place instead;
- ``update`` rescores replayed levels in place.

One difference: JaxUED marks empty slots with a score of -inf. This project's training loop stops
a run whose state holds a non-finite leaf, so here nothing non-finite is ever stored: the filled
slots are 0..size-1, those from ``size`` on are masked out of every weight, and their scores and
max returns are 0. (The scores themselves are stored as the caller gives them.)
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class LevelBuffer:
    levels: Any
    """the level pytree, every leaf (capacity, ...); slots from ``size`` on hold the example
    level ``empty`` was given"""
    scores: jax.Array
    """(capacity,) float32; 0 in unfilled slots"""
    max_returns: jax.Array
    """(capacity,) float32: the best return seen on each level (for MaxMC scores); 0 unfilled"""
    timestamps: jax.Array
    """(capacity,) int32: the episode count when the level was last sampled or inserted"""
    size: jax.Array
    """() int32: slots 0..size-1 are filled"""
    episode_count: jax.Array
    """() int32: episodes counted so far, one per sampled and per admitted level"""

    @property
    def capacity(self) -> int:
        return self.scores.shape[0]


def empty(example_level, capacity: int) -> LevelBuffer:
    """An empty buffer of ``capacity`` slots, each holding ``example_level`` (one unbatched level:
    it fixes the shapes and dtypes, and keeps unfilled slots playable levels)."""
    levels = jax.tree_util.tree_map(
        lambda leaf: jnp.repeat(jnp.asarray(leaf)[None], capacity, axis=0), example_level)
    return LevelBuffer(
        levels=levels,
        scores=jnp.zeros(capacity, jnp.float32),
        max_returns=jnp.zeros(capacity, jnp.float32),
        timestamps=jnp.zeros(capacity, jnp.int32),
        size=jnp.zeros((), jnp.int32),
        episode_count=jnp.zeros((), jnp.int32),
    )


def fill_ratio(buffer: LevelBuffer) -> jax.Array:
    """() float32: the share of slots filled."""
    return (buffer.size / buffer.capacity).astype(jnp.float32)


def _filled(buffer: LevelBuffer) -> jax.Array:
    return jnp.arange(buffer.capacity) < buffer.size


def _normalised(values: jax.Array) -> jax.Array:
    """values / their sum; all zeros stay zeros (an empty buffer), instead of 0/0."""
    total = values.sum()
    return values / jnp.where(total > 0, total, 1)


def score_weights(buffer: LevelBuffer, temperature) -> jax.Array:
    """(capacity,) rank prioritisation: the filled slots ranked by score, highest first (rank 1),
    ties in slot order; weight proportional to (1/rank) ** (1/temperature), 0 in unfilled slots.
    Sums to 1 (0 for an empty buffer)."""
    filled = _filled(buffer)
    # The infinite key is a temporary that sends unfilled slots after every filled one; the
    # stable sort keeps ties in slot order.
    order = jnp.argsort(jnp.where(filled, -buffer.scores, jnp.inf), stable=True)
    ranks = jnp.zeros(buffer.capacity, jnp.float32).at[order].set(
        jnp.arange(1, buffer.capacity + 1, dtype=jnp.float32))
    return _normalised(jnp.where(filled, ranks ** (-1.0 / temperature), 0.0))


def staleness_weights(buffer: LevelBuffer) -> jax.Array:
    """(capacity,) weight proportional to episode_count - timestamp over the filled slots, 0 in
    unfilled ones; uniform over the filled slots when every staleness is 0. Sums to 1 (0 for an
    empty buffer)."""
    filled = _filled(buffer)
    staleness = jnp.where(filled, buffer.episode_count - buffer.timestamps, 0).astype(jnp.float32)
    uniform = _normalised(filled.astype(jnp.float32))
    return jnp.where(staleness.sum() > 0, _normalised(staleness), uniform)


def _mix(score_part: jax.Array, staleness_part: jax.Array, staleness_coef) -> jax.Array:
    return (1 - staleness_coef) * score_part + staleness_coef * staleness_part


def weights(buffer: LevelBuffer, temperature, staleness_coef) -> jax.Array:
    """(capacity,) replay weights: (1 - staleness_coef) * score_weights + staleness_coef *
    staleness_weights. Sums to 1 (0 for an empty buffer)."""
    return _mix(score_weights(buffer, temperature), staleness_weights(buffer), staleness_coef)


def sample(key: jax.Array, buffer: LevelBuffer, n: int, temperature,
           staleness_coef) -> tuple[LevelBuffer, jax.Array]:
    """n slots drawn with replacement, one after the other, each from the replay weights.

    Each draw stamps its slot's timestamp with episode_count + 1 and counts the episode, so the
    staleness part of the next draw already sees it. The scores do not change while sampling, so
    their rank weights are computed once. From an empty buffer every draw is slot 0 (meaningless
    but finite; check ``fill_ratio`` first). Returns (buffer, slots (n,) int32); the levels are
    ``zone.zpd.select(buffer.levels, slots)``.
    """
    score_part = score_weights(buffer, temperature)

    def draw(buffer, draw_key):
        p = _mix(score_part, staleness_weights(buffer), staleness_coef)
        slot = jax.random.choice(draw_key, buffer.capacity, p=p).astype(jnp.int32)
        stamp = buffer.episode_count + 1
        return buffer.replace(timestamps=buffer.timestamps.at[slot].set(stamp),
                              episode_count=stamp), slot

    return jax.lax.scan(draw, buffer, jax.random.split(key, n))


def find(buffer: LevelBuffer, level) -> jax.Array:
    """() int32: the first filled slot holding a level equal to ``level`` (one unbatched level,
    every leaf equal), -1 if none."""
    def equal_per_slot(stored, one):
        return (stored == one).reshape(buffer.capacity, -1).all(axis=1)

    equal = jax.tree_util.tree_leaves(jax.tree_util.tree_map(equal_per_slot, buffer.levels, level))
    matches = jnp.stack(equal).all(axis=0) & _filled(buffer)
    return jnp.where(matches.any(), jnp.argmax(matches), -1).astype(jnp.int32)


def _write(buffer: LevelBuffer, row: jax.Array, level, score, max_return,
           timestamp) -> LevelBuffer:
    """The level and its entries written at ``row``; a row of ``capacity`` writes nothing."""
    def put(stored, value):
        return stored.at[row].set(jnp.asarray(value, stored.dtype), mode="drop")

    return buffer.replace(
        levels=jax.tree_util.tree_map(put, buffer.levels, level),
        scores=put(buffer.scores, score),
        max_returns=put(buffer.max_returns, max_return),
        timestamps=put(buffer.timestamps, timestamp),
    )


def insert(buffer: LevelBuffer, levels, scores: jax.Array, max_returns: jax.Array,
           admit: jax.Array, temperature, staleness_coef,
           duplicate_check: bool) -> tuple[LevelBuffer, jax.Array]:
    """Offers n levels (every leaf (n, ...)) with their scores (n,) and max returns (n,), one
    after the other; those with ``admit`` (n,) False change nothing, not even the episode count.

    An admitted level, with ``duplicate_check`` (a Python bool) and an equal level stored, rescores
    that slot in place: its score and max return are replaced and its timestamp set to
    episode_count + 1. Otherwise its target is the next free slot, or once the buffer is full the
    slot of lowest replay weight (the first such), and it goes in when the buffer is not full or
    when its score is higher than the target's, with timestamp episode_count + 1. Every admitted
    level counts one episode, taken in or not.

    Returns (buffer, slots (n,) int32): where each level went (or the slot rescored), -1 where it
    was not taken in.
    """
    capacity = buffer.capacity

    def offer(buffer, item):
        level, score, max_return, admitted = item
        duplicate = find(buffer, level) if duplicate_check else jnp.int32(-1)
        full = buffer.size >= capacity
        # Only a full buffer needs the weights, and with them a sort of every score.
        target = jax.lax.cond(
            full,
            lambda: jnp.argmin(weights(buffer, temperature, staleness_coef)).astype(jnp.int32),
            lambda: buffer.size)
        is_duplicate = duplicate >= 0
        takes_new_slot = ~is_duplicate & (~full | (score > buffer.scores[target]))
        slot = jnp.where(is_duplicate, duplicate, target)
        written = admitted & (is_duplicate | takes_new_slot)
        buffer = _write(buffer, jnp.where(written, slot, capacity), level, score, max_return,
                        buffer.episode_count + 1)
        grows = admitted & takes_new_slot
        buffer = buffer.replace(
            size=jnp.minimum(buffer.size + grows, capacity).astype(jnp.int32),
            episode_count=buffer.episode_count + admitted.astype(jnp.int32))
        return buffer, jnp.where(written, slot, -1).astype(jnp.int32)

    return jax.lax.scan(offer, buffer, (levels, scores, max_returns, admit))


def update(buffer: LevelBuffer, slots: jax.Array, scores: jax.Array, max_returns: jax.Array,
           admit: jax.Array) -> LevelBuffer:
    """Rescores replayed levels: score and max return set at each of ``slots`` (n,) where
    ``admit`` (n,) holds, in order, so a slot given twice keeps its last write. Slots outside the
    filled ones (such as ``insert``'s -1) are skipped. Timestamps and the episode count are left
    as they are: ``sample`` counted these episodes already."""
    def rescore(buffer, item):
        slot, score, max_return, admitted = item
        valid = admitted & (slot >= 0) & (slot < buffer.size)
        row = jnp.where(valid, slot, buffer.capacity)
        return buffer.replace(
            scores=buffer.scores.at[row].set(score.astype(jnp.float32), mode="drop"),
            max_returns=buffer.max_returns.at[row].set(max_return.astype(jnp.float32),
                                                       mode="drop")), None

    buffer, _ = jax.lax.scan(rescore, buffer, (slots, scores, max_returns, admit))
    return buffer
