"""PPO with GAE, shared by every student and teacher, for any policy ``zone.learners.rollout``
can run (recurrent or feedforward, categorical or Gaussian).

Defaults are PAIRED's (ucl-dark/paired): Adam 1e-4 (eps 1e-5), 5 epochs, 1 minibatch, clip 0.2
with value clipping, value coefficient 0.5, global gradient norm clipped at 0.5, gamma 0.995,
GAE lambda 0.95, advantages normalised, entropy 0.

Episode ends that are not the goal, two of them, are handled as ucl-dark/paired handles them
unless a flag says otherwise:

- The time limit (``bootstrap_time_limits``). The reference treats a time-limit cut as a
  terminal: its ``use_proper_time_limits`` path overwrites value predictions only at indices
  that are masked out of the previous step's return and cancel in their own, so the cut step's
  target is its reward alone. With the flag on, zone's correction: the cut step's advantage is
  zero (its target is its own value estimate) and the step before it bootstraps from that
  estimate, so a cut is not read as a failure.
- The rollout's end (``bootstrap_rollout_end``). The reference forces ``done`` at the last step
  of every rollout, so an episode still running there ends with value 0. With the flag on, the
  last step bootstraps from the critic's value of the observation after it (what jaxued does).

The paper preset keeps both off (the reference's returns exactly); a test computes both on a
hand-built rollout.

Each update replays the whole rollout through the network from the rollout's initial state
(zero for an LSTM: ``apply_fn`` gets carry None; a rollout that continued an earlier one's
episodes passes its starting carry, ``Batch.start_carry``) with the stored episode resets;
minibatches split the environments.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Callable, Literal

import jax
import jax.numpy as jnp
import optax
from flax import struct
from flax.training.train_state import TrainState

from zone.learners.rollout import RolloutEnd, Trajectory

# ucl-dark/paired normalises advantages by (A - mean) / (std + 1e-5), with PyTorch's unbiased std.
ADVANTAGE_EPS = 1e-5


@dataclass(frozen=True)
class PPOConfig:
    """PPO's hyperparameters (PAIRED's values by default)."""

    learning_rate: float = 1e-4
    adam_eps: float = 1e-5
    num_steps: int = 256
    epochs: int = 5
    minibatches: int = 1
    clip_eps: float = 0.2
    clip_value: bool = True
    value_coef: float = 0.5
    entropy_coef: float = 0.0
    max_grad_norm: float = 0.5
    gamma: float = 0.995
    gae_lambda: float = 0.95
    normalize_advantages: bool = True
    bootstrap_time_limits: bool = False
    """bootstrap an episode cut by the time limit from the critic (off: the cut is a terminal,
    as in ucl-dark/paired)"""
    bootstrap_rollout_end: bool = False
    """bootstrap an episode still running at the rollout's last step from the critic (off: it
    ends there with value 0, as ucl-dark/paired forces done at the last step)"""
    lr_schedule: Literal["constant", "linear"] = "constant"
    """the learning rate over the run: constant (ucl-dark/paired), or linear, JaxUED's
    linear_schedule: lr * (1 - floor(k / (epochs * minibatches)) / anneal_updates) at the k-th
    gradient step applied, so an update that trains nothing (Robust PLR's new levels) does not
    advance it"""
    anneal_updates: int = 0
    """the updates a linear schedule anneals over (0: the run's own count, set when the run is
    built; a run grown when it resumes anneals over its new length from then on, as JaxUED's
    schedule would with a larger num_updates)"""


def learning_rate(config: PPOConfig) -> float | optax.Schedule:
    """The learning rate ``config`` asks for: a float, or a function of the count of gradient
    steps applied (``lr_schedule``)."""
    if config.lr_schedule == "constant":
        return config.learning_rate
    if config.anneal_updates < 1:
        raise ValueError("ppo.lr_schedule 'linear' needs ppo.anneal_updates, the run's update count")
    steps_per_update = config.epochs * config.minibatches

    def linear(count):
        return config.learning_rate * (1.0 - (count // steps_per_update) / config.anneal_updates)
    return linear


@functools.lru_cache(maxsize=None)
def make_optimizer(config: PPOConfig) -> optax.GradientTransformation:
    """The config's optimiser: one object per config (a config is a frozen dataclass), so that
    every state a loop initialises has the same tree, its optimiser's functions included, and
    one compiled program takes them all."""
    return optax.chain(
        optax.clip_by_global_norm(config.max_grad_norm),
        optax.adam(learning_rate(config), eps=config.adam_eps),
    )


def new_train_state(apply_fn: Callable, params, config: PPOConfig) -> TrainState:
    """A PPO learner's state: ``params`` with the config's optimiser, and its step count an
    int32 array from the start. flax's ``TrainState.create`` leaves ``step`` the Python int 0,
    which a compiled update turns into an int32 array: a state built outside a compiled function
    (the trainer's) then differs from every state after it, and a checkpoint of one no longer
    restores into the other."""
    return TrainState.create(apply_fn=apply_fn, params=params, tx=make_optimizer(config)
                             ).replace(step=jnp.zeros((), jnp.int32))


def gae(rewards, values, done, truncated, last_value, gamma: float, lam: float,
        bootstrap_time_limits: bool = False, bootstrap_rollout_end: bool = False):
    """Generalised advantage estimation over (T, B) arrays.

    ``done`` marks every episode end (goal or time limit), ``truncated`` the time-limit ones;
    ``last_value`` (B,) is the critic's value after the last step. The two flags are
    ``PPOConfig``'s (see the module's docstring). Returns (advantages, value targets), (T, B).
    """
    if not bootstrap_rollout_end:
        last_value = jnp.zeros_like(last_value)
    next_values = jnp.concatenate([values[1:], last_value[None]], axis=0)

    def step(next_advantage, inputs):
        reward, value, next_value, d, cut = inputs
        not_done = 1.0 - d.astype(jnp.float32)
        delta = reward + gamma * next_value * not_done - value
        advantage = delta + gamma * lam * not_done * next_advantage
        if bootstrap_time_limits:
            advantage = jnp.where(cut, 0.0, advantage)
        return advantage, advantage

    _, advantages = jax.lax.scan(
        step, jnp.zeros_like(last_value), (rewards, values, next_values, done, truncated),
        reverse=True)
    return advantages, advantages + values


@struct.dataclass
class Batch:
    """A trajectory with its advantages and value targets, (T, B) each; ``start_carry``, the
    policy's carry (B, ...) at the rollout's first step, or None for the zero state."""

    trajectory: Trajectory
    advantages: jax.Array
    targets: jax.Array
    start_carry: Any = None


def make_batch(trajectory: Trajectory, end: RolloutEnd, config: PPOConfig,
               start_carry: Any = None) -> Batch:
    advantages, targets = gae(trajectory.rewards, trajectory.values, trajectory.done,
                              trajectory.truncated, end.value, config.gamma, config.gae_lambda,
                              config.bootstrap_time_limits, config.bootstrap_rollout_end)
    if config.normalize_advantages:
        advantages = ((advantages - advantages.mean())
                      / (advantages.std(ddof=1) + ADVANTAGE_EPS))
    return Batch(trajectory=trajectory, advantages=advantages, targets=targets,
                 start_carry=start_carry)


def loss_terms(params, apply_fn: Callable, batch: Batch, config: PPOConfig):
    """The PPO loss pieces per step, (T, B) each: policy, value and entropy terms, and the
    diagnostics (approximate KL, clipped share)."""
    traj = batch.trajectory
    policy, values, _ = apply_fn(params, traj.obs, traj.resets, batch.start_carry)
    log_probs = policy.log_prob(traj.actions)
    entropy = policy.entropy()

    log_ratio = log_probs - traj.log_probs
    ratio = jnp.exp(log_ratio)
    adv = batch.advantages
    clipped_ratio = jnp.clip(ratio, 1.0 - config.clip_eps, 1.0 + config.clip_eps)
    policy = -jnp.minimum(ratio * adv, clipped_ratio * adv)

    value_error = (values - batch.targets) ** 2
    if config.clip_value:
        clipped_values = traj.values + jnp.clip(values - traj.values, -config.clip_eps, config.clip_eps)
        value_error = jnp.maximum(value_error, (clipped_values - batch.targets) ** 2)
    value = 0.5 * value_error
    return {
        "policy": policy,
        "value": value,
        "entropy": entropy,
        "approx_kl": (ratio - 1.0) - log_ratio,
        "clip_frac": (jnp.abs(ratio - 1.0) > config.clip_eps).astype(jnp.float32),
    }


def total_loss(terms: dict, config: PPOConfig) -> jax.Array:
    """Combines the per-step terms (any shape) into the scalar PPO loss."""
    return (terms["policy"].mean() + config.value_coef * terms["value"].mean()
            - config.entropy_coef * terms["entropy"].mean())


def loss(params, apply_fn: Callable, batch: Batch, config: PPOConfig):
    terms = loss_terms(params, apply_fn, batch, config)
    return total_loss(terms, config), {k: v.mean() for k, v in terms.items()}


def _split_envs(batch: Batch, order, minibatches: int) -> Batch:
    """Reorders the env axis (axis 1 of the (T, B) arrays, axis 0 of the start carry) and
    splits it into minibatches along a new leading axis."""
    def split(x):
        x = jnp.take(x, order, axis=1)
        return x.reshape((x.shape[0], minibatches, -1) + x.shape[2:]).swapaxes(0, 1)

    def split_carry(x):
        return jnp.take(x, order, axis=0).reshape((minibatches, -1) + x.shape[1:])

    steps = jax.tree_util.tree_map(split, batch.replace(start_carry=None))
    return steps.replace(start_carry=jax.tree_util.tree_map(split_carry, batch.start_carry))


def update(key: jax.Array, train_state: TrainState, batch: Batch, config: PPOConfig):
    """``epochs`` passes of minibatch gradient steps over the batch.

    Returns the new train state and the metrics averaged over all gradient steps, among them
    the global gradient norm before clipping (``grad_norm``).
    """
    grad_fn = jax.value_and_grad(loss, has_aux=True)
    num_envs = batch.advantages.shape[1]

    def minibatch_step(state, minibatch):
        (value, metrics), grads = grad_fn(state.params, state.apply_fn, minibatch, config)
        metrics = dict(metrics, loss=value, grad_norm=optax.tree.norm(grads))
        return state.apply_gradients(grads=grads), metrics

    # The epochs are unrolled rather than scanned: XLA compiles five straight-line passes into
    # a program about 1.5x faster than a scan over them (measured on the paper configuration).
    metrics = []
    for epoch_key in jax.random.split(key, config.epochs):
        if config.minibatches == 1:
            train_state, epoch_metrics = minibatch_step(train_state, batch)
        else:
            order = jax.random.permutation(epoch_key, num_envs)
            train_state, epoch_metrics = jax.lax.scan(
                minibatch_step, train_state, _split_envs(batch, order, config.minibatches))
        metrics.append(epoch_metrics)
    metrics = jax.tree_util.tree_map(lambda *m: jnp.stack(m), *metrics)
    return train_state, jax.tree_util.tree_map(jnp.mean, metrics)


class PPOLearner:
    """PPO as a learner (``zone.learners``): the state is a flax ``TrainState`` with the config's
    optimiser; ``update`` builds the batch (GAE) and runs ``update``'s epochs."""

    def __init__(self, apply_fn: Callable, config: PPOConfig):
        self.apply_fn, self.config = apply_fn, config

    def init(self, key: jax.Array, params) -> TrainState:
        del key  # PPO's state is deterministic given the parameters
        return new_train_state(self.apply_fn, params, self.config)

    def params(self, state: TrainState):
        return state.params

    def update(self, key: jax.Array, state: TrainState, trajectory: Trajectory, end: RolloutEnd,
               mask=None, start_carry=None) -> tuple[TrainState, dict]:
        if mask is not None:
            raise ValueError("PPO learns from whole rollouts: REJECT selects their tasks instead")
        return update(key, state, make_batch(trajectory, end, self.config, start_carry),
                      self.config)
