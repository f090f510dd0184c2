"""rllab's linear feature baseline (rllab-curriculum's ``rllab/baselines/linear_feature_baseline.py``,
class ``LinearFeatureBaseline``) as pure functions over the project's rollout layout.

The baseline predicts a step's discounted return from the features

    [clip(obs, -10, 10), clip(obs, -10, 10)^2, t/100, (t/100)^2, (t/100)^3, 1]   (2 * obs_dim + 4)

where t is the step's index within its episode (rllab's ``_features``), by ridge regression over
every step of the batch (its ``fit``: the normal equations plus ``reg_coeff`` times the identity,
solved by least squares, the regulariser multiplied by 10 and the solve retried while the
coefficients hold a NaN, five tries in all). Before the first fit it predicts zeros (rllab's
``predict`` with no coefficients), which is what zero coefficients give.

Layout: arrays (T, B, ...) from fixed-length rollouts of B parallel environments, several
episodes one after another in each, ``done`` marking each episode's last step. rllab fits over
all paths of the batch at once; here the paths are the episodes inside the (T, B) arrays, with
t counted from the ``done`` flags (``episode_time``). An episode still running at the rollout's
end is a path cut there, as rllab's sampler cuts a path at ``max_path_length``: its steps enter
the fit with their own time indices and with returns that stop at the cut (the caller's
``discounted_returns`` treats the cut as the path's end, as rllab's ``process_samples`` does).
"""

from __future__ import annotations

from typing import Optional

import jax
import jax.numpy as jnp
from flax import struct

# rllab's LinearFeatureBaseline: observations clipped to +-10, time steps divided by 100, ridge
# coefficient 1e-5, five solves with the coefficient multiplied by 10 after each failed one.
OBS_CLIP = 10.0
TIME_SCALE = 100.0
REG_COEFF = 1e-5
REG_GROWTH = 10.0
MAX_SOLVES = 5
# The time features t/100, its square and its cube, and the constant.
NUM_EXTRA_FEATURES = 4


@struct.dataclass
class LinearFeatureBaseline:
    """The fitted coefficients, (2 * obs_dim + 4,); zeros before the first fit."""

    coeffs: jax.Array


def init(obs_dim: int) -> LinearFeatureBaseline:
    """The unfitted baseline: it predicts 0 everywhere, as rllab's does before its first fit."""
    return LinearFeatureBaseline(coeffs=jnp.zeros((feature_dim(obs_dim),), jnp.float32))


def feature_dim(obs_dim: int) -> int:
    return 2 * obs_dim + NUM_EXTRA_FEATURES


def episode_time(done: jax.Array, start: Optional[jax.Array] = None) -> jax.Array:
    """done (T, B) bool -> each step's index within its episode (T, B) int32: counting from
    ``start`` (B,) (default 0, a rollout that begins with fresh episodes) and restarting at 0
    after every step where ``done`` is set."""
    if start is None:
        start = jnp.zeros(done.shape[1:], jnp.int32)

    def step(t, finished):
        return jnp.where(finished, 0, t + 1), t

    _, times = jax.lax.scan(step, jnp.asarray(start, jnp.int32), done)
    return times


def features(obs: jax.Array, time: jax.Array) -> jax.Array:
    """obs (..., obs_dim), time (...) int -> (..., 2 * obs_dim + 4), rllab's features."""
    clipped = jnp.clip(jnp.asarray(obs, jnp.float32), -OBS_CLIP, OBS_CLIP)
    scaled_time = (jnp.asarray(time, jnp.float32) / TIME_SCALE)[..., None]
    return jnp.concatenate([clipped, clipped ** 2, scaled_time, scaled_time ** 2,
                            scaled_time ** 3, jnp.ones_like(scaled_time)], axis=-1)


def fit(obs: jax.Array, returns: jax.Array, time: jax.Array, mask: Optional[jax.Array] = None,
        reg_coeff: float = REG_COEFF) -> LinearFeatureBaseline:
    """Ridge regression of ``returns`` on the features of every counted step.

    obs (T, B, obs_dim), returns (T, B) (each step's discounted return within its episode),
    time (T, B) from ``episode_time``, mask (T, B) (None: every step counts; steps with mask 0,
    e.g. rejected by REJECT, are left out of the fit as if they were not in the batch).

    Solves (F^T M F + reg I) c = F^T M y by least squares (SVD), as rllab's ``np.linalg.lstsq``.
    rllab solves in float64; here it is float32, where a direct solve fails on collinear
    features: with a constant goal in the observation (its o, o^2 and the bias collinear) the
    normal matrix's condition number was ~5e12, and on such a batch (500 x 40 steps) a Cholesky
    solve gave NaN and an LU solve predictions 0.017 off float64's, against 4e-5 for least
    squares. If the coefficients hold a NaN, ``reg`` grows tenfold and the solve is retried, up
    to five solves; like rllab, the last solve's coefficients are kept even if they still fail.
    """
    feats = features(obs, time).reshape(-1, feature_dim(obs.shape[-1]))
    targets = jnp.asarray(returns, jnp.float32).reshape(-1)
    weights = (jnp.ones_like(targets) if mask is None
               else jnp.asarray(mask, jnp.float32).reshape(-1))
    weighted = feats * weights[:, None]
    normal = weighted.T @ feats
    moment = weighted.T @ targets
    identity = jnp.eye(normal.shape[0], dtype=normal.dtype)

    def solve(state):
        solves, reg, _ = state
        coeffs = jnp.linalg.lstsq(normal + reg * identity, moment)[0]
        return solves + 1, reg * REG_GROWTH, coeffs

    def failed(state):
        solves, _, coeffs = state
        return (solves < MAX_SOLVES) & jnp.any(jnp.isnan(coeffs))

    # The first solve always runs: the initial coefficients are NaN.
    initial = (0, jnp.asarray(reg_coeff, jnp.float32), jnp.full_like(moment, jnp.nan))
    _, _, coeffs = jax.lax.while_loop(failed, solve, initial)
    return LinearFeatureBaseline(coeffs=coeffs)


def predict(baseline: LinearFeatureBaseline, obs: jax.Array, time: jax.Array) -> jax.Array:
    """obs (..., obs_dim), time (...) -> the predicted returns (...)."""
    return features(obs, time) @ baseline.coeffs


class LinearBaseline:
    """The linear feature baseline over observations of ``obs_dim`` as the object TRPO's learner
    holds (``zone.learners.trpo.TRPOLearner``): ``init(key)``, ``predict(state, obs, time)`` and
    ``fit(state, obs, returns, time, mask)``, the interface the Gaussian MLP baseline
    (``zone.learners.mlp_baseline``) shares. A refit does not depend on the previous fit."""

    def __init__(self, obs_dim: int):
        self.obs_dim = obs_dim

    def init(self, key: jax.Array) -> LinearFeatureBaseline:
        del key
        return init(self.obs_dim)

    def predict(self, state: LinearFeatureBaseline, obs: jax.Array, time: jax.Array) -> jax.Array:
        return predict(state, obs, time)

    def fit(self, state: LinearFeatureBaseline, obs: jax.Array, returns: jax.Array,
            time: jax.Array, mask: Optional[jax.Array] = None) -> LinearFeatureBaseline:
        del state
        return fit(obs, returns, time, mask)
