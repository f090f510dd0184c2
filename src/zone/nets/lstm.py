"""The LSTM recurrence over a sequence, with a hand-written backward pass.

The input projection ``x @ W_ih + b`` is computed outside, batched over all steps, so only
``h @ W_hh`` is sequential. Autodiff through ``lax.scan`` would also make the weight gradient
sequential (one small outer product per step); the custom VJP here keeps only ``dz @ W_hh^T``
in the reverse loop and computes ``dW_hh`` as one product over all ``T * B`` steps, which runs
about 30% faster on a CPU for the student's shapes. A test checks it against autodiff.

Gates are ordered (input, forget, cell, output), as in PyTorch.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class LSTMCarry:
    """h, c: (B, H) float32."""

    h: jax.Array
    c: jax.Array

    @classmethod
    def zeros(cls, batch: int, size: int) -> "LSTMCarry":
        return cls(jnp.zeros((batch, size), jnp.float32), jnp.zeros((batch, size), jnp.float32))


def _sigmoid(x):
    # The same function as jax.nn.sigmoid; XLA's CPU tanh is a fast vectorised approximation,
    # which makes this form about 10% faster in the recurrence's elementwise part.
    return 0.5 * jnp.tanh(0.5 * x) + 0.5


def _forward(gates_in, w_hh, keep, h0, c0):
    """Returns hs, the last (h, c), and what the backward pass needs: the activated gates
    (T, B, 4H), the cell states and their tanh (T, B, H) each."""
    def step(carry, inputs):
        h, c = carry
        x, k = inputs
        h, c = h * k[:, None], c * k[:, None]
        zi, zf, zg, zo = jnp.split(x + h @ w_hh, 4, axis=-1)
        i, f, g, o = _sigmoid(zi), _sigmoid(zf), jnp.tanh(zg), _sigmoid(zo)
        c = f * c + i * g
        tanh_c = jnp.tanh(c)
        h = o * tanh_c
        return (h, c), (h, jnp.concatenate([i, f, g, o], axis=-1), c, tanh_c)

    (h, c), (hs, gates, cs, tanh_cs) = jax.lax.scan(step, (h0, c0), (gates_in, keep))
    return hs, h, c, (gates, cs, tanh_cs)


def _previous(first, sequence, keep):
    """The state each step starts from: the sequence shifted by one, zeroed at resets."""
    shifted = jnp.concatenate([first[None], sequence[:-1]], axis=0)
    return shifted * keep[..., None]


@jax.custom_vjp
def _recurrence(gates_in, w_hh, keep, h0, c0):
    hs, h, c, _ = _forward(gates_in, w_hh, keep, h0, c0)
    return hs, h, c


def _recurrence_fwd(gates_in, w_hh, keep, h0, c0):
    hs, h, c, saved = _forward(gates_in, w_hh, keep, h0, c0)
    return (hs, h, c), (w_hh, keep, h0, c0, hs, saved)


def _recurrence_bwd(residuals, cotangents):
    w_hh, keep, h0, c0, hs, (gates, cs, tanh_cs) = residuals
    d_hs, d_h_last, d_c_last = cotangents
    c_prev = _previous(c0, cs, keep)
    w_hh_t = w_hh.T

    def step(carry, inputs):
        dh, dc = carry
        d_out, k, cp, act, tc = inputs
        i, f, g, o = jnp.split(act, 4, axis=-1)
        dh = dh + d_out
        dc = dc + dh * o * (1.0 - tc * tc)
        dz = jnp.concatenate([
            dc * g * i * (1.0 - i),
            dc * cp * f * (1.0 - f),
            dc * i * (1.0 - g * g),
            dh * tc * o * (1.0 - o),
        ], axis=-1)
        dh_prev = (dz @ w_hh_t) * k[:, None]
        dc_prev = (dc * f) * k[:, None]
        return (dh_prev, dc_prev), dz

    (dh0, dc0), dz = jax.lax.scan(
        step, (d_h_last, d_c_last), (d_hs, keep, c_prev, gates, tanh_cs), reverse=True)
    hidden = hs.shape[-1]
    h_prev = _previous(h0, hs, keep)
    d_w_hh = h_prev.reshape(-1, hidden).T @ dz.reshape(-1, 4 * hidden)
    return dz, d_w_hh, jnp.zeros_like(keep), dh0, dc0


_recurrence.defvjp(_recurrence_fwd, _recurrence_bwd)


def lstm_recurrence(gates_in: jax.Array, w_hh: jax.Array, resets: jax.Array, carry: LSTMCarry):
    """Runs the LSTM over a sequence.

    Args:
        gates_in: (T, B, 4H) the input projection ``x @ W_ih + b`` of every step.
        w_hh: (H, 4H) the recurrent weights.
        resets: (T, B) bool, True where the state is zeroed before the step.
        carry: the state before the first step.

    Returns:
        hs (T, B, H), the hidden state after each step, and the carry after the last.
    """
    keep = 1.0 - resets.astype(gates_in.dtype)
    hs, h, c = _recurrence(gates_in, w_hh, keep, carry.h, carry.c)
    return hs, LSTMCarry(h, c)


def lstm_recurrence_autodiff(gates_in, w_hh, resets, carry: LSTMCarry):
    """The same recurrence differentiated by autodiff through ``lax.scan``: the reference that
    the tests and the benchmark compare the hand-written backward against."""
    keep = 1.0 - resets.astype(gates_in.dtype)
    hs, h, c, _ = _forward(gates_in, w_hh, keep, carry.h, carry.c)
    return hs, LSTMCarry(h, c)
