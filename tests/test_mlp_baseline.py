"""rllab's GaussianMLPBaseline in JAX (zone.learners.mlp_baseline): regression, normalisation,
the penalised trust region and its penalty rule, the mask, jit and determinism."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zone.learners.mlp_baseline import GaussianMLPBaseline

T, B, OBS_DIM = 20, 16, 3
MAX_KL = np.float32(0.01)
# Room for float32 rounding between the module's KL and the one recomputed here.
KL_TOLERANCE = 1e-6


def target_returns(obs: np.ndarray) -> np.ndarray:
    """A smooth nonlinear function of 3-D observations, off zero and off unit scale so that the
    normalisation matters."""
    return (10 * (np.sin(2 * obs[..., 0]) + 0.5 * obs[..., 1] ** 2 - obs[..., 2]) + 5
            ).astype(np.float32)


@pytest.fixture(scope="module")
def baseline():
    return GaussianMLPBaseline(OBS_DIM)


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(T, B, OBS_DIM)).astype(np.float32)
    return obs, target_returns(obs), np.zeros((T, B), np.int32)


@pytest.fixture(scope="module")
def fit(baseline):
    return jax.jit(baseline.fit)


def kl_old_new(baseline, before, after, obs):
    """Mean KL(old || new) over the batch of the normalised distributions, recomputed in numpy:
    old = the network before the fit, new = after, both seen through the fit's new constants."""
    normalized = (obs.reshape(-1, OBS_DIM) - np.asarray(after.x_mean)) / np.asarray(after.x_std)
    old_mean = np.asarray(baseline.normalized_mean(before.params, normalized), np.float64)
    new_mean = np.asarray(baseline.normalized_mean(after.params, normalized), np.float64)
    old_log_std = np.asarray(before.log_std, np.float64)
    new_log_std = np.asarray(after.log_std, np.float64)
    old_var, new_var = np.exp(2 * old_log_std), np.exp(2 * new_log_std)
    per_sample = np.sum((old_mean - new_mean) ** 2 / (2 * new_var)
                        + (old_var - new_var) / (2 * new_var) + new_log_std - old_log_std, -1)
    return float(per_sample.mean())


def same_trainables(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves((a.params, a.log_std)),
                                                    jax.tree.leaves((b.params, b.log_std))))


def test_fits_inside_scan_reduce_error_well_below_the_mean(baseline, data):
    obs, returns, time = data
    fits = 10

    def one_fit(state, _):
        state = baseline.fit(state, obs, returns, time)
        return state, jnp.mean((baseline.predict(state, obs, time) - returns) ** 2)

    _, errors = jax.jit(lambda s: jax.lax.scan(one_fit, s, None, length=fits))(
        baseline.init(jax.random.PRNGKey(0)))
    errors = np.asarray(errors)
    mean_error = float(np.mean((returns - returns.mean()) ** 2))
    assert np.all(np.diff(errors) < 0), f"squared errors fit by fit: {errors}"
    assert errors[-1] < 0.25 * mean_error, (
        f"after {fits} fits the squared error is {errors[-1]:.3f}, against {mean_error:.3f} "
        f"for predicting the mean (ratio {errors[-1] / mean_error:.3f}, wanted < 0.25)")


def test_normalisation_constants_are_the_masked_in_batch_statistics(baseline, data, fit):
    obs, returns, time = data
    mask = (np.random.default_rng(1).random((T, B)) < 0.6).astype(np.float32)
    state = fit(baseline.init(jax.random.PRNGKey(0)), obs, returns, time, mask)
    counted = mask > 0
    np.testing.assert_allclose(state.x_mean, obs[counted].mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(state.x_std, obs[counted].std(0) + 1e-8, rtol=1e-5)
    np.testing.assert_allclose(state.y_mean, returns[counted].mean(), rtol=1e-5)
    np.testing.assert_allclose(state.y_std, returns[counted].std() + 1e-8, rtol=1e-5)


def test_one_fit_keeps_the_kl_within_the_trust_region(baseline, data, fit):
    obs, returns, time = data
    before = baseline.init(jax.random.PRNGKey(0))
    after = fit(before, obs, returns, time, jnp.ones((T, B)))
    kl = kl_old_new(baseline, before, after, obs)
    # The reference keeps a try's parameters only when its KL is below max_kl (or, on the first
    # try, not above it); when no try qualifies it keeps the fit's starting parameters.
    assert kl <= MAX_KL + KL_TOLERANCE or same_trainables(before, after), (
        f"mean KL {kl:.5f} above {MAX_KL} and the parameters moved")
    np.testing.assert_allclose(float(after.mean_kl), kl, rtol=1e-3, atol=1e-7)
    assert float(after.loss_after) < float(after.loss_before), "the fit did not lower the loss"


def test_far_optimum_raises_the_penalty(baseline, data, fit):
    obs, returns, time = data
    start = baseline.init(jax.random.PRNGKey(0))
    # The output bias 5 normalised stds off every return: the unconstrained optimum is far away,
    # so penalty 1 breaks the constraint and the rule doubles it.
    params = jax.tree.map(lambda x: x, start.params)
    params["output"]["bias"] = params["output"]["bias"] + 5.0
    before = start.replace(params=params)
    after = fit(before, obs, returns, time, jnp.ones((T, B)))
    kl = kl_old_new(baseline, before, after, obs)
    assert float(after.penalty) > 1.0, f"penalty {float(after.penalty)}"
    assert kl <= MAX_KL + KL_TOLERANCE or same_trainables(before, after), f"mean KL {kl:.5f}"


@pytest.fixture(scope="module")
def penalty_search(baseline):
    """(scale, nan_at, penalty) -> the module's penalty search where the try at penalty p
    "returns" p as its parameters and scale / p as its constraint value (NaN at p == nan_at)."""
    @jax.jit
    def search(scale, nan_at, penalty):
        def try_penalty(p):
            return p, jnp.where(p == nan_at, jnp.nan, scale / p)
        return baseline._penalty_search(try_penalty, penalty, jnp.float32(-1))
    return search


def reference_penalty_search(constraint_of, penalty, lo=np.float32(1e-2), hi=np.float32(1e6),
                             increase=np.float32(2), decrease=np.float32(0.5), tries=10):
    """PenaltyLbfgsOptimizer.optimize's penalty loop, transcribed with each try's "parameters"
    being the penalty it ran at (the start's being -1). Returns (kept, stored penalty)."""
    try_penalty = np.clip(np.float32(penalty), lo, hi)
    stored, factor, kept = np.float32(penalty), None, np.float32(-1)
    for itr in range(tries):
        constraint = constraint_of(try_penalty)
        if constraint < MAX_KL:  # (the "opt_params is None" alternative cannot hold)
            kept = try_penalty
        if factor is None or np.isnan(constraint):
            if constraint > MAX_KL or np.isnan(constraint):
                factor = increase
            else:
                factor, kept = decrease, try_penalty
        elif (factor > 1 and constraint <= MAX_KL) or (factor < 1 and constraint >= MAX_KL):
            break
        if try_penalty >= hi and factor > 1:
            stored = try_penalty
            break
        if try_penalty <= lo and factor < 1:
            stored = try_penalty
            break
        try_penalty = np.clip(np.float32(try_penalty * factor), lo, hi)
        stored = try_penalty
    return kept, stored


@pytest.mark.parametrize("scale, nan_at, penalty", [
    (0.05, 0.0, 1.0),     # violated at 1, 2, 4, kept at 8
    (0.001, 0.0, 1.0),    # satisfied, halved until 1/16 breaks it: keep 1/8, store 1/16
    (0.04, 0.0, 1.0),     # reaches exactly max_kl at 4 while increasing: stop, keep nothing
    (1e9, 0.0, 1.0),      # never satisfied: ten tries, store the untried 1024
    (0.001, 0.25, 1.0),   # NaN while decreasing turns the search upwards
    (0.05, 1.0, 1.0),     # NaN on the first try
    (1e9, 0.0, 1e6),      # already at max_penalty
    (1e-6, 0.0, 0.02),    # down to min_penalty
    (1e-6, 0.0, 1e-5),    # a stored penalty below the bounds is clipped first
    (0.01, 0.0, 1.0),     # first try exactly at max_kl: kept, then decreasing
])
def test_penalty_rule_follows_the_reference(penalty_search, scale, nan_at, penalty):
    def constraint_of(p):  # scale / p, NaN at one penalty; the same float32 arithmetic twice
        return np.float32(np.nan) if p == np.float32(nan_at) else np.float32(scale) / p

    kept, stored = penalty_search(jnp.float32(scale), jnp.float32(nan_at), jnp.float32(penalty))
    assert (float(kept), float(stored)) == tuple(
        map(float, reference_penalty_search(constraint_of, penalty)))


def test_mask_equals_fitting_on_the_counted_half(data):
    # Three L-BFGS iterations: the fit moves its predictions by about 0.2 of the returns' spread,
    # while the two layouts (whose sums run in different orders) stay within 1e-7 of it. The
    # full 20 amplify that rounding through their line searches and stopping tests, by up to
    # 1e-2 on another instruction set or compiler level, so they could not be held tightly.
    baseline = GaussianMLPBaseline(OBS_DIM, lbfgs_iters=3)
    fit = jax.jit(baseline.fit)
    obs, returns, time = data
    rng = np.random.default_rng(2)
    wide_obs = rng.normal(size=(T, 2 * B, OBS_DIM)).astype(np.float32)
    wide_returns = rng.normal(size=(T, 2 * B)).astype(np.float32) * 1e3
    wide_obs[:, 0::2], wide_returns[:, 0::2] = obs, returns
    wide_obs[0, 1] = np.nan  # a left-out step may hold anything
    mask = np.zeros((T, 2 * B), np.float32)
    mask[:, 0::2] = 1
    start = baseline.init(jax.random.PRNGKey(0))
    masked = fit(start, wide_obs, wide_returns, np.zeros((T, 2 * B), np.int32), mask)
    half = fit(start, obs, returns, time, jnp.ones((T, B)))
    probe = rng.normal(size=(64, OBS_DIM)).astype(np.float32)

    def predicted(state):
        return np.asarray(baseline.predict(state, probe, np.zeros(64, np.int32)))

    predicted_masked, predicted_half = predicted(masked), predicted(half)
    unfitted = predicted(half.replace(params=start.params, log_std=start.log_std))
    assert np.abs(predicted_half - unfitted).max() > 0.05 * returns.std()   # the fit did move
    np.testing.assert_allclose(predicted_masked, predicted_half, atol=1e-5 * returns.std())
    for name in ("x_mean", "x_std", "y_mean", "y_std", "penalty", "loss_before", "loss_after",
                 "mean_kl"):
        np.testing.assert_allclose(getattr(masked, name), getattr(half, name), rtol=1e-5,
                                   err_msg=name)
    # No counted step: nothing to fit, the state stays as it was.
    unchanged = fit(half, obs, returns, time, jnp.zeros((T, B)))
    assert all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(unchanged),
                                                    jax.tree.leaves(half)))


def test_jit_fit_is_deterministic(baseline, data, fit):
    obs, returns, time = data
    start = baseline.init(jax.random.PRNGKey(3))
    first = fit(start, obs, returns, time, jnp.ones((T, B)))
    second = fit(start, obs, returns, time, jnp.ones((T, B)))
    assert all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(first),
                                                    jax.tree.leaves(second)))
    assert not same_trainables(start, first), "the fit did not move the parameters"
    predictions = jax.jit(baseline.predict)(first, obs, time)
    assert predictions.shape == (T, B) and np.all(np.isfinite(predictions))
