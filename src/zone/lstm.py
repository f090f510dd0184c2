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


def _cell(gates_in, w_hh, keep, h, c):
    h = h * keep[:, None]
    c = c * keep[:, None]
    z = gates_in + h @ w_hh
    zi, zf, zg, zo = jnp.split(z, 4, axis=-1)
    i, f, g, o = jax.nn.sigmoid(zi), jax.nn.sigmoid(zf), jnp.tanh(zg), jax.nn.sigmoid(zo)
    c_new = f * c + i * g
    tanh_c = jnp.tanh(c_new)
    h_new = o * tanh_c
    return h_new, c_new, (h, c, i, f, g, o, tanh_c)


def _forward(gates_in, w_hh, keep, h0, c0):
    def step(carry, inputs):
        h, c = carry
        x, k = inputs
        h, c, saved = _cell(x, w_hh, k, h, c)
        return (h, c), (h, saved)

    (h, c), (hs, saved) = jax.lax.scan(step, (h0, c0), (gates_in, keep))
    return hs, h, c, saved


@jax.custom_vjp
def _recurrence(gates_in, w_hh, keep, h0, c0):
    hs, h, c, _ = _forward(gates_in, w_hh, keep, h0, c0)
    return hs, h, c


def _recurrence_fwd(gates_in, w_hh, keep, h0, c0):
    hs, h, c, saved = _forward(gates_in, w_hh, keep, h0, c0)
    return (hs, h, c), (w_hh, keep, saved)


def _recurrence_bwd(residuals, cotangents):
    w_hh, keep, (h_prev, c_prev, i, f, g, o, tanh_c) = residuals
    d_hs, d_h_last, d_c_last = cotangents
    w_hh_t = w_hh.T

    def step(carry, inputs):
        dh, dc = carry
        d_out, k, cp, ii, ff, gg, oo, tc = inputs
        dh = dh + d_out
        d_o = dh * tc
        dc = dc + dh * oo * (1.0 - tc * tc)
        dz = jnp.concatenate([
            dc * gg * ii * (1.0 - ii),
            dc * cp * ff * (1.0 - ff),
            dc * ii * (1.0 - gg * gg),
            d_o * oo * (1.0 - oo),
        ], axis=-1)
        dh_prev = (dz @ w_hh_t) * k[:, None]
        dc_prev = (dc * ff) * k[:, None]
        return (dh_prev, dc_prev), dz

    (dh0, dc0), dz = jax.lax.scan(
        step, (d_h_last, d_c_last), (d_hs, keep, c_prev, i, f, g, o, tanh_c), reverse=True
    )
    hidden = h_prev.shape[-1]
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
