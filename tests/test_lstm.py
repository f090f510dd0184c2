"""The LSTM's hand-written backward pass equals autodiff, outputs and every gradient."""

import jax
import jax.numpy as jnp
import numpy as np

from zone.nets.lstm import LSTMCarry, lstm_recurrence, lstm_recurrence_autodiff


def _grads(recurrence, gates, w_hh, resets, carry):
    def loss(gates, w_hh, carry):
        hs, last = recurrence(gates, w_hh, resets, carry)
        # Weights make every output and both final states matter.
        return jnp.sum(jnp.sin(hs) * jnp.arange(hs.shape[-1])) + jnp.sum(last.h ** 2) + jnp.sum(jnp.cos(last.c))
    value, grads = jax.jit(jax.value_and_grad(loss, argnums=(0, 1, 2)))(gates, w_hh, carry)
    return value, grads


def test_custom_backward_equals_autodiff():
    t, b, h = 40, 5, 16
    keys = jax.random.split(jax.random.PRNGKey(0), 5)
    gates = jax.random.normal(keys[0], (t, b, 4 * h))
    w_hh = jax.random.normal(keys[1], (h, 4 * h)) * 0.3
    resets = jax.random.bernoulli(keys[2], 0.1, (t, b)).at[0].set(True)
    carry = LSTMCarry(jax.random.normal(keys[3], (b, h)), jax.random.normal(keys[4], (b, h)))

    hs_a, last_a = lstm_recurrence(gates, w_hh, resets, carry)
    hs_b, last_b = lstm_recurrence_autodiff(gates, w_hh, resets, carry)
    np.testing.assert_allclose(hs_a, hs_b, atol=1e-6)

    value_a, grads_a = _grads(lstm_recurrence, gates, w_hh, resets, carry)
    value_b, grads_b = _grads(lstm_recurrence_autodiff, gates, w_hh, resets, carry)
    np.testing.assert_allclose(value_a, value_b, rtol=1e-6)
    for a, b_ in zip(jax.tree_util.tree_leaves(grads_a), jax.tree_util.tree_leaves(grads_b)):
        np.testing.assert_allclose(a, b_, rtol=1e-4, atol=1e-5)
    # The reset at t=0 cuts the initial carry off: its gradient must be exactly zero.
    assert float(jnp.abs(grads_a[2].h).max()) == 0.0


def test_reset_zeroes_state_before_the_step():
    h = 4
    gates = jnp.ones((3, 1, 4 * h))
    w_hh = jnp.eye(h, 4 * h)
    carry = LSTMCarry.zeros(1, h)
    resets = jnp.array([[True], [False], [True]])
    hs, _ = lstm_recurrence(gates, w_hh, resets, carry)
    # Step 2 restarts from zero, so it must equal step 0 exactly.
    np.testing.assert_array_equal(hs[2], hs[0])
    assert not np.allclose(hs[1], hs[0])
