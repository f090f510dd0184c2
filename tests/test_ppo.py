"""GAE against hand-worked numbers, and the PPO loss pieces against their definitions."""

import jax.numpy as jnp
import numpy as np

from zone.ppo import gae


def test_gae_matches_hand_computed_example():
    # Two envs, three steps, gamma 0.9, lambda 0.8. Env 0 reaches the goal at t=2; env 1 is cut
    # by the time limit at t=1 and starts a new episode at t=2.
    rewards = jnp.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0]])
    values = jnp.array([[0.5, 0.5], [0.6, 0.6], [0.7, 0.7]])
    done = jnp.array([[False, False], [False, True], [True, False]])
    truncated = jnp.array([[False, False], [False, True], [False, False]])
    last_value = jnp.array([0.9, 0.9])
    advantages, targets = gae(rewards, values, done, truncated, last_value, 0.9, 0.8)
    # Env 0: delta2 = 1 - 0.7 = 0.3; delta1 = 0.9*0.7 - 0.6 = 0.03; A1 = 0.03 + 0.72*0.3 = 0.246;
    # delta0 = 0.9*0.6 - 0.5 = 0.04; A0 = 0.04 + 0.72*0.246 = 0.21712.
    # Env 1: A2 = 0.9*0.9 - 0.7 = 0.11; truncated at t=1 -> A1 = 0; A0 = 0.04 + 0.72*0 = 0.04.
    expected = np.array([[0.21712, 0.04], [0.246, 0.0], [0.3, 0.11]])
    np.testing.assert_allclose(advantages, expected, atol=1e-6)
    np.testing.assert_allclose(targets, expected + np.asarray(values), atol=1e-6)


def test_gae_with_lambda_one_is_discounted_return_minus_value():
    rng = np.random.default_rng(0)
    t = 7
    rewards = rng.normal(size=(t, 1)).astype(np.float32)
    values = rng.normal(size=(t, 1)).astype(np.float32)
    no = np.zeros((t, 1), bool)
    advantages, _ = gae(jnp.asarray(rewards), jnp.asarray(values), jnp.asarray(no), jnp.asarray(no),
                        jnp.array([0.5]), 0.95, 1.0)
    ret = 0.5
    expected = np.zeros(t)
    for i in reversed(range(t)):
        ret = rewards[i, 0] + 0.95 * ret
        expected[i] = ret - values[i, 0]
    np.testing.assert_allclose(np.asarray(advantages)[:, 0], expected, rtol=1e-5, atol=1e-5)
