"""A fixed-capacity replay buffer for off-policy students (SAC), as a pytree.

The reference is yuqingd/cusp's ``agents/replay_buffer.py`` (``ReplayBuffer``): a ring of
``capacity`` slots written at ``idx`` and wrapped to 0 when full, sampled uniformly with
replacement over the filled slots (``np.random.randint(0, capacity if full else idx)``). Here the
ring is a ``flax.struct`` pytree and every function is pure and jittable:

- ``init(capacity, obs_dim, action_dim)``: an empty buffer;
- ``add(buffer, transitions, mask=None)``: writes a batch of N transitions (a leading axis N on
  every field of ``Transition``) at once; where ``mask`` (N,) is False the transition never
  enters (the curriculum's REJECT keeps rejected episodes out of the student's buffer this way);
- ``sample(key, buffer, batch_size)``: a ``Transition`` batch drawn uniformly over the filled
  slots; ``sample_as_if_added`` the same with rows not yet written counted in.

The reference stores two flags per step, ``not_done`` and ``not_done_no_max`` (the second with a
time-limit cut counted as not done), and SAC learns from the second only (cusp ``agents/sac.py``
line 232). This buffer keeps that one as ``not_done``: 1 where the target bootstraps from the next
observation (the episode goes on, or a time limit cut it), 0 at a true terminal.
"""

from __future__ import annotations

from typing import Optional

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Transition:
    """One step per row, any leading axes ``L``: obs (L, obs_dim), action (L, action_dim), reward
    (L,), next_obs (L, obs_dim), not_done (L,) float (1: bootstrap from next_obs, 0: terminal)."""

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    not_done: jax.Array


@struct.dataclass
class ReplayBuffer:
    """The ring: ``capacity`` slots of each ``Transition`` field (obs (C, obs_dim), action
    (C, action_dim), reward (C,), next_obs (C, obs_dim), not_done (C,)), the next slot to write
    ``position`` () int32 and the number of filled slots ``size`` () int32 (at most C)."""

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    not_done: jax.Array
    position: jax.Array
    size: jax.Array

    @property
    def capacity(self) -> int:
        return self.reward.shape[-1]

    def transitions(self) -> Transition:
        """Every slot, filled or not, as a ``Transition`` with leading axis C."""
        return Transition(self.obs, self.action, self.reward, self.next_obs, self.not_done)


def init(capacity: int, obs_dim: int, action_dim: int) -> ReplayBuffer:
    """An empty buffer of ``capacity`` float32 slots (zeros), position 0, size 0."""
    return ReplayBuffer(
        obs=jnp.zeros((capacity, obs_dim), jnp.float32),
        action=jnp.zeros((capacity, action_dim), jnp.float32),
        reward=jnp.zeros((capacity,), jnp.float32),
        next_obs=jnp.zeros((capacity, obs_dim), jnp.float32),
        not_done=jnp.zeros((capacity,), jnp.float32),
        position=jnp.zeros((), jnp.int32),
        size=jnp.zeros((), jnp.int32),
    )


def add(buffer: ReplayBuffer, transitions: Transition,
        mask: Optional[jax.Array] = None) -> ReplayBuffer:
    """The buffer with the N transitions (leading axis N on every field) written in order from
    ``position``, wrapping at the capacity; with ``mask`` (N,) bool only the rows where it is True,
    packed one after another (row i goes to slot position + (number of kept rows before i)).

    Shapes stay fixed whatever the mask: the kept rows are scattered to their slots and the others
    to an out-of-range slot that the scatter drops. N must not exceed the capacity (two kept rows
    would then land on one slot in the same scatter, and which one wins is unspecified).
    """
    num = transitions.reward.shape[0]
    if num > buffer.capacity:
        raise ValueError(f"adding {num} transitions at once to a buffer of {buffer.capacity} slots")
    keep = jnp.ones((num,), bool) if mask is None else mask.astype(bool)
    offsets = jnp.cumsum(keep) - 1
    slots = jnp.where(keep, (buffer.position + offsets) % buffer.capacity, buffer.capacity)
    added = keep.sum(dtype=jnp.int32)

    def write(store, rows):
        return store.at[slots].set(rows.astype(store.dtype), mode="drop")

    return buffer.replace(
        obs=write(buffer.obs, transitions.obs),
        action=write(buffer.action, transitions.action),
        reward=write(buffer.reward, transitions.reward),
        next_obs=write(buffer.next_obs, transitions.next_obs),
        not_done=write(buffer.not_done, transitions.not_done),
        position=(buffer.position + added) % buffer.capacity,
        size=jnp.minimum(buffer.size + added, buffer.capacity),
    )


def sample(key: jax.Array, buffer: ReplayBuffer, batch_size: int) -> Transition:
    """``batch_size`` transitions drawn uniformly with replacement from the ``size`` filled slots
    (as the reference's ``randint``), a ``Transition`` with leading axis ``batch_size``. The
    filled slots are always 0 .. size - 1: the ring fills from slot 0 and, once full, every slot
    is filled. On an empty buffer it returns slot 0's zeros."""
    slots = _draw_slots(key, buffer.size, batch_size)
    return jax.tree_util.tree_map(lambda store: store[slots], buffer.transitions())


def sample_as_if_added(key: jax.Array, buffer: ReplayBuffer, pending: Transition,
                       order: jax.Array, count: jax.Array, batch_size: int) -> Transition:
    """``sample`` of the buffer as it would be after ``add`` of the first ``count`` of the
    pending rows (R rows, taken in the index order ``order`` (R,)), without writing them: the
    same key draws the same slots, and a slot the write would fill reads its pending row. An
    episode loop samples so while its steps are held outside the buffer (written once, after
    it)."""
    slots = _draw_slots(key, jnp.minimum(buffer.size + count, buffer.capacity), batch_size)
    offset = (slots - buffer.position) % buffer.capacity
    from_pending = offset < count
    rows = order[jnp.minimum(offset, order.shape[0] - 1)]
    return jax.tree_util.tree_map(
        lambda stored, new: jnp.where(
            from_pending.reshape(from_pending.shape + (1,) * (stored.ndim - 1)),
            new[rows], stored[slots]),
        buffer.transitions(), pending)


def _draw_slots(key: jax.Array, filled: jax.Array, batch_size: int) -> jax.Array:
    """``batch_size`` slots uniform with replacement over the ``filled`` first ones (slot 0 of
    an empty buffer), as the reference's ``randint``."""
    return jax.random.randint(key, (batch_size,), 0, jnp.maximum(filled, 1))
