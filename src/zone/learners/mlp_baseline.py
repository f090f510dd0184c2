"""rllab's Gaussian MLP value baseline, the one the Goal GAN free-Ant student's TRPO fits
(``GaussianMLPBaseline(env_spec=env.spec)`` in rllab-curriculum's
``curriculum/experiments/goals/goal_ant/ant_gan_algo.py``), as pure JAX functions.

What it reproduces, file by file (rllab-curriculum's vendored theano rllab):

- ``rllab/baselines/gaussian_mlp_baseline.py``, ``GaussianMLPBaseline``: with its defaults
  (``subsample_factor=1``, ``num_seq_inputs=1``, no ``regressor_args``) a
  ``GaussianMLPRegressor`` from the flat observation to one output, fitted on every step's
  observation and return; ``predict`` is the regressor's prediction, flattened.
- ``rllab/regressors/gaussian_mlp_regressor.py``, ``GaussianMLPRegressor`` with its defaults:
  mean network an ``MLP`` with ``hidden_sizes=(32, 32)``, ``hidden_nonlinearity=NL.rectify``
  (ReLU) and a linear output; a state-independent learned log-std (``ParamLayer`` with
  ``Constant(np.log(init_std))``, ``init_std=1.0``, ``learn_std=True``, ``adaptive_std=False``);
  ``normalize_inputs`` and ``normalize_outputs`` True: at the start of every ``fit`` the inputs'
  and the outputs' mean and std (``np.std``, the population std) over the batch, plus 1e-8 on the
  std, become the normalising constants. The loss is the mean negative log-likelihood of the
  normalised outputs under the normalised Gaussian (mean = network output on the normalised
  inputs, log-std = the parameter). ``use_trust_region=True`` with ``step_size=0.01``: the
  constraint is the mean KL(old || new) of the normalised distributions, where "old" is the
  regressor's output ``_f_pdists(xs)`` taken in ``fit`` after the new constants are set and
  normalised back with them, i.e. the network at the fit's start seen through the new
  normalisation. ``batchsize=None``: ``iterate_minibatches_generic`` yields one batch of all
  samples (its shuffle only reorders them). ``predict`` is the de-normalised mean.
- ``rllab/core/network.py``, class ``MLP``: every layer Glorot-uniform (``LI.GlorotUniform()``,
  gain 1) with zero biases (``LI.Constant(0.)``), here through ``zone.nets.mlp.MLP``.
- ``rllab/distributions/diagonal_gaussian.py``, ``DiagonalGaussian``: ``log_likelihood_sym`` and
  ``kl_sym``, the latter with 1e-8 added to the denominator 2 sigma_new^2.
- ``rllab/optimizers/penalty_lbfgs_optimizer.py``, ``PenaltyLbfgsOptimizer`` with its defaults:
  minimise loss + penalty * KL by L-BFGS (``fmin_l_bfgs_b``, ``max_opt_itr=20``) started each try
  from the parameters at the fit's start; penalty starts at ``clip(self._penalty, 1e-2, 1e6)``
  (``initial_penalty=1`` before the first fit) and adapts over at most ``max_penalty_itr=10``
  tries by factors 2 / 0.5 (``adapt_penalty=True``), the rule spelt out in
  ``GaussianMLPBaseline._penalty_search``; ``self._penalty`` carries over to the next fit, here as
  ``MLPBaselineState.penalty``.

Where the code says something a summary might not:

- Which try's parameters are kept: a try is kept when its KL is strictly below 0.01, or (first
  try only) when it is not above 0.01; the reference's other branch, "keep the last try if no
  try satisfied the constraint" (``penalty_itr == max_penalty_itr - 1 and opt_params is None``),
  never fires, because ``opt_params`` starts as the fit's starting parameters, not None. So when
  no try satisfies the constraint the network and log-std are left as they were (only the
  normalising constants change); this module follows the code.
- The penalty is not always the one whose parameters were kept: after a decreasing run the
  stored penalty is the one that broke the constraint; after ten tries without a crossing it is
  the next penalty that would have been tried.

Differences from the reference, and why:

- L-BFGS is ``optax.lbfgs`` (memory 10, as scipy's ``m=10``; the zoom line search,
  Nocedal-Wright algorithms 3.5/3.6, with at most 20 steps, as scipy's ``maxls=20``) instead of
  scipy's L-BFGS-B, so that the fit is pure and jit-able. Its line search differs: sufficient
  decrease constant 1e-4 and curvature 0.9, plus Hager-Zhang's approximate decrease test near a
  minimum, against scipy's More-Thuente ``dcsrch`` with ftol 1e-3, gtol 0.9, xtol 0.1; optax's
  first step is the gradient scaled by min(1, 1/|g|), scipy's by 1/|g|; optax drops a memory pair
  only when s.y == 0, scipy when s.y <= eps * |g.s| (no curvature beyond rounding); and where
  its search fails optax takes its best sufficient-decrease step (or the last trial) and goes on,
  where scipy stops
  (``ABNORMAL_TERMINATION_IN_LNSRCH``). Stopping tests: scipy's two are reproduced here, the
  largest gradient entry at most ``pgtol=1e-5`` (checked at the start too) and the relative
  decrease (f_k - f_k+1) / max(|f_k|, |f_k+1|, 1) at most ``factr * eps = 1e7 * 2.2e-16``, which in
  float32 fires only once the objective stops changing; scipy's ``maxfun=15000`` cannot bind
  within 20 iterations of at most 20 line-search steps and is left out.
- float32 throughout; rllab's scipy L-BFGS iterates in float64 on values theano computes in
  its floatX.
- Layout (T, B) with a mask: steps with mask 0 are left out of the normalisation statistics, the
  loss and the KL, as if absent from the batch (rllab fits on whatever paths it is given); a
  float mask weights the steps. A batch with no counted step leaves the state unchanged (rllab
  would take the mean of an empty array and fill its constants with NaN).
- Only the defaults the Goal GAN students use: no subsampling, no adaptive or fixed std, no
  unconstrained ``LbfgsOptimizer``, no ``adapt_penalty=False``.
"""

from __future__ import annotations

from typing import Any, Callable, Optional

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from zone.nets.mlp import MLP

# GaussianMLPRegressor's defaults: hidden sizes, trust region size (step_size), std at start.
HIDDEN_SIZES = (32, 32)
STEP_SIZE = 0.01
INIT_STD = 1.0
# Added to the normalising stds (GaussianMLPRegressor.fit) and to the KL's denominator
# (DiagonalGaussian.kl_sym).
NORMALIZE_EPS = 1e-8
KL_EPS = 1e-8
# PenaltyLbfgsOptimizer's defaults.
LBFGS_ITERS = 20
INITIAL_PENALTY = 1.0
MIN_PENALTY = 1e-2
MAX_PENALTY = 1e6
INCREASE_PENALTY_FACTOR = 2.0
DECREASE_PENALTY_FACTOR = 0.5
MAX_PENALTY_ITR = 10
# scipy.optimize.fmin_l_bfgs_b's defaults: memory m, line-search steps maxls, gradient test
# pgtol, and the relative-decrease test factr times float64's machine epsilon.
LBFGS_MEMORY = 10
LBFGS_MAX_LINESEARCH_STEPS = 20
LBFGS_PGTOL = 1e-5
LBFGS_RELATIVE_DECREASE = 1e7 * float(np.finfo(np.float64).eps)
# The reference's ``penalty_scale_factor = None`` (no direction chosen yet): a value that is
# neither factor.
NO_FACTOR = 0.0
# The regressor's single output (the return).
OUTPUT_DIM = 1


@struct.dataclass
class MLPBaselineState:
    """The baseline: the mean network's flax params, ``log_std`` (1,) (the normalised log-std),
    the normalising constants ``x_mean``, ``x_std`` (obs_dim,) and ``y_mean``, ``y_std`` (),
    ``penalty`` () (the optimizer's ``self._penalty``), and the last fit's diagnostics (rllab's
    ``LossBefore``, ``LossAfter``, ``MeanKL``; 0 before the first fit), all float32."""

    params: Any
    log_std: jax.Array
    x_mean: jax.Array
    x_std: jax.Array
    y_mean: jax.Array
    y_std: jax.Array
    penalty: jax.Array
    loss_before: jax.Array
    loss_after: jax.Array
    mean_kl: jax.Array


def _gaussian_nll(y: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """Per-sample negative log-likelihood (N,) of y (N, D) under N(mean, exp(log_std)^2)."""
    z = (y - mean) / jnp.exp(log_std)
    return (jnp.sum(log_std, -1) + 0.5 * jnp.sum(z ** 2, -1)
            + 0.5 * y.shape[-1] * jnp.log(2 * jnp.pi))


def _gaussian_kl(old_mean, old_log_std, new_mean, new_log_std) -> jax.Array:
    """Per-sample KL(old || new) (N,) of diagonal Gaussians, as ``DiagonalGaussian.kl_sym``."""
    numerator = (old_mean - new_mean) ** 2 + jnp.exp(2 * old_log_std) - jnp.exp(2 * new_log_std)
    denominator = 2 * jnp.exp(2 * new_log_std) + KL_EPS
    return jnp.sum(numerator / denominator + new_log_std - old_log_std, -1)


def _max_abs(tree) -> jax.Array:
    """The largest absolute entry of a pytree (scipy's projected-gradient norm, unbounded)."""
    return jnp.max(jnp.stack([jnp.max(jnp.abs(leaf)) for leaf in jax.tree.leaves(tree)]))


class GaussianMLPBaseline:
    """rllab's ``GaussianMLPBaseline`` with its defaults; see the module docstring.

    ``init(key) -> MLPBaselineState``, ``predict(state, obs, time)``, ``fit(state, obs, returns,
    time, mask=None) -> MLPBaselineState``; both pure, for use under ``jax.jit`` and
    ``jax.lax.scan`` with the object closed over. ``time`` is accepted for the baselines' common
    interface and ignored: rllab's MLP baseline sees only observations.
    """

    def __init__(self, obs_dim: int, hidden_sizes=HIDDEN_SIZES, max_kl: float = STEP_SIZE,
                 lbfgs_iters: int = LBFGS_ITERS, init_std: float = INIT_STD,
                 initial_penalty: float = INITIAL_PENALTY, min_penalty: float = MIN_PENALTY,
                 max_penalty: float = MAX_PENALTY,
                 increase_penalty_factor: float = INCREASE_PENALTY_FACTOR,
                 decrease_penalty_factor: float = DECREASE_PENALTY_FACTOR,
                 max_penalty_itr: int = MAX_PENALTY_ITR):
        self.obs_dim = obs_dim
        self.max_kl = max_kl
        self.lbfgs_iters = lbfgs_iters
        self.init_std = init_std
        self.initial_penalty = initial_penalty
        self.min_penalty = min_penalty
        self.max_penalty = max_penalty
        self.increase_penalty_factor = increase_penalty_factor
        self.decrease_penalty_factor = decrease_penalty_factor
        self.max_penalty_itr = max_penalty_itr
        self.net = MLP(hidden=tuple(hidden_sizes), activation=nn.relu, out_features=OUTPUT_DIM)
        self._lbfgs = optax.lbfgs(
            memory_size=LBFGS_MEMORY,
            linesearch=optax.scale_by_zoom_linesearch(
                max_linesearch_steps=LBFGS_MAX_LINESEARCH_STEPS, initial_guess_strategy="one"))

    def init(self, key: jax.Array) -> MLPBaselineState:
        """A fresh baseline: Glorot-uniform weights, zero biases, log-std log(init_std), identity
        normalisation (rllab's shared variables start at mean 0, std 1), penalty
        ``initial_penalty``."""
        params = self.net.init(key, jnp.zeros((1, self.obs_dim), jnp.float32))["params"]
        zero = jnp.zeros((), jnp.float32)
        return MLPBaselineState(
            params=params,
            log_std=jnp.full((OUTPUT_DIM,), np.log(self.init_std), jnp.float32),
            x_mean=jnp.zeros((self.obs_dim,), jnp.float32),
            x_std=jnp.ones((self.obs_dim,), jnp.float32),
            y_mean=zero, y_std=jnp.ones((), jnp.float32),
            penalty=jnp.asarray(self.initial_penalty, jnp.float32),
            loss_before=zero, loss_after=zero, mean_kl=zero)

    def normalized_mean(self, params, normalized_obs: jax.Array) -> jax.Array:
        """The mean network: normalised obs (..., obs_dim) -> normalised means (..., 1)."""
        return self.net.apply({"params": params}, normalized_obs)

    def predict(self, state: MLPBaselineState, obs: jax.Array, time: jax.Array) -> jax.Array:
        """obs (..., obs_dim), time (...) int (ignored: rllab's MLP baseline sees only
        observations) -> predicted returns (...): the de-normalised mean."""
        del time
        normalized = (jnp.asarray(obs, jnp.float32) - state.x_mean) / state.x_std
        return self.normalized_mean(state.params, normalized)[..., 0] * state.y_std + state.y_mean

    def fit(self, state: MLPBaselineState, obs: jax.Array, returns: jax.Array, time: jax.Array,
            mask: Optional[jax.Array] = None) -> MLPBaselineState:
        """One ``GaussianMLPRegressor.fit`` on the batch.

        obs (T, B, obs_dim), returns (T, B), time (T, B) ignored, mask (T, B) float or None
        (every step counts): steps with mask 0 are left out of everything (normalisation
        statistics, loss, KL) as if absent from the batch. Returns the refitted state.
        """
        del time
        xs = jnp.asarray(obs, jnp.float32).reshape(-1, self.obs_dim)
        ys = jnp.asarray(returns, jnp.float32).reshape(-1)
        weights = (jnp.ones_like(ys) if mask is None
                   else jnp.asarray(mask, jnp.float32).reshape(-1))
        counted = weights > 0
        # Left-out steps may hold anything (NaN included); zero them so that nothing they hold
        # reaches a sum or a gradient, where a 0 weight times NaN would still be NaN.
        xs = jnp.where(counted[:, None], xs, 0.0)
        ys = jnp.where(counted, ys, 0.0)
        weights = jnp.where(counted, weights, 0.0)
        total = jnp.sum(weights)
        safe_total = jnp.where(total > 0, total, 1.0)

        def batch_mean(values):  # (N, ...) -> (...), the counted steps' weighted mean
            return jnp.tensordot(weights, values, axes=1) / safe_total

        # The new normalising constants come first: the "old" distribution below is seen
        # through them, as rllab's _f_pdists runs after set_value.
        x_mean = batch_mean(xs)
        x_std = jnp.sqrt(batch_mean((xs - x_mean) ** 2)) + NORMALIZE_EPS
        y_mean = batch_mean(ys)
        y_std = jnp.sqrt(batch_mean((ys - y_mean) ** 2)) + NORMALIZE_EPS
        normalized_xs = (xs - x_mean) / x_std
        normalized_ys = ((ys - y_mean) / y_std)[:, None]

        start = {"params": state.params, "log_std": state.log_std}
        old_mean = self.normalized_mean(state.params, normalized_xs)
        old_log_std = state.log_std

        def loss_fn(trainable):
            mean = self.normalized_mean(trainable["params"], normalized_xs)
            return batch_mean(_gaussian_nll(normalized_ys, mean, trainable["log_std"]))

        def kl_fn(trainable):
            mean = self.normalized_mean(trainable["params"], normalized_xs)
            return batch_mean(_gaussian_kl(old_mean, old_log_std, mean, trainable["log_std"]))

        def try_penalty(penalty):
            kept = self._minimize(lambda p: loss_fn(p) + penalty * kl_fn(p), start)
            return kept, kl_fn(kept)

        fitted, penalty = self._penalty_search(try_penalty, state.penalty, start)
        refitted = MLPBaselineState(
            params=fitted["params"], log_std=fitted["log_std"],
            x_mean=x_mean, x_std=x_std, y_mean=y_mean, y_std=y_std, penalty=penalty,
            loss_before=loss_fn(start), loss_after=loss_fn(fitted), mean_kl=kl_fn(fitted))
        return jax.tree.map(lambda new, old: jnp.where(total > 0, new, old), refitted, state)

    def _minimize(self, objective: Callable, start):
        """``fmin_l_bfgs_b(objective, start, maxiter=lbfgs_iters)`` by ``optax.lbfgs``: at most
        ``lbfgs_iters`` iterations, stopping early on scipy's gradient and decrease tests."""
        value_and_grad = optax.value_and_grad_from_state(objective)

        def running(carry):
            itr, _, _, converged = carry
            return (itr < self.lbfgs_iters) & ~converged

        def iteration(carry):
            itr, params, opt_state, _ = carry
            value, grad = value_and_grad(params, state=opt_state)
            updates, opt_state = self._lbfgs.update(grad, opt_state, params, value=value,
                                                    grad=grad, value_fn=objective)
            params = optax.apply_updates(params, updates)
            new_value = optax.tree.get(opt_state, "value")
            new_grad = optax.tree.get(opt_state, "grad")
            scale = jnp.maximum(jnp.maximum(jnp.abs(value), jnp.abs(new_value)), 1.0)
            converged = ((_max_abs(new_grad) <= LBFGS_PGTOL)
                         | ((value - new_value) / scale <= LBFGS_RELATIVE_DECREASE))
            return itr + 1, params, opt_state, converged

        converged = _max_abs(jax.grad(objective)(start)) <= LBFGS_PGTOL
        carry = (jnp.asarray(0, jnp.int32), start, self._lbfgs.init(start), converged)
        return jax.lax.while_loop(running, iteration, carry)[1]

    def _penalty_search(self, try_penalty: Callable, penalty: jax.Array, start):
        """``PenaltyLbfgsOptimizer.optimize``'s penalty loop.

        ``try_penalty(p) -> (params, constraint value)`` runs one try (L-BFGS from ``start``);
        ``penalty`` () is the stored penalty. Returns (the kept params, the penalty to store).
        Each try, with c its constraint value and eps = max_kl:

        - keep the try's params if c < eps;
        - on the first try, or whenever c is NaN, choose the direction: increase if c > eps or
          NaN, else decrease, and then also keep the try's params (so a first c == eps is kept);
        - otherwise stop once the constraint is crossed: c <= eps while increasing, c >= eps
          while decreasing (nothing more kept: an increasing run's c == eps is dropped);
        - stop if the penalty tried was already at max_penalty (increasing) or min_penalty
          (decreasing); else scale it by the direction's factor, clip it, and store it.

        At most ``max_penalty_itr`` tries. The stored penalty is the last one assigned: the try
        that stopped the search, or the untried next one when every try ran.
        """
        first_penalty = jnp.clip(jnp.asarray(penalty, jnp.float32), self.min_penalty,
                                 self.max_penalty)

        def running(carry):
            itr, _, _, _, stopped = carry
            return (itr < self.max_penalty_itr) & ~stopped

        def one_try(carry):
            itr, current, factor, kept, _ = carry
            params, constraint = try_penalty(current)
            satisfied = constraint < self.max_kl
            violated = (constraint > self.max_kl) | jnp.isnan(constraint)
            choose = (factor == NO_FACTOR) | jnp.isnan(constraint)
            new_factor = jnp.where(
                choose,
                jnp.where(violated, self.increase_penalty_factor, self.decrease_penalty_factor),
                factor)
            keep = satisfied | (choose & ~violated)
            kept = jax.tree.map(lambda new, old: jnp.where(keep, new, old), params, kept)
            crossed = ~choose & (((factor > 1) & (constraint <= self.max_kl))
                                 | ((factor < 1) & (constraint >= self.max_kl)))
            at_bound = (((current >= self.max_penalty) & (new_factor > 1))
                        | ((current <= self.min_penalty) & (new_factor < 1)))
            stopped = crossed | at_bound
            following = jnp.clip(current * new_factor, self.min_penalty, self.max_penalty)
            return (itr + 1, jnp.where(stopped, current, following), new_factor, kept, stopped)

        carry = (jnp.asarray(0, jnp.int32), first_penalty, jnp.asarray(NO_FACTOR, jnp.float32),
                 start, jnp.asarray(False))
        _, final_penalty, _, kept, _ = jax.lax.while_loop(running, one_try, carry)
        return kept, final_penalty
