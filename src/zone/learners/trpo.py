"""Trust region policy optimisation as rllab runs it for the Goal GAN students.

The reference is rllab-curriculum's vendored rllab: ``rllab/algos/trpo.py`` (TRPO = NPO with the
``ConjugateGradientOptimizer``), ``rllab/algos/npo.py`` (the surrogate loss and the mean-KL
constraint), ``rllab/optimizers/conjugate_gradient_optimizer.py`` (the step),
``rllab/misc/krylov.py`` (``cg``) and ``rllab/sampler/base.py`` (``BaseSampler.process_samples``:
returns, GAE with the baseline, advantage centring). One update:

1. the surrogate loss L(theta) = -mean(ratio * A), ratio = pi_theta(a|s) / pi_old(a|s), and its
   gradient g at the batch's policy (theta = theta_old);
2. the direction s = H^-1 g by 10 conjugate-gradient iterations, H the Hessian of the mean
   KL(pi_old || pi_theta) plus damping * I, applied to vectors without forming it;
3. the step theta_old - r^k * beta * s, beta = sqrt(2 * max_kl / (s^T H s)), for r^k = 0.8^0 ..
   0.8^14: the first with L below its old value and mean KL <= max_kl is taken; if none is, the
   parameters stay as they were.

Means over the batch are mask-weighted: a step with mask 0 (rejected by REJECT) counts for
nothing, the generalisation of rllab's own ``valid``-weighted means for padded recurrent batches.

Everything is traceable: ``update`` runs inside ``jax.jit`` (``policy_apply`` and the config
static), with the conjugate gradient and the line search as ``lax.while_loop``s. The line search is
a loop rather than a scan over all 15 ratios because the first ratio is usually accepted: the loop
stops there, a scan would always pay for 15 evaluations of the loss and KL over the whole batch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, NamedTuple, Optional

import distrax
import jax
import jax.numpy as jnp
from flax import struct
from jax.flatten_util import ravel_pytree

from zone.learners import baselines

# rllab's krylov.cg stops once the squared residual falls below 1e-10.
CG_RESIDUAL_TOL = 1e-10
# conjugate_gradient_optimizer.py: sqrt(2 * max_kl / (s^T H s + 1e-8)), and 1 if that is NaN.
STEP_SIZE_EPS = 1e-8
FALLBACK_STEP_SIZE = 1.0
# rllab/algos/util.py: center_advantages divides by std + 1e-8, shift_advantages_to_positive
# adds 1e-8 after subtracting the minimum.
ADVANTAGE_EPS = 1e-8


@dataclass(frozen=True)
class TRPOConfig:
    """TRPO's settings; defaults the Goal GAN point-maze student's (maze_gan_algo.py:
    ``TRPO(step_size=0.01, discount=v['discount'] = 0.99)``, the rest rllab's defaults:
    ``ConjugateGradientOptimizer`` cg_iters 10, reg_coeff 1e-5, backtrack_ratio 0.8,
    max_backtracks 15; ``BatchPolopt`` gae_lambda 1, center_adv True, positive_adv False)."""

    max_kl: float = 0.01
    cg_iters: int = 10
    cg_damping: float = 1e-5
    backtrack_ratio: float = 0.8
    max_backtracks: int = 15
    gamma: float = 0.99
    gae_lambda: float = 1.0
    center_adv: bool = True
    """normalise the advantages to mean 0 and standard deviation 1 over the counted steps"""
    positive_adv: bool = False
    """shift the advantages so that the smallest is 1e-8 (after centring, if that is on)"""


@struct.dataclass
class TRPOBatch:
    """What one update learns from, arrays (T, B, ...): observations (T, B, obs_dim), actions
    (T, B, act_dim), advantages (T, B), mask (T, B) float (1 where a step counts), and resets
    (T, B) bool (an episode starts at the step; read by recurrent policies only)."""

    obs: jax.Array
    actions: jax.Array
    advantages: jax.Array
    mask: jax.Array
    resets: jax.Array


def make_batch(obs: jax.Array, actions: jax.Array, advantages: jax.Array,
               mask: Optional[jax.Array] = None, done: Optional[jax.Array] = None) -> TRPOBatch:
    """A batch from rollout arrays: ``mask`` None counts every step; ``resets`` follow from
    ``done`` (T, B) (an episode starts at the rollout's first step and after every ``done``),
    None meaning one episode per environment."""
    shape = advantages.shape
    mask = jnp.ones(shape, jnp.float32) if mask is None else jnp.asarray(mask, jnp.float32)
    first = jnp.ones((1,) + shape[1:], jnp.bool_)
    later = (jnp.zeros((shape[0] - 1,) + shape[1:], jnp.bool_) if done is None
             else jnp.asarray(done, jnp.bool_)[:-1])
    return TRPOBatch(obs=obs, actions=actions, advantages=advantages, mask=mask,
                     resets=jnp.concatenate([first, later], axis=0))


def masked_mean(x: jax.Array, mask: jax.Array) -> jax.Array:
    """The mask-weighted mean of x (T, B); 0 when nothing counts."""
    return (x * mask).sum() / jnp.maximum(mask.sum(), 1.0)


# Samples: returns and advantages (rllab's BaseSampler.process_samples).

def discounted_cumsum(x: jax.Array, done: jax.Array, discount: float) -> jax.Array:
    """y_t = x_t + discount * y_{t+1} within each episode, over (T, B): the sum restarts after
    every ``done`` step, and stops at the rollout's last step (an episode still running there is
    a path cut at that step, as rllab's process_samples treats every path's end)."""
    not_done = 1.0 - jnp.asarray(done, jnp.float32)

    def step(following, inputs):
        value, keep = inputs
        total = value + discount * keep * following
        return total, total

    _, sums = jax.lax.scan(step, jnp.zeros_like(x[0]), (x, not_done), reverse=True)
    return sums


def discounted_returns(rewards: jax.Array, done: jax.Array, gamma: float) -> jax.Array:
    """(T, B): each step's discounted return to its episode's end (rllab's ``path["returns"]``,
    the linear baseline's regression target)."""
    return discounted_cumsum(jnp.asarray(rewards, jnp.float32), done, gamma)


def gae_advantages(rewards: jax.Array, done: jax.Array, baseline_values: jax.Array,
                   gamma: float, lam: float) -> jax.Array:
    """GAE(gamma, lambda) with a baseline over (T, B): delta_t = r_t + gamma * b_{t+1} - b_t with
    b after an episode's last step 0 (rllab appends 0 to every path's baselines), advantages the
    (gamma * lambda)-discounted sums of the deltas within each episode."""
    not_done = 1.0 - jnp.asarray(done, jnp.float32)
    following = jnp.concatenate([baseline_values[1:], jnp.zeros_like(baseline_values[:1])], 0)
    deltas = rewards + gamma * not_done * following - baseline_values
    return discounted_cumsum(deltas, done, gamma * lam)


def normalise_advantages(advantages: jax.Array, mask: jax.Array, center: bool,
                         positive: bool) -> jax.Array:
    """rllab's ``center_advantages`` ((A - mean) / (std + 1e-8), the population std) and
    ``shift_advantages_to_positive`` (A - min + 1e-8), with the statistics over counted steps."""
    if center:
        mean = masked_mean(advantages, mask)
        std = jnp.sqrt(masked_mean((advantages - mean) ** 2, mask))
        advantages = (advantages - mean) / (std + ADVANTAGE_EPS)
    if positive:
        smallest = jnp.where(mask > 0, advantages, jnp.inf).min()
        advantages = advantages - smallest + ADVANTAGE_EPS
    return advantages


def compute_advantages(rewards: jax.Array, done: jax.Array, baseline_values: jax.Array,
                       mask: jax.Array, config: TRPOConfig) -> jax.Array:
    """(T, B) rewards, done, baseline predictions, mask -> the advantages TRPO learns from:
    GAE with the config's gamma and lambda, then centred (and shifted) as configured."""
    advantages = gae_advantages(jnp.asarray(rewards, jnp.float32), done, baseline_values,
                                config.gamma, config.gae_lambda)
    return normalise_advantages(advantages, jnp.asarray(mask, jnp.float32), config.center_adv,
                                config.positive_adv)


def process_samples(baseline, baseline_state, obs: jax.Array, rewards: jax.Array,
                    done: jax.Array, mask: Optional[jax.Array], config: TRPOConfig,
                    start_time: Optional[jax.Array] = None) -> tuple[jax.Array, Any]:
    """rllab's process_samples with a baseline, over rollout arrays (T, B, ...).

    ``baseline`` is a baseline object (``zone.learners.baselines.LinearBaseline`` or
    ``zone.learners.mlp_baseline.GaussianMLPBaseline``), ``baseline_state`` its fitted state.
    In rllab's order: the baseline fitted on the previous batch predicts this batch's values,
    the advantages follow from them (``compute_advantages``), and only then is the baseline refitted
    on this batch's returns. ``start_time`` (B,) is each environment's step index within its
    episode at the rollout's first step (None: fresh episodes). Returns (advantages (T, B), the
    refitted baseline state).
    """
    mask = jnp.ones(rewards.shape, jnp.float32) if mask is None else mask
    time = baselines.episode_time(done, start_time)
    values = baseline.predict(baseline_state, obs, time)
    advantages = compute_advantages(rewards, done, values, mask, config)
    returns = discounted_returns(rewards, done, config.gamma)
    return advantages, baseline.fit(baseline_state, obs, returns, time, mask)


# The natural-gradient step (rllab's ConjugateGradientOptimizer).

def conjugate_gradient(matvec: Callable[[jax.Array], jax.Array], b: jax.Array, iters: int,
                       residual_tol: float = CG_RESIDUAL_TOL) -> jax.Array:
    """x ~ A^-1 b for a symmetric positive-definite A given as ``matvec``, b (n,) -> x (n,):
    rllab's ``krylov.cg``, from x = 0, at most ``iters`` iterations, stopping once r.r falls below
    ``residual_tol``. One difference, for a b that is already (near) zero: rllab runs its first
    iteration before testing the residual, which divides 0 by 0 there; this returns x = 0."""

    def iterate(state):
        i, x, r, p, r_dot_r = state
        z = matvec(p)
        alpha = r_dot_r / (p @ z)
        x = x + alpha * p
        r = r - alpha * z
        new_r_dot_r = r @ r
        p = r + (new_r_dot_r / r_dot_r) * p
        return i + 1, x, r, p, new_r_dot_r

    def unconverged(state):
        i, _, _, _, r_dot_r = state
        return (i < iters) & (r_dot_r >= residual_tol)

    state = (0, jnp.zeros_like(b), b, b, b @ b)
    return jax.lax.while_loop(unconverged, iterate, state)[1]


def fisher_vector_product(mean_kl: Callable[[jax.Array], jax.Array], flat_params: jax.Array,
                          damping: float) -> Callable[[jax.Array], jax.Array]:
    """v (n,) -> (H + damping * I) v, H the Hessian of ``mean_kl`` (flat parameters (n,) -> the
    mean KL(pi_old || pi)) at ``flat_params``: forward-over-reverse (``jax.jvp`` of
    ``jax.grad``), as rllab's ``PerlmutterHvp`` differentiates the gradient's inner product with
    v, and with ``damping * v`` added as its ``build_eval`` adds ``reg_coeff * x``. At the old
    parameters this Hessian is the policy's Fisher information matrix."""
    kl_grad = jax.grad(mean_kl)

    def product(v):
        return jax.jvp(kl_grad, (flat_params,), (v,))[1] + damping * v

    return product


class Objectives(NamedTuple):
    """The batch's objectives as functions of a flat parameter vector: ``flat`` the current
    parameters (n,), ``unravel`` its inverse, ``loss_and_kl(flat) -> (surrogate loss, mean KL
    from the current policy)``, and ``old`` the current policy's distribution over the batch."""

    flat: jax.Array
    unravel: Callable
    loss_and_kl: Callable[[jax.Array], tuple[jax.Array, jax.Array]]
    old: distrax.Distribution


def objectives(params, policy_apply: Callable, batch: TRPOBatch) -> Objectives:
    """The surrogate loss -mean(ratio * A) and the mean KL(pi_old || pi_theta) of rllab's NPO
    (npo.py), mask-weighted, with pi_old the policy at ``params``.

    ``policy_apply(params, obs, resets, carry) -> (distribution, values, carry)`` is the
    project's policy interface (carry None: the policy's initial state). The old policy is
    evaluated here rather than stored with the rollout: the parameters have not moved since the
    rollout, so it is the distribution that drew the actions (rllab reads it from agent_infos).
    """
    flat, unravel = ravel_pytree(params)
    old, _, _ = policy_apply(params, batch.obs, batch.resets, None)
    old_log_prob = old.log_prob(batch.actions)

    def loss_and_kl(flat_params):
        new, _, _ = policy_apply(unravel(flat_params), batch.obs, batch.resets, None)
        ratio = jnp.exp(new.log_prob(batch.actions) - old_log_prob)
        loss = -masked_mean(ratio * batch.advantages, batch.mask)
        return loss, masked_mean(old.kl_divergence(new), batch.mask)

    return Objectives(flat=flat, unravel=unravel, loss_and_kl=loss_and_kl, old=old)


def update(key: jax.Array, params, policy_apply: Callable, batch: TRPOBatch,
           config: TRPOConfig):
    """One TRPO step -> (params, metrics).

    ``params`` is the policy's parameter pytree (what ``policy_apply`` takes; with the Gaussian
    MLP policy, ``variables`` as ``init`` returns them), ``batch`` a ``TRPOBatch``. TRPO draws no
    random numbers: ``key`` is there so that every learner's update has the same signature.

    Metrics (scalars): ``loss_before`` / ``loss_after`` (the surrogate at the old and the new
    parameters), ``kl`` (mean KL of the step taken; 0 when rejected), ``backtracks`` (index of the
    last ratio tried, rllab's logged ``n_iter``), ``accepted`` (1 when a step was taken),
    ``entropy`` and ``mean_std`` (of the policy that collected the batch, as rllab logs them).
    """
    del key
    obj = objectives(params, policy_apply, batch)
    flat = obj.flat

    def loss(flat_params):
        return obj.loss_and_kl(flat_params)[0]

    def mean_kl(flat_params):
        return obj.loss_and_kl(flat_params)[1]

    loss_before, gradient = jax.value_and_grad(loss)(flat)
    fisher = fisher_vector_product(mean_kl, flat, config.cg_damping)
    direction = conjugate_gradient(fisher, gradient, config.cg_iters)
    step_size = jnp.sqrt(2.0 * config.max_kl / (direction @ fisher(direction) + STEP_SIZE_EPS))
    step_size = jnp.where(jnp.isnan(step_size), FALLBACK_STEP_SIZE, step_size)
    full_step = step_size * direction

    def candidate(index):
        return flat - config.backtrack_ratio ** index * full_step

    def try_step(state):
        index, _, _, _ = state
        new_loss, new_kl = obj.loss_and_kl(candidate(index))
        # A NaN loss or KL fails both comparisons, so it is rejected as rllab rejects it.
        accepted = (new_loss < loss_before) & (new_kl <= config.max_kl)
        return index + 1, accepted, new_loss, new_kl

    def searching(state):
        index, accepted, _, _ = state
        return (index < config.max_backtracks) & ~accepted

    start = (0, jnp.array(False), loss_before, jnp.zeros_like(loss_before))
    tried, accepted, new_loss, new_kl = jax.lax.while_loop(searching, try_step, start)
    new_flat = jnp.where(accepted, candidate(tried - 1), flat)

    mask = batch.mask
    metrics = {
        "loss_before": loss_before,
        "loss_after": jnp.where(accepted, new_loss, loss_before),
        "kl": jnp.where(accepted, new_kl, 0.0),
        "backtracks": (tried - 1).astype(jnp.float32),
        "accepted": accepted.astype(jnp.float32),
        "entropy": masked_mean(obj.old.entropy(), mask),
        "mean_std": masked_mean(obj.old.stddev().mean(-1), mask),
    }
    return obj.unravel(new_flat), metrics


# The learner interface (``zone.learners``) over rollouts.

@struct.dataclass
class TRPOState:
    """A TRPO student: the policy's parameters and the baseline fitted beside it."""

    params: object
    baseline: Any


class TRPOLearner:
    """TRPO with a baseline, as a learner: ``init(key, params) -> TRPOState``;
    ``update(key, state, trajectory, end, mask=None) -> (state, metrics)`` from a rollout's
    ``zone.learners.rollout.Trajectory`` (T, B) over flat observations (T, B, obs_dim).

    ``baseline``: rllab's linear feature baseline (``baselines.LinearBaseline``, the point maze's
    and the maze Ant's) or its Gaussian MLP baseline (``mlp_baseline.GaussianMLPBaseline``, the
    free Ant's)."""

    def __init__(self, apply_fn: Callable, config: TRPOConfig, baseline):
        self.apply_fn, self.config, self.baseline = apply_fn, config, baseline

    def init(self, key: jax.Array, params) -> TRPOState:
        return TRPOState(params=params, baseline=self.baseline.init(key))

    def params(self, state: TRPOState):
        return state.params

    def update(self, key: jax.Array, state: TRPOState, trajectory, end=None,
               mask: Optional[jax.Array] = None) -> tuple[TRPOState, dict]:
        """One TRPO step on a rollout whose episodes all start inside it (``end`` is unused: an
        episode still running at the rollout's last step is a path cut there, as rllab cuts its
        last path)."""
        del end
        advantages, baseline = process_samples(self.baseline, state.baseline, trajectory.obs,
                                               trajectory.rewards, trajectory.done, mask,
                                               self.config)
        batch = make_batch(trajectory.obs, trajectory.actions, advantages, mask, trajectory.done)
        params, metrics = update(key, state.params, self.apply_fn, batch, self.config)
        return TRPOState(params=params, baseline=baseline), metrics
