"""SAC (zone.learners.sac) and its replay buffer (zone.learners.replay): the losses on hand-worked
numbers, the squashed Gaussian against a numerical change of variables, one update against its
steps written out from the reference, the target's Polyak schedule, the ring buffer's wrap-around
and mask, the per-task gradient norms against per-task gradients taken one by one, and a small
point-to-goal task that SAC must learn."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import norm

from zone.learners import replay
from zone.learners.sac import (SAC, SACConfig, actor_loss, critic_loss, critic_target,
                               squash_log_std, squashed_gaussian, temperature_loss)

OBS_DIM, ACT_DIM, BATCH = 3, 2, 12
SMALL = SACConfig(hidden=(16, 16), batch_size=BATCH)


def random_batch(key, size=BATCH, obs_dim=OBS_DIM, act_dim=ACT_DIM) -> replay.Transition:
    k = jax.random.split(key, 5)
    return replay.Transition(
        obs=jax.random.normal(k[0], (size, obs_dim)),
        action=jax.random.uniform(k[1], (size, act_dim), minval=-1.0, maxval=1.0),
        reward=jax.random.normal(k[2], (size,)),
        next_obs=jax.random.normal(k[3], (size, obs_dim)),
        not_done=jax.random.bernoulli(k[4], 0.7, (size,)).astype(jnp.float32),
    )


@pytest.fixture(scope="module")
def small_state():
    """A fresh state of ``SMALL``'s networks, shared: compiling the orthogonal initialisation
    takes seconds. Configs with the same sizes but other optimiser settings reuse it (the Adam
    state starts at zero whatever the learning rate)."""
    return jax.jit(SAC(OBS_DIM, ACT_DIM, SMALL).init)(jax.random.PRNGKey(0))


def tree_norm(tree) -> float:
    leaves = jax.tree_util.tree_leaves(tree)
    return math.sqrt(sum(float(np.sum(np.square(leaf))) for leaf in leaves))


# -- the losses on hand-worked numbers ----------------------------------------------------------

def test_critic_target_takes_the_smaller_critic_and_stops_at_terminals():
    reward = jnp.array([1.0, -0.5, 0.0])
    not_done = jnp.array([1.0, 0.0, 1.0])
    # Critic 1's estimate is the smaller in column 0, critic 2's in columns 1 and 2.
    next_q = jnp.array([[1.5, 3.0, 2.0],
                        [2.0, -1.0, -4.0]])
    next_log_prob = jnp.array([0.2, 0.4, -1.0])
    alpha, gamma = 0.5, 0.9
    # Column 0: 1 + 0.9 * (1.5 - 0.5 * 0.2) = 1 + 0.9 * 1.4 = 2.26.
    # Column 1: terminal, the reward alone: -0.5.
    # Column 2: 0 + 0.9 * (-4 - 0.5 * (-1)) = 0.9 * (-3.5) = -3.15.
    expected = [2.26, -0.5, -3.15]
    np.testing.assert_allclose(critic_target(reward, not_done, next_q, next_log_prob, alpha, gamma),
                               expected, rtol=1e-6)


def test_critic_loss_sums_the_two_mean_squared_errors():
    q = jnp.array([[1.0, 2.0],
                   [0.0, 4.0]])
    target = jnp.array([1.0, 1.0])
    # Critic 1: errors (0, 1), mse 0.5. Critic 2: errors (-1, 3), mse (1 + 9) / 2 = 5.
    np.testing.assert_allclose(critic_loss(q, target), 5.5, rtol=1e-6)
    # Row 0 alone: 0 + 1.
    np.testing.assert_allclose(critic_loss(q, target, jnp.array([1.0, 0.0])), 1.0, rtol=1e-6)


def test_actor_loss_on_a_tiny_example():
    log_prob = jnp.array([0.5, -1.0])
    q = jnp.array([[1.0, 3.0],
                   [2.0, 0.0]])
    alpha = jnp.asarray(0.2)
    # min Q = (1, 0); rows 0.2 * 0.5 - 1 = -0.9 and 0.2 * (-1) - 0 = -0.2; mean -0.55.
    np.testing.assert_allclose(actor_loss(log_prob, q, alpha), -0.55, rtol=1e-6)
    # alpha is held fixed: no gradient reaches it. d/d log_prob_i = alpha / 2 = 0.1.
    np.testing.assert_allclose(jax.grad(actor_loss, argnums=2)(log_prob, q, alpha), 0.0)
    np.testing.assert_allclose(jax.grad(actor_loss)(log_prob, q, alpha), [0.1, 0.1], rtol=1e-6)


def test_temperature_loss_and_the_direction_it_moves_alpha():
    log_alpha = jnp.log(0.5)
    target_entropy = -1.0
    # Entropy estimate mean(-log_prob) = 2, above the target -1 by 3: loss 0.5 * 3 = 1.5, and its
    # gradient in log alpha (alpha * 3 = 1.5) is positive, so descent lowers alpha.
    high = jnp.array([-1.0, -3.0])
    np.testing.assert_allclose(temperature_loss(log_alpha, high, target_entropy), 1.5, rtol=1e-6)
    np.testing.assert_allclose(jax.grad(temperature_loss)(log_alpha, high, target_entropy), 1.5,
                               rtol=1e-6)
    # Entropy -3, below the target by 2: loss 0.5 * (-2) = -1, gradient -1: descent raises alpha.
    low = jnp.array([2.0, 4.0])
    np.testing.assert_allclose(temperature_loss(log_alpha, low, target_entropy), -1.0, rtol=1e-6)
    np.testing.assert_allclose(jax.grad(temperature_loss)(log_alpha, low, target_entropy), -1.0,
                               rtol=1e-6)
    # The log-probs are held fixed.
    log_prob_grad = jax.grad(temperature_loss, argnums=1)(log_alpha, low, target_entropy)
    np.testing.assert_allclose(log_prob_grad, 0.0)


# -- the policy ---------------------------------------------------------------------------------

def test_log_std_stays_within_its_bounds_at_extreme_outputs(small_state):
    low, high = SMALL.log_std_min, SMALL.log_std_max
    # The rescaled tanh: raw 0 -> the midpoint (-5 + 2) / 2 = -1.5.
    np.testing.assert_allclose(squash_log_std(jnp.array([-1e6, 0.0, 1e6]), low, high),
                               [low, -1.5, high], rtol=1e-6)
    sac = SAC(OBS_DIM, ACT_DIM, SMALL)
    # Every weight scaled by 1e5, so that the raw log-stds are of order +-1e5.
    huge = small_state.replace(actor_params=jax.tree_util.tree_map(lambda x: x * 1e5,
                                                                   small_state.actor_params))
    obs = jnp.concatenate([jnp.eye(OBS_DIM), -jnp.eye(OBS_DIM)]) * 10.0

    @jax.jit
    def look(state):
        dist = sac.policy(state.actor_params, obs)
        return (dist.distribution.scale_diag, dist.distribution.loc,
                sac.act(jax.random.PRNGKey(1), state, obs),
                sac.act(None, state, obs, deterministic=True))

    std, _, actions, _ = look(huge)
    assert np.all(np.isfinite(std))
    assert np.all(std >= np.exp(low) * (1 - 1e-6)) and np.all(std <= np.exp(high) * (1 + 1e-6))
    # Both bounds are reached, so the test would see a bound missing or misplaced.
    np.testing.assert_allclose([std.min(), std.max()], [np.exp(low), np.exp(high)], rtol=1e-5)
    # Actions stay in [-1, 1]; the deterministic one is tanh of the Gaussian's mean.
    assert np.all(np.abs(actions) <= 1.0)
    _, mean, _, deterministic = look(small_state)
    np.testing.assert_allclose(deterministic, np.tanh(mean), rtol=1e-6)


def test_squashed_log_prob_matches_a_numerical_change_of_variables():
    # The density of y = tanh(x), x ~ N(m, s), per dimension: the probability of [y - h, y + h],
    # which is that of [atanh(y - h), atanh(y + h)] under the Gaussian, over 2h (float64).
    mean = np.array([0.3, -1.2])
    log_std = np.array([-0.5, 0.4])
    dist = squashed_gaussian(jnp.asarray(mean, jnp.float32), jnp.asarray(log_std, jnp.float32))
    y, log_prob = dist.sample_and_log_prob(seed=jax.random.PRNGKey(3), sample_shape=(5,))
    y = np.asarray(y, np.float64)
    h = 1e-6
    std = np.exp(log_std)
    density = (norm.cdf((np.arctanh(y + h) - mean) / std)
               - norm.cdf((np.arctanh(y - h) - mean) / std)) / (2 * h)
    expected = np.log(density).sum(-1)
    np.testing.assert_allclose(log_prob, expected, rtol=1e-4)
    # log_prob of given actions (the inverse path) agrees away from the saturated ends.
    np.testing.assert_allclose(dist.log_prob(jnp.asarray(y, jnp.float32)), expected, rtol=1e-3)


# -- one update ---------------------------------------------------------------------------------

def test_update_follows_the_reference_order(small_state):
    # Adam's first step is -lr * g / (|g| + eps) (its moments are g and g^2 after bias
    # correction). With eps 1 that is close to linear in g, so the actor's step shows which
    # critics it was taken against; lr 0.1 makes the critics' step matter.
    lr = 0.1
    config = SACConfig(hidden=(16, 16), batch_size=BATCH, actor_lr=lr, critic_lr=lr, alpha_lr=lr,
                       adam_eps=1.0)
    sac = SAC(OBS_DIM, ACT_DIM, config)
    state = small_state
    batch = random_batch(jax.random.PRNGKey(1))
    key = jax.random.PRNGKey(2)
    new, metrics = jax.jit(sac.update)(key, state, batch)

    @jax.jit
    def by_hand(state):
        return written_out_update(sac, config, lr, key, state, batch)

    expected = by_hand(state)
    tol = dict(rtol=1e-5, atol=1e-6)
    alpha = config.init_temperature
    np.testing.assert_allclose(metrics["critic_loss"], expected["critic_loss"], **tol)
    np.testing.assert_allclose(metrics["actor_loss"], expected["actor_loss"], **tol)
    assert abs(float(expected["actor_loss_old_critics"]) - float(expected["actor_loss"])) > 1e-3, \
        "the critics' step should show in the actor's loss"
    np.testing.assert_allclose(metrics["alpha"], alpha, rtol=1e-6)
    np.testing.assert_allclose(metrics["entropy"], expected["entropy"], **tol)
    np.testing.assert_allclose(metrics["temperature_loss"], expected["temperature_loss"], **tol)
    for got, want in ((new.critic_params, expected["critic"]),
                      (new.actor_params, expected["actor"])):
        jax.tree_util.tree_map(lambda g, w: np.testing.assert_allclose(g, w, **tol), got, want)
    np.testing.assert_allclose(new.log_alpha, expected["log_alpha"], **tol)
    # After one update (an odd count) the targets have not moved.
    jax.tree_util.tree_map(np.testing.assert_array_equal, new.target_critic_params,
                           state.target_critic_params)
    assert int(new.step) == 1


def written_out_update(sac, config, lr, key, state, batch) -> dict:
    """One update's steps in the reference's order (sac.py:215-239), from the networks up."""

    def adam_first_step(params, grads):
        return jax.tree_util.tree_map(lambda p, g: p - lr * g / (jnp.abs(g) + 1.0), params, grads)

    next_key, action_key = jax.random.split(key)
    alpha = config.init_temperature
    # 1. The critics, against the target built from the current actor and the target critics.
    next_action, next_log_prob = sac.policy(state.actor_params, batch.next_obs) \
        .sample_and_log_prob(seed=next_key)
    next_q = sac.q_values(state.target_critic_params, batch.next_obs, next_action)
    y = batch.reward + config.gamma * batch.not_done * (jnp.minimum(next_q[0], next_q[1])
                                                        - alpha * next_log_prob)

    def mse_sum(critic_params):
        q = sac.q_values(critic_params, batch.obs, batch.action)
        return jnp.mean((q[0] - y) ** 2) + jnp.mean((q[1] - y) ** 2)

    critic = adam_first_step(state.critic_params, jax.grad(mse_sum)(state.critic_params))

    # 2. The actor, against the critics just stepped.
    def policy_loss(actor_params, critic_params):
        action, log_prob = sac.policy(actor_params, batch.obs).sample_and_log_prob(seed=action_key)
        q = sac.q_values(critic_params, batch.obs, action)
        return jnp.mean(alpha * log_prob - jnp.minimum(q[0], q[1])), log_prob

    (loss, log_prob), actor_grads = jax.value_and_grad(policy_loss, has_aux=True)(
        state.actor_params, critic)
    actor = adam_first_step(state.actor_params, actor_grads)
    # 3. The temperature, from the actor pass before its step: d/d log alpha = alpha * gap, the
    # target entropy -ACT_DIM.
    gap = jnp.mean(-log_prob) + ACT_DIM
    log_alpha = jnp.log(alpha) - lr * alpha * gap / (jnp.abs(alpha * gap) + 1.0)
    return {"critic": critic, "actor": actor, "log_alpha": log_alpha,
            "critic_loss": mse_sum(state.critic_params), "actor_loss": loss,
            "actor_loss_old_critics": policy_loss(state.actor_params, state.critic_params)[0],
            "entropy": -jnp.mean(log_prob), "temperature_loss": alpha * gap}


def test_target_moves_every_second_update_by_polyak_tau(small_state):
    tau = 0.25
    sac = SAC(OBS_DIM, ACT_DIM, SACConfig(hidden=(16, 16), batch_size=BATCH, tau=tau,
                                          critic_lr=1e-2))
    state = small_state
    # The targets start as copies of the critics.
    jax.tree_util.tree_map(np.testing.assert_array_equal, state.target_critic_params,
                           state.critic_params)
    update = jax.jit(sac.update)
    expected = jax.tree_util.tree_map(np.asarray, state.target_critic_params)
    for count in range(1, 6):
        batch = random_batch(jax.random.PRNGKey(10 + count))
        state, _ = update(jax.random.PRNGKey(count), state, batch)
        if count % 2 == 0:
            expected = jax.tree_util.tree_map(lambda t, c: tau * np.asarray(c) + (1 - tau) * t,
                                              expected, state.critic_params)
        jax.tree_util.tree_map(lambda g, w: np.testing.assert_allclose(g, w, rtol=1e-6, atol=1e-7),
                               state.target_critic_params, expected)
    # The critics did move, so an unmoved target would have failed at count 2.
    assert tree_norm(jax.tree_util.tree_map(lambda t, c: np.asarray(t) - np.asarray(c),
                                            state.target_critic_params, state.critic_params)) > 1e-3


# -- the replay buffer --------------------------------------------------------------------------

def numbered(start: int, count: int, obs_dim: int = 2, act_dim: int = 1) -> replay.Transition:
    """Transitions whose every field is the row's number (start, start + 1, ...)."""
    ids = jnp.arange(start, start + count, dtype=jnp.float32)
    return replay.Transition(obs=jnp.repeat(ids[:, None], obs_dim, 1),
                             action=jnp.repeat(ids[:, None], act_dim, 1), reward=ids,
                             next_obs=jnp.repeat(ids[:, None], obs_dim, 1) + 0.5,
                             not_done=jnp.ones_like(ids))


def test_replay_wraps_around_at_the_capacity():
    add = jax.jit(replay.add)
    buffer = add(replay.init(5, 2, 1), numbered(0, 3))
    np.testing.assert_array_equal(buffer.reward, [0, 1, 2, 0, 0])
    assert (int(buffer.position), int(buffer.size)) == (3, 3)
    # Rows 3 and 4 fill the end, rows 5 and 6 overwrite slots 0 and 1.
    buffer = add(buffer, numbered(3, 4))
    np.testing.assert_array_equal(buffer.reward, [5, 6, 2, 3, 4])
    np.testing.assert_array_equal(buffer.obs[:, 0], [5, 6, 2, 3, 4])
    np.testing.assert_array_equal(buffer.next_obs[:, 1], [5.5, 6.5, 2.5, 3.5, 4.5])
    assert (int(buffer.position), int(buffer.size)) == (2, 5)
    with pytest.raises(ValueError):
        replay.add(buffer, numbered(0, 6))


def test_replay_mask_keeps_masked_transitions_out():
    add = jax.jit(replay.add)
    buffer = add(replay.init(6, 2, 1), numbered(10, 2))
    buffer = add(buffer, numbered(20, 5), jnp.array([True, False, True, False, True]))
    # The kept rows 20, 22, 24 are packed from slot 2; rows 21 and 23 are nowhere.
    np.testing.assert_array_equal(buffer.reward, [10, 11, 20, 22, 24, 0])
    np.testing.assert_array_equal(buffer.action[:, 0], [10, 11, 20, 22, 24, 0])
    assert (int(buffer.position), int(buffer.size)) == (5, 5)
    # An all-False mask changes nothing.
    unchanged = add(buffer, numbered(30, 3), jnp.zeros(3, bool))
    jax.tree_util.tree_map(np.testing.assert_array_equal, unchanged, buffer)
    # Kept rows wrap around too: 40 goes to slot 5, 42 to slot 0.
    wrapped = add(buffer, numbered(40, 3), jnp.array([True, False, True]))
    np.testing.assert_array_equal(wrapped.reward, [42, 11, 20, 22, 24, 40])
    assert (int(wrapped.position), int(wrapped.size)) == (1, 6)


def test_replay_samples_only_filled_slots():
    buffer = replay.add(replay.init(10, 2, 1), numbered(1, 3))
    batch = jax.jit(replay.sample, static_argnums=2)(jax.random.PRNGKey(0), buffer, 600)
    assert batch.obs.shape == (600, 2) and batch.action.shape == (600, 1)
    values, counts = np.unique(np.asarray(batch.reward), return_counts=True)
    np.testing.assert_array_equal(values, [1, 2, 3])
    # Uniform: each of the three slots about 200 times (a 5-sigma band).
    assert np.all(np.abs(counts - 200) < 5 * math.sqrt(600 * (1 / 3) * (2 / 3))), counts
    # Rows stay whole: every field of a sampled row comes from one slot.
    np.testing.assert_array_equal(batch.obs[:, 0], batch.reward)
    np.testing.assert_array_equal(batch.next_obs[:, 0], batch.reward + 0.5)


# -- per-task gradient norms --------------------------------------------------------------------

def test_loss_gradient_norms_equal_separately_computed_gradients(small_state):
    sac = SAC(OBS_DIM, ACT_DIM, SMALL)
    # One update first, so the targets and critics are no longer at their start.
    state, _ = jax.jit(sac.update)(jax.random.PRNGKey(1), small_state,
                                   random_batch(jax.random.PRNGKey(2)))
    alpha = 0.3
    state = state.replace(log_alpha=jnp.log(alpha))
    batch = random_batch(jax.random.PRNGKey(3))
    num_tasks = 4
    # Task 3 has no rows.
    task_ids = jnp.array([0, 1, 2, 0, 1, 2, 0, 0, 1, 2, 2, 2])
    key = jax.random.PRNGKey(4)
    norms = jax.jit(sac.loss_gradient_norms, static_argnums=4)(key, state, batch, task_ids,
                                                               num_tasks)
    assert norms.shape == (num_tasks,)

    # Each task by itself: the whole batch's per-row losses (so every row keeps its noise), the
    # task's rows picked out by index and averaged, each loss differentiated in what it trains.
    rows = [np.flatnonzero(np.asarray(task_ids) == task) for task in range(num_tasks)]
    assert rows[3].size == 0
    np.testing.assert_allclose(norms[3], 0.0, atol=1e-7)

    @jax.jit
    def task_gradients(state):
        next_key, action_key = jax.random.split(key)
        next_action, next_log_prob = sac.policy(state.actor_params, batch.next_obs) \
            .sample_and_log_prob(seed=next_key)
        next_q = sac.q_values(state.target_critic_params, batch.next_obs, next_action)
        y = batch.reward + SMALL.gamma * batch.not_done * (next_q.min(0) - alpha * next_log_prob)

        def critic_part(critic_params, task_rows):
            q = sac.q_values(critic_params, batch.obs, batch.action)
            return jnp.sum((q - y) ** 2, axis=0)[task_rows].mean()

        def actor_part(actor_params, task_rows):
            action, log_prob = sac.policy(actor_params, batch.obs) \
                .sample_and_log_prob(seed=action_key)
            q = sac.q_values(state.critic_params, batch.obs, action)
            return (alpha * log_prob - q.min(0))[task_rows].mean()

        return [(jax.grad(actor_part)(state.actor_params, task_rows),
                 jax.grad(critic_part)(state.critic_params, task_rows)) for task_rows in rows[:3]]

    for task, (actor_grads, critic_grads) in enumerate(task_gradients(state)):
        expected = math.hypot(tree_norm(actor_grads), tree_norm(critic_grads))
        np.testing.assert_allclose(norms[task], expected, rtol=1e-5)
    assert len(set(np.round(np.asarray(norms[:3]), 5))) == 3, norms


# -- learning -----------------------------------------------------------------------------------

# A point on [-1, 1] that must reach its goal g: obs (x, g), x' = clip(x + STEP * a), reward
# -|x' - g| every step, episodes of HORIZON steps cut by the time limit (not_done 1 throughout:
# a cut bootstraps). A random policy wanders (about -10 a episode); one that heads for the goal
# reaches it in a few steps (about -1).
STEP, HORIZON, NUM_ENVS = 0.25, 16, 4
# A few thousand environment steps: SEED iterations of acting only, then one update an iteration.
ITERATIONS, SEED_ITERATIONS, EVAL_EPISODES = 1000, 100, 256
LEARN = SACConfig(hidden=(64, 64), batch_size=128, actor_lr=1e-3, critic_lr=1e-3, alpha_lr=1e-3)


def point_reset(key, n):
    position_key, goal_key = jax.random.split(key)
    return (jax.random.uniform(position_key, (n,), minval=-1.0, maxval=1.0),
            jax.random.uniform(goal_key, (n,), minval=-1.0, maxval=1.0))


def point_step(x, goal, action):
    x = jnp.clip(x + STEP * action[..., 0], -1.0, 1.0)
    return x, -jnp.abs(x - goal)


def test_sac_learns_to_reach_a_goal():
    sac = SAC(2, 1, LEARN)

    def episode_return(key, state, uniform: bool):
        x, goal = point_reset(key, EVAL_EPISODES)

        def body(carry, k):
            x, total = carry
            action = (jax.random.uniform(k, (EVAL_EPISODES, 1), minval=-1.0, maxval=1.0) if uniform
                      else sac.act(k, state, jnp.stack([x, goal], -1), deterministic=True))
            x, reward = point_step(x, goal, action)
            return (x, total + reward), None

        (_, total), _ = jax.lax.scan(body, (x, jnp.zeros(EVAL_EPISODES)),
                                     jax.random.split(key, HORIZON))
        return total.mean()

    def iteration(carry, key, learn: bool):
        state, buffer, x, goal, t = carry
        act_key, reset_key, sample_key, update_key = jax.random.split(key, 4)
        obs = jnp.stack([x, goal], -1)
        action = sac.act(act_key, state, obs)
        next_x, reward = point_step(x, goal, action)
        buffer = replay.add(buffer, replay.Transition(obs, action, reward,
                                                      jnp.stack([next_x, goal], -1),
                                                      jnp.ones(NUM_ENVS)))
        t = t + 1
        new_x, new_goal = point_reset(reset_key, NUM_ENVS)
        cut = t % HORIZON == 0
        x, goal = jnp.where(cut, new_x, next_x), jnp.where(cut, new_goal, goal)
        if learn:
            state, _ = sac.update(update_key, state, replay.sample(sample_key, buffer,
                                                                  LEARN.batch_size))
        return (state, buffer, x, goal, t), None

    @jax.jit
    def train(key):
        init_key, reset_key, seed_key, learn_key, eval_key = jax.random.split(key, 5)
        x, goal = point_reset(reset_key, NUM_ENVS)
        carry = (sac.init(init_key), replay.init(NUM_ENVS * ITERATIONS, 2, 1), x, goal,
                 jnp.zeros((), jnp.int32))
        carry, _ = jax.lax.scan(lambda c, k: iteration(c, k, False), carry,
                                jax.random.split(seed_key, SEED_ITERATIONS))
        carry, _ = jax.lax.scan(lambda c, k: iteration(c, k, True), carry,
                                jax.random.split(learn_key, ITERATIONS - SEED_ITERATIONS))
        return episode_return(eval_key, carry[0], True), episode_return(eval_key, carry[0], False)

    random_return, trained_return = (float(v) for v in train(jax.random.PRNGKey(0)))
    assert trained_return > random_return / 3, (
        f"SAC's return {trained_return:.2f} after {NUM_ENVS * ITERATIONS} steps vs a random "
        f"policy's {random_return:.2f}")
