"""Pytree helpers shared by the rollout and the curriculum."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def where(mask: jax.Array, new, old):
    """``new`` where ``mask`` holds, else ``old``, leaf by leaf; ``mask``'s axes are the leading
    axes of every leaf (a scalar for whole trees, (B,) for a batch of environments or students)."""
    def pick(a, b):
        return jnp.where(mask.reshape(mask.shape + (1,) * (a.ndim - mask.ndim)), a, b)

    return jax.tree_util.tree_map(pick, new, old)
