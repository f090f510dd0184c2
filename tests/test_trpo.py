"""TRPO (zone.learners.trpo), rllab's linear baseline (zone.learners.baselines) and the Gaussian
MLP policy (zone.nets.mlp), each against an independent oracle: numpy's linear algebra, the analytic
Fisher matrix of a linear-Gaussian policy, closed-form Gaussian formulas, a transcription of
rllab's per-path sample processing, and a tiny task that TRPO must learn."""

import math

import distrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zone.learners import baselines, trpo
from zone.nets.mlp import GaussianMLPPolicy

# Large enough that a Fisher product without it would fail the comparisons below.
DAMPING = 0.1


# The conjugate gradient.

def test_conjugate_gradient_matches_numpy_solve():
    rng = np.random.default_rng(0)
    size = 8
    m = rng.normal(size=(size, size))
    # Well conditioned (eigenvalues in [size, ~5 size]), so 10 float32 iterations converge.
    matrix = m @ m.T + size * np.eye(size)
    b = rng.normal(size=size)
    x = trpo.conjugate_gradient(lambda v: jnp.asarray(matrix, jnp.float32) @ v,
                                jnp.asarray(b, jnp.float32), iters=10)
    np.testing.assert_allclose(x, np.linalg.solve(matrix, b), rtol=1e-4, atol=1e-6)


def test_conjugate_gradient_stops_at_the_residual_tolerance():
    # With b = 0 the residual starts below the tolerance: x stays 0 (no 0 / 0 division).
    x = trpo.conjugate_gradient(lambda v: 2.0 * v, jnp.zeros(3), iters=10)
    np.testing.assert_array_equal(x, np.zeros(3))
    # A multiple of the identity is solved in one iteration, after which the residual is 0.
    b = jnp.array([1.0, -2.0, 3.0])
    np.testing.assert_allclose(trpo.conjugate_gradient(lambda v: 4.0 * v, b, iters=1), b / 4.0,
                               rtol=1e-6)


# A linear-Gaussian policy: mean W x (W of shape (A, D)), fixed std SIGMA.
#
# Its Fisher matrix, derived: for two Gaussians with the same std, KL(old || new) =
# sum_a (mu_old_a - mu_new_a)^2 / (2 sigma^2), with mu_a = W_a . x_i. The mean over the N samples
# is (1 / N) sum_i sum_a ((W_old_a - W_a) . x_i)^2 / (2 sigma^2); its Hessian in row W_a is
# (1 / N) sum_i x_i x_i^T / sigma^2 = X^T X / (N sigma^2), and rows of different outputs do not
# mix. Flattened row-major (index a * D + d), F = kron(I_A, X^T X / (N sigma^2)).
#
# The surrogate's gradient at W_old: d/dW_a of -mean(A_i * ratio_i) with d ratio_i / dW_a =
# (a_ia - mu_ia) x_i / sigma^2 at the old parameters, so g_a = -(1/N) sum_i A_i (a_ia - mu_ia) x_i
# / sigma^2.

SIGMA = 0.7
OBS_DIM, ACT_DIM, T, B = 3, 2, 5, 4


def linear_policy(params, obs, resets=None, carry=None):
    mean = obs @ params["w"].T
    return (distrax.MultivariateNormalDiag(mean, jnp.full(mean.shape, SIGMA)),
            jnp.zeros(obs.shape[:-1]), carry)


def linear_problem(seed):
    rng = np.random.default_rng(seed)
    w = rng.normal(size=(ACT_DIM, OBS_DIM))
    obs = rng.normal(size=(T, B, OBS_DIM))
    actions = obs @ w.T + SIGMA * rng.normal(size=(T, B, ACT_DIM))
    advantages = rng.normal(size=(T, B))
    batch = trpo.make_batch(jnp.asarray(obs, jnp.float32), jnp.asarray(actions, jnp.float32),
                            jnp.asarray(advantages, jnp.float32))
    return w, obs, actions, advantages, batch


def analytic_fisher_and_gradient(w, obs, actions, advantages):
    x = obs.reshape(-1, OBS_DIM)
    n = len(x)
    fisher = np.kron(np.eye(ACT_DIM), x.T @ x / (n * SIGMA ** 2))
    residual = actions.reshape(-1, ACT_DIM) - x @ w.T
    gradient = -(advantages.reshape(-1, 1, 1) * residual[:, :, None] * x[:, None, :]).mean(0)
    return fisher, gradient.reshape(-1) / SIGMA ** 2


def test_fisher_vector_product_and_cg_match_the_analytic_natural_gradient():
    w, obs, actions, advantages, batch = linear_problem(1)
    params = {"w": jnp.asarray(w, jnp.float32)}
    fisher, gradient = analytic_fisher_and_gradient(w, obs, actions, advantages)
    obj = trpo.objectives(params, linear_policy, batch)
    product = trpo.fisher_vector_product(lambda f: obj.loss_and_kl(f)[1], obj.flat, DAMPING)

    v = np.random.default_rng(2).normal(size=ACT_DIM * OBS_DIM)
    damped = fisher + DAMPING * np.eye(len(v))
    # Compiled, as TRPO's update runs them (one program each, not every operation's own).
    np.testing.assert_allclose(jax.jit(product)(jnp.asarray(v, jnp.float32)), damped @ v,
                               rtol=1e-4, atol=1e-6)

    g = jax.jit(jax.grad(lambda f: obj.loss_and_kl(f)[0]))(obj.flat)
    np.testing.assert_allclose(g, gradient, rtol=1e-4, atol=1e-6)
    natural = jax.jit(lambda b: trpo.conjugate_gradient(product, b, iters=10))(g)
    np.testing.assert_allclose(natural, np.linalg.solve(damped, gradient), rtol=1e-3, atol=1e-5)


def test_full_step_is_the_scaled_natural_gradient():
    # The KL of this policy is exactly quadratic, so the full step's KL is max_kl * s^T F s /
    # s^T (F + damping) s < max_kl: the first ratio is accepted whenever the loss improves.
    w, obs, actions, advantages, batch = linear_problem(3)
    config = trpo.TRPOConfig()
    new_params, metrics = jax.jit(lambda p, b: trpo.update(None, p, linear_policy, b, config))(
        {"w": jnp.asarray(w, jnp.float32)}, batch)
    fisher, gradient = analytic_fisher_and_gradient(w, obs, actions, advantages)
    damped = fisher + config.cg_damping * np.eye(len(gradient))
    s = np.linalg.solve(damped, gradient)
    beta = math.sqrt(2 * config.max_kl / (s @ damped @ s))
    assert metrics["accepted"] == 1.0 and metrics["backtracks"] == 0.0
    np.testing.assert_allclose(new_params["w"], w - beta * s.reshape(w.shape), rtol=1e-3,
                               atol=1e-5)
    expected_kl = 0.5 * beta ** 2 * s @ fisher @ s
    np.testing.assert_allclose(metrics["kl"], expected_kl, rtol=1e-3)


# The line search on MLP policies.

def gaussian_kl(mean_old, std_old, mean_new, std_new):
    """KL(old || new) of diagonal Gaussians, summed over the last axis (closed form)."""
    return (np.log(std_new / std_old)
            + (std_old ** 2 + (mean_old - mean_new) ** 2) / (2 * std_new ** 2) - 0.5).sum(-1)


def surrogate_loss(policy, params_old, params_new, batch):
    old, _, _ = policy.apply(params_old, batch.obs)
    new, _, _ = policy.apply(params_new, batch.obs)
    log_ratio = np.asarray(new.log_prob(batch.actions), np.float64) - np.asarray(
        old.log_prob(batch.actions), np.float64)
    return -(np.exp(log_ratio) * np.asarray(batch.advantages)).mean()


@pytest.mark.parametrize("max_kl", [0.01, 1.0])
def test_accepted_steps_keep_mean_kl_within_max_kl(max_kl):
    policy = GaussianMLPPolicy(ACT_DIM, hidden=(8, 8))
    config = trpo.TRPOConfig(max_kl=max_kl)
    step = jax.jit(lambda params, batch: trpo.update(None, params, policy.apply, batch, config))
    backtracked = 0
    for seed in range(4):
        keys = jax.random.split(jax.random.PRNGKey(seed), 4)
        obs = jax.random.normal(keys[0], (T, B, OBS_DIM))
        params = policy.init(keys[1], obs)
        actions = policy.apply(params, obs)[0].sample(seed=keys[2])
        batch = trpo.make_batch(obs, actions, jax.random.normal(keys[3], (T, B)))
        new_params, metrics = step(params, batch)
        assert metrics["accepted"] == 1.0
        backtracked += metrics["backtracks"] > 0
        old, _, _ = policy.apply(params, obs)
        new, _, _ = policy.apply(new_params, obs)
        kl = gaussian_kl(*(np.asarray(x, np.float64) for x in (
            old.mean(), old.stddev(), new.mean(), new.stddev()))).mean()
        assert kl <= max_kl * (1 + 1e-4)
        np.testing.assert_allclose(metrics["kl"], kl, rtol=1e-3)
        assert surrogate_loss(policy, params, new_params, batch) < surrogate_loss(
            policy, params, params, batch)
    if max_kl == 1.0:
        # A KL bound this wide is far outside the quadratic model: the search must backtrack.
        assert backtracked > 0


def test_parameters_unchanged_when_no_step_improves_the_loss():
    # One action dimension, mean = w (the observation is ignored), std 1. Two actions at
    # w0 +- 3 with advantage -1 make the surrogate sharply convex in w (curvature ~5.3), and a
    # third, slightly off w0, gives it a tiny slope (~3e-4): the loss improves only within
    # ~1e-4 of w0, while the smallest step tried is 0.8^14 * sqrt(2 * 0.01) ~ 0.006.
    w0 = 0.5

    def constant_policy(params, obs, resets=None, carry=None):
        mean = jnp.broadcast_to(params["w"], obs.shape[:-1] + (1,))
        return distrax.MultivariateNormalDiag(mean, jnp.ones_like(mean)), None, carry

    actions = np.array([w0 - 3.0, w0 + 3.0, w0 + 0.1]).reshape(3, 1, 1)
    advantages = np.array([-1.0, -1.0, 0.01]).reshape(3, 1)
    batch = trpo.make_batch(jnp.zeros((3, 1, 1)), jnp.asarray(actions, jnp.float32),
                            jnp.asarray(advantages, jnp.float32))
    config = trpo.TRPOConfig()

    def numpy_loss(w):
        ratio = np.exp(((actions - w0) ** 2 - (actions - w) ** 2) / 2)[..., 0]
        return -(ratio * advantages).mean()

    # The premise, checked directly: no step the search tries, either way, improves the loss.
    largest = math.sqrt(2 * config.max_kl / (1 + config.cg_damping))
    for k in range(config.max_backtracks):
        for sign in (1, -1):
            assert numpy_loss(w0 + sign * config.backtrack_ratio ** k * largest) >= numpy_loss(w0)

    params = {"w": jnp.array([w0], jnp.float32)}
    new_params, metrics = jax.jit(
        lambda p, b: trpo.update(None, p, constant_policy, b, config))(params, batch)
    np.testing.assert_array_equal(new_params["w"], params["w"])
    assert metrics["accepted"] == 0.0 and metrics["kl"] == 0.0
    assert metrics["backtracks"] == config.max_backtracks - 1
    assert metrics["loss_after"] == metrics["loss_before"]


# Returns and advantages against rllab's per-path computation (sampler/base.py), transcribed.

def rllab_paths_advantages(rewards, done, baselines_, gamma, lam):
    """Splits each environment's column into paths at the done flags (a path still running at
    the end is cut there), appends 0 to each path's baselines and discounts the deltas, as
    process_samples does path by path; then centres over all steps (util.center_advantages)."""
    t_len, b_len = rewards.shape
    raw = np.zeros((t_len, b_len))
    for env in range(b_len):
        start = 0
        for t in range(t_len):
            if done[t, env] or t == t_len - 1:
                r = rewards[start:t + 1, env]
                b = np.append(baselines_[start:t + 1, env], 0.0)
                deltas = r + gamma * b[1:] - b[:-1]
                for i in range(len(deltas)):
                    raw[start + i, env] = sum((gamma * lam) ** j * deltas[i + j]
                                              for j in range(len(deltas) - i))
                start = t + 1
    return (raw - raw.mean()) / (raw.std() + 1e-8)


@pytest.mark.parametrize("lam", [1.0, 0.9])
def test_advantages_match_rllab_per_path_processing(lam):
    rng = np.random.default_rng(4)
    rewards = rng.normal(size=(12, 3))
    done = rng.random((12, 3)) < 0.25
    values = rng.normal(size=(12, 3))
    config = trpo.TRPOConfig(gae_lambda=lam)
    ours = trpo.compute_advantages(jnp.asarray(rewards), jnp.asarray(done), jnp.asarray(values),
                                   jnp.ones((12, 3)), config)
    np.testing.assert_allclose(ours, rllab_paths_advantages(rewards, done, values, config.gamma,
                                                            lam), rtol=1e-4, atol=1e-5)


def test_discounted_returns_hand_worked():
    # One environment, gamma 0.5: an episode of rewards 1, 2, 4 ends at t=2, the next (8, 16)
    # is cut by the rollout's end. Returns: 1 + 0.5*2 + 0.25*4 = 3, 2 + 0.5*4 = 4, 4; then
    # 8 + 0.5*16 = 16 and 16.
    rewards = jnp.array([[1.0], [2.0], [4.0], [8.0], [16.0]])
    done = jnp.array([[False], [False], [True], [False], [False]])
    np.testing.assert_allclose(trpo.discounted_returns(rewards, done, 0.5)[:, 0],
                               [3.0, 4.0, 4.0, 16.0, 16.0])


# The linear feature baseline.

def test_baseline_features_match_a_hand_computed_row():
    # obs clipped to [-10, 10]: (0.5, -20) -> (0.5, -10); t = 150 -> 1.5, 2.25, 3.375.
    row = baselines.features(jnp.array([0.5, -20.0]), jnp.array(150))
    np.testing.assert_allclose(row, [0.5, -10.0, 0.25, 100.0, 1.5, 2.25, 3.375, 1.0], rtol=1e-6)


def test_episode_time_restarts_after_done():
    done = jnp.array([[False, False], [True, False], [False, True], [False, False]])
    np.testing.assert_array_equal(baselines.episode_time(done), [[0, 0], [1, 1], [0, 2], [1, 0]])
    np.testing.assert_array_equal(baselines.episode_time(done, jnp.array([5, 0]))[:, 0],
                                  [5, 6, 0, 1])


def test_baseline_fit_matches_numpy_least_squares():
    # Two environments of 250 steps with episodes of 100, 120 and 30 steps, and of 250 steps
    # cut at the end; every fifth step of the second is masked out (as REJECT would).
    t_len, obs_dim = 250, 2
    rng = np.random.default_rng(5)
    obs = rng.normal(size=(t_len, 2, obs_dim)) * 3.0
    returns = rng.normal(size=(t_len, 2))
    done = np.zeros((t_len, 2), bool)
    done[[99, 219], 0] = True
    mask = np.ones((t_len, 2))
    mask[::5, 1] = 0.0
    time = np.concatenate([np.arange(100), np.arange(120), np.arange(30)])
    time = np.stack([time, np.arange(t_len)], axis=1)
    np.testing.assert_array_equal(baselines.episode_time(jnp.asarray(done)), time)

    fitted = baselines.fit(jnp.asarray(obs, jnp.float32), jnp.asarray(returns, jnp.float32),
                           jnp.asarray(time), jnp.asarray(mask))
    keep = mask.reshape(-1) > 0
    o = np.clip(obs.reshape(-1, obs_dim), -10, 10)[keep]
    t = time.reshape(-1, 1)[keep] / 100.0
    featmat = np.concatenate([o, o ** 2, t, t ** 2, t ** 3, np.ones_like(t)], axis=1)
    y = returns.reshape(-1)[keep]
    expected = np.linalg.lstsq(featmat.T @ featmat + 1e-5 * np.eye(featmat.shape[1]),
                               featmat.T @ y, rcond=None)[0]
    np.testing.assert_allclose(fitted.coeffs, expected, rtol=2e-3, atol=2e-4)
    np.testing.assert_allclose(baselines.predict(fitted, jnp.asarray(obs, jnp.float32),
                                                 jnp.asarray(time)).reshape(-1)[keep],
                               featmat @ expected, rtol=1e-3, atol=1e-4)


def test_unfitted_baseline_predicts_zero():
    prediction = baselines.predict(baselines.init(3), jnp.ones((4, 2, 3)), jnp.zeros((4, 2)))
    np.testing.assert_array_equal(prediction, np.zeros((4, 2)))


# The Gaussian MLP policy.

def test_policy_matches_a_numpy_forward_pass_and_rllab_init():
    policy = GaussianMLPPolicy(ACT_DIM, init_std=0.5)
    obs = np.random.default_rng(6).normal(size=(T, B, OBS_DIM)).astype(np.float32)
    params = policy.init(jax.random.PRNGKey(0), obs)
    layers = params["params"]["mean"]
    for name, (fan_in, fan_out) in {"hidden_0": (OBS_DIM, 64), "hidden_1": (64, 64),
                                    "output": (64, ACT_DIM)}.items():
        bound = math.sqrt(6.0 / (fan_in + fan_out))  # Lasagne's GlorotUniform at gain 1
        kernel = np.asarray(layers[name]["kernel"])
        assert np.abs(kernel).max() <= bound and np.abs(kernel).max() > 0.8 * bound
        np.testing.assert_array_equal(layers[name]["bias"], 0.0)
    np.testing.assert_allclose(params["params"]["log_std"], [math.log(0.5)] * ACT_DIM)

    distribution, values, carry = policy.apply(params, obs, None, policy.initial_carry(B))
    h = np.tanh(obs @ layers["hidden_0"]["kernel"] + layers["hidden_0"]["bias"])
    h = np.tanh(h @ layers["hidden_1"]["kernel"] + layers["hidden_1"]["bias"])
    mean = h @ layers["output"]["kernel"] + layers["output"]["bias"]
    action = np.zeros((T, B, ACT_DIM), np.float32)
    log_prob = (-0.5 * ((action - mean) / 0.5) ** 2 - math.log(0.5)
                - 0.5 * math.log(2 * math.pi)).sum(-1)
    np.testing.assert_allclose(distribution.mean(), mean, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(distribution.log_prob(action), log_prob, rtol=1e-5, atol=1e-5)
    assert values.shape == (T, B) and not np.any(values)
    assert carry == ()


def test_fixed_std_is_not_a_parameter_and_std_is_floored():
    policy = GaussianMLPPolicy(ACT_DIM, hidden=(4,), learn_std=False, init_std=1e-8)
    obs = jnp.ones((2, OBS_DIM))
    params = policy.init(jax.random.PRNGKey(0), obs)
    assert "log_std" not in params["params"]
    # rllab's min_std floor: 1e-8 is raised to 1e-6.
    np.testing.assert_allclose(policy.apply(params, obs)[0].stddev(), 1e-6, rtol=1e-5)


def test_critic_values_have_the_observations_leading_shape():
    policy = GaussianMLPPolicy(ACT_DIM, hidden=(4,), critic=True, critic_hidden=(4,))
    obs = jax.random.normal(jax.random.PRNGKey(1), (T, B, OBS_DIM))
    params = policy.init(jax.random.PRNGKey(0), obs)
    _, values, _ = policy.apply(params, obs)
    assert values.shape == (T, B) and np.all(np.isfinite(values)) and np.any(values != 0)


# Learning: a 2-D point must move to a random target.

EPISODE_STEPS, ROLLOUT_STEPS, NUM_ENVS = 20, 40, 32
SPEED = 0.1
LEARNING_ITERATIONS = 40


def reset_point(key):
    return jnp.zeros(2), jax.random.uniform(key, (2,), minval=-1.0, maxval=1.0), jnp.int32(0)


def step_point(key, state, action):
    """Moves by SPEED * the clipped action; reward -distance to the target; episodes of
    EPISODE_STEPS steps, reset in place."""
    position, target, t = state
    position = position + SPEED * jnp.clip(action, -1.0, 1.0)
    reward = -jnp.linalg.norm(position - target)
    done = t + 1 >= EPISODE_STEPS
    following = jax.tree_util.tree_map(lambda fresh, kept: jnp.where(done, fresh, kept),
                                       reset_point(key), (position, target, t + 1))
    return following, reward, done


def test_trpo_learns_to_reach_a_target():
    policy = GaussianMLPPolicy(2)
    config = trpo.TRPOConfig()

    def rollout(key, params):
        reset_key, steps_key = jax.random.split(key)
        state = jax.vmap(reset_point)(jax.random.split(reset_key, NUM_ENVS))

        def step(state, key):
            action_key, env_key = jax.random.split(key)
            obs = jnp.concatenate([state[0], state[1]], axis=-1)
            action = policy.apply(params, obs)[0].sample(seed=action_key)
            state, reward, done = jax.vmap(step_point)(
                jax.random.split(env_key, NUM_ENVS), state, action)
            return state, (obs, action, reward, done)

        return jax.lax.scan(step, state, jax.random.split(steps_key, ROLLOUT_STEPS))[1]

    @jax.jit
    def iteration(key, params, baseline):
        rollout_key, update_key = jax.random.split(key)
        obs, actions, rewards, done = rollout(rollout_key, params)
        advantages, baseline = trpo.process_samples(baselines.LinearBaseline(4), baseline, obs,
                                                    rewards, done, None, config)
        batch = trpo.make_batch(obs, actions, advantages, done=done)
        params, metrics = trpo.update(update_key, params, policy.apply, batch, config)
        return params, baseline, rewards.sum() / done.sum(), metrics

    key = jax.random.PRNGKey(0)
    params = policy.init(key, jnp.zeros((4,)))
    baseline = baselines.init(4)
    returns = []
    for _ in range(LEARNING_ITERATIONS):
        key, iteration_key = jax.random.split(key)
        params, baseline, episode_return, metrics = iteration(iteration_key, params, baseline)
        assert metrics["kl"] <= config.max_kl
        returns.append(float(episode_return))
    initial, final = returns[0], np.mean(returns[-5:])
    # The random first policy wanders (about -16 per episode); the best one (each coordinate's
    # action the clipped distance / SPEED) scores about -2.4. Learning must at least halve the
    # first policy's cost.
    assert final > initial / 2, returns


def test_update_vmaps_over_a_seed_axis():
    # The project's seed axis is a leading vmap over the whole carry: one vmapped update must
    # equal the updates run one by one, also when their line searches stop at different ratios
    # (a wide KL bound, where the surrogate stops improving before the full step on one problem).
    problems = [linear_problem(seed) for seed in (7, 11)]
    params = {"w": jnp.stack([jnp.asarray(p[0], jnp.float32) for p in problems])}
    batch = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *(p[4] for p in problems))
    config = trpo.TRPOConfig(max_kl=5.0)

    def one(p, b):
        return trpo.update(None, p, linear_policy, b, config)

    stacked, metrics = jax.jit(jax.vmap(one))(params, batch)
    for i, problem in enumerate(problems):
        alone, alone_metrics = jax.jit(one)({"w": params["w"][i]}, problem[4])
        np.testing.assert_allclose(stacked["w"][i], alone["w"], rtol=1e-5, atol=1e-6)
        assert metrics["backtracks"][i] == alone_metrics["backtracks"]
    assert metrics["backtracks"][0] != metrics["backtracks"][1]
