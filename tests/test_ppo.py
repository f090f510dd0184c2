"""GAE against hand-worked numbers in each way of ending an episode, and against a transcription
of ucl-dark/paired's return computation (its RolloutStorage) as an independent oracle."""

import jax.numpy as jnp
import numpy as np
import pytest

from zone.learners.ppo import ADVANTAGE_EPS, PPOConfig, gae, learning_rate, make_batch, make_optimizer

# Two envs, four steps, gamma 0.9, lambda 0.8. Env 0 is cut by the time limit at t=1 and its
# next episode is still running when the rollout ends at t=3. Env 1 reaches the goal at t=2
# (reward 1) and its next episode is running at the end.
REWARDS = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
VALUES = np.array([[0.5, 0.5], [0.6, 0.6], [0.7, 0.7], [0.8, 0.8]])
DONE = np.array([[False, False], [True, False], [False, True], [False, False]])
TRUNCATED = np.array([[False, False], [True, False], [False, False], [False, False]])
LAST_VALUE = np.array([0.9, 0.9])
GAMMA, LAM = 0.9, 0.8

# Hand-worked, gamma * lambda = 0.72.
# Env 1 is the same in every mode but at t=3: A2 = 1 - 0.7 = 0.3; A1 = (0.9*0.7 - 0.6) + 0.72*0.3
# = 0.246; A0 = (0.9*0.6 - 0.5) + 0.72*0.246 = 0.21712. Its t=3: -0.8 unbootstrapped, 0.9*0.9 -
# 0.8 = 0.01 bootstrapped.
# Env 0, reference (both ends terminal): A3 = -0.8; A2 = (0.9*0.8 - 0.7) + 0.72*(-0.8) = -0.556;
# A1 = -0.6 (a terminal with no reward); A0 = 0.04 + 0.72*(-0.6) = -0.392.
# Env 0, both bootstrapped: A3 = 0.01; A2 = 0.02 + 0.72*0.01 = 0.0272; A1 = 0 (the cut step);
# A0 = 0.04 + 0.72*0 = 0.04.
# Env 0, time limit terminal and rollout end bootstrapped (jaxued's rule): A3 = 0.01;
# A2 = 0.0272; A1 = -0.6; A0 = -0.392.
EXPECTED = {
    (False, False): [[-0.392, 0.21712], [-0.6, 0.246], [-0.556, 0.3], [-0.8, -0.8]],
    (True, True): [[0.04, 0.21712], [0.0, 0.246], [0.0272, 0.3], [0.01, 0.01]],
    (False, True): [[-0.392, 0.21712], [-0.6, 0.246], [0.0272, 0.3], [0.01, 0.01]],
}


@pytest.mark.parametrize("time_limits,rollout_end", sorted(EXPECTED))
def test_gae_matches_hand_worked_returns(time_limits, rollout_end):
    advantages, targets = gae(jnp.asarray(REWARDS), jnp.asarray(VALUES), jnp.asarray(DONE),
                              jnp.asarray(TRUNCATED), jnp.asarray(LAST_VALUE), GAMMA, LAM,
                              bootstrap_time_limits=time_limits, bootstrap_rollout_end=rollout_end)
    expected = np.array(EXPECTED[time_limits, rollout_end])
    np.testing.assert_allclose(advantages, expected, atol=1e-6)
    np.testing.assert_allclose(targets, expected + VALUES, atol=1e-6)


def reference_storage_returns(rewards, values, done, truncated, truncated_values, next_value,
                              gamma, lam):
    """ucl-dark/paired's computation for one env, written out: masks forced to 0 after the
    rollout's last step, value predictions replaced by the truncated observation's value where
    ``bad_masks`` is 0, GAE over those, and PPO's advantage as returns minus the stored values."""
    t_len = len(rewards)
    masks, bad_masks = np.ones(t_len + 1), np.ones(t_len + 1)
    for t in range(t_len):
        last = t == t_len - 1
        masks[t + 1] = 0.0 if (done[t] or last) else 1.0
        bad_masks[t + 1] = 0.0 if (truncated[t] or (last and not done[t])) else 1.0
    value_preds = np.append(values, next_value)
    used = np.where(bad_masks == 0, truncated_values, value_preds)
    returns, running = np.zeros(t_len), 0.0
    for t in reversed(range(t_len)):
        delta = rewards[t] + gamma * used[t + 1] * masks[t + 1] - used[t]
        running = delta + gamma * lam * masks[t + 1] * running
        returns[t] = running + used[t]
    return returns - values, returns


def test_reference_mode_equals_the_reference_storage_on_random_rollouts():
    rng = np.random.default_rng(0)
    t_len, envs = 40, 6
    done = rng.random((t_len, envs)) < 0.15
    truncated = done & (rng.random((t_len, envs)) < 0.5)
    rewards = np.where(done & ~truncated, rng.random((t_len, envs)), 0.0)
    values = rng.normal(size=(t_len, envs))
    last_value = rng.normal(size=envs)
    advantages, targets = gae(jnp.asarray(rewards), jnp.asarray(values), jnp.asarray(done),
                              jnp.asarray(truncated), jnp.asarray(last_value), 0.995, 0.95)
    for b in range(envs):
        # Any values of the truncated observations: the reference's result must not depend on them.
        truncated_values = rng.normal(size=t_len + 1) * 10
        ref_adv, ref_ret = reference_storage_returns(
            rewards[:, b], values[:, b], done[:, b], truncated[:, b], truncated_values,
            last_value[b], 0.995, 0.95)
        np.testing.assert_allclose(np.asarray(advantages)[:, b], ref_adv, atol=1e-5)
        np.testing.assert_allclose(np.asarray(targets)[:, b], ref_ret, atol=1e-5)


def test_gae_with_lambda_one_is_discounted_return_minus_value():
    rng = np.random.default_rng(0)
    t = 7
    rewards = rng.normal(size=(t, 1)).astype(np.float32)
    values = rng.normal(size=(t, 1)).astype(np.float32)
    no = np.zeros((t, 1), bool)
    advantages, _ = gae(jnp.asarray(rewards), jnp.asarray(values), jnp.asarray(no), jnp.asarray(no),
                        jnp.array([0.5]), 0.95, 1.0, bootstrap_rollout_end=True)
    ret = 0.5
    expected = np.zeros(t)
    for i in reversed(range(t)):
        ret = rewards[i, 0] + 0.95 * ret
        expected[i] = ret - values[i, 0]
    np.testing.assert_allclose(np.asarray(advantages)[:, 0], expected, rtol=1e-5, atol=1e-5)


def test_advantages_are_normalised_as_the_reference_does():
    from zone.learners.rollout import RolloutEnd, Trajectory

    rng = np.random.default_rng(1)
    shape = (5, 3)
    zeros = jnp.zeros(shape, bool)
    trajectory = Trajectory(obs=None, resets=zeros, actions=jnp.zeros(shape, jnp.int32),
                            log_probs=jnp.zeros(shape), values=jnp.asarray(rng.normal(size=shape)),
                            rewards=jnp.asarray(rng.normal(size=shape)), done=zeros,
                            truncated=zeros, solved=zeros)
    end = RolloutEnd(obs=None, state=None, resets=None, carry=None, value=jnp.zeros(3))
    batch = make_batch(trajectory, end, PPOConfig())
    raw, _ = gae(trajectory.rewards, trajectory.values, zeros, zeros, end.value, 0.995, 0.95)
    raw = np.asarray(raw)
    # PyTorch's Tensor.std is the unbiased one (n - 1).
    expected = (raw - raw.mean()) / (raw.std(ddof=1) + ADVANTAGE_EPS)
    np.testing.assert_allclose(batch.advantages, expected, rtol=1e-5, atol=1e-6)
    assert ADVANTAGE_EPS == 1e-5


def test_the_linear_schedule_is_jaxueds_over_gradient_steps_applied():
    # JaxUED's linear_schedule: lr * (1 - (count // (minibatches * epochs)) / num_updates).
    # Two epochs of three minibatches are six steps an update; four updates: 1, .75, .5, .25, 0.
    config = PPOConfig(learning_rate=2.0, epochs=2, minibatches=3, lr_schedule="linear",
                       anneal_updates=4)
    rate = learning_rate(config)
    assert [float(rate(k)) for k in (0, 5, 6, 11, 12, 18, 23, 24)] == \
        [2.0, 2.0, 1.5, 1.5, 1.0, 0.5, 0.5, 0.0]
    assert learning_rate(PPOConfig(learning_rate=2.0)) == 2.0
    with pytest.raises(ValueError, match="anneal_updates"):
        learning_rate(PPOConfig(lr_schedule="linear"))


@pytest.mark.parametrize("schedule, moves_after_the_first_update", [("constant", True),
                                                                   ("linear", False)])
def test_the_optimiser_follows_the_schedule(schedule, moves_after_the_first_update):
    # Annealed over one update of one step, the second step's learning rate is 0.
    config = PPOConfig(epochs=1, minibatches=1, lr_schedule=schedule, anneal_updates=1)
    tx = make_optimizer(config)
    params = {"w": jnp.ones(3)}
    state = tx.init(params)
    grads = {"w": jnp.array([0.1, -0.2, 0.3])}
    moved = []
    for _ in range(2):
        updates, state = tx.update(grads, state, params)
        moved.append(bool(jnp.any(updates["w"] != 0)))
    assert moved == [True, moves_after_the_first_update]


def test_a_run_anneals_over_its_own_update_count():
    from zone.run.config import preset, replace_nested
    from zone.run.loops import updates_for, with_schedule_lengths
    config = replace_nested(preset("cpu", "paired"), {"ppo": {"lr_schedule": "linear"},
                                                      "paired": {"ppo": {"lr_schedule": "linear"}}})
    built = with_schedule_lengths(config)
    assert built.ppo.anneal_updates == built.paired.ppo.anneal_updates == updates_for(config)
    named = replace_nested(config, {"ppo": {"anneal_updates": 7}})
    assert with_schedule_lengths(named).ppo.anneal_updates == 7
    assert with_schedule_lengths(preset("cpu", "paired")) == preset("cpu", "paired")
