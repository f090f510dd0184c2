"""Soft actor-critic, the student of the paper's continuous domains, as CuSP (Du et al. 2022) runs
it.

The reference is yuqingd/cusp: ``agents/sac.py`` (``SACAgent``), ``agents/actor.py``
(``DiagGaussianActor``, ``SquashedNormal``), ``agents/critic.py`` (``DoubleQCritic``),
``utils/utils.py`` (``mlp``, ``weight_init``, ``soft_update_params``), ``agents/sac_trainer.py``
(``generate_traj``, the loop that acts and updates), ``config/agent/sac.yaml`` and
``config/train.yaml``. One update, in the reference's order (``SACAgent.update``, sac.py:215-239):

1. critic: a' ~ pi(.|s') from the current actor, y = r + gamma * not_done * (min(Q1', Q2')(s', a')
   - alpha * log pi(a'|s')) from the target critics, held fixed; loss mse(Q1, y) + mse(Q2, y);
   one Adam step;
2. actor: a ~ pi(.|s) reparameterised, loss mean(alpha * log pi(a|s) - min(Q1, Q2)(s, a)) with
   the critics just stepped and alpha fixed; one Adam step;
3. temperature: loss alpha * mean(-log pi(a|s) - target_entropy), the log-probs those of step 2's
   pass (before the actor's step) held fixed, minimised over log alpha; one Adam step;
4. every 2nd update the target critics move to tau * critic + (1 - tau) * target.

Settings, each checked against the reference (path:line in yuqingd/cusp):

- networks (``SACConfig.hidden``): actor and each critic Linear-ReLU-Linear-ReLU-Linear with 1024
  units (sac.yaml:36-37, 45-46 ``hidden_dim: 1024``, ``hidden_depth: 2``; utils.py:586-597
  ``mlp``); the critics see concat(obs, action) (critic.py:50) and are two separate networks
  (critic.py:30-31), here stacked on a leading axis of 2 and applied with ``vmap``; the actor's
  output is (mean, raw log-std) (actor.py:105).
- initialisation: every Linear orthogonal with gain 1 (``nn.init.orthogonal_``'s default) and
  zero bias (utils.py:562-567 ``weight_init``, applied at actor.py:89, critic.py:34). The
  sqrt(2)-gain initialiser of ``agents/model.py`` belongs to the PPO networks, not SAC's.
- log-std: tanh, then rescaled affinely into [-5, 2]: log_std = -5 + 0.5 * 7 * (tanh(raw) + 1)
  (actor.py:106-109; bounds sac.yaml:47), not clipped.
- policy: Normal(mean, exp(log_std)) squashed by tanh (actor.py:44-51), log-probs summed over
  the action dimensions (sac.py:144, 176), the Jacobian term 2 (log 2 - x - softplus(-2 x))
  (actor.py:41), evaluated at the pre-tanh sample (the transform caches it, actor.py:20): here
  ``distrax.Transformed(MultivariateNormalDiag, Block(Tanh))`` with ``sample_and_log_prob``,
  the same formula from the forward pass. The deterministic action is tanh(mean) (actor.py:53-58,
  ``dist.mean`` at sac.py:121). The reference then clamps actions to the action range
  (sac.py:125); tanh already keeps them in [-1, 1], so ``act`` returns [-1, 1] and a world with
  other bounds rescales.
- Adam, lr 1e-4 for actor, critic and temperature (sac.yaml:14, 16, 20), betas (0.9, 0.999) for
  all three (sac.yaml:15, 18, 22), eps PyTorch's default 1e-8 (sac.py:77-91 name none).
- temperature: alpha = exp(log alpha) starts at 0.1 (sac.yaml:13, sac.py:69) and is learned
  (sac.yaml:26); the loss multiplies alpha itself, not log alpha (sac.py:208-209); target entropy
  -action_dim (sac.py:74).
- gamma 0.99 (train.yaml:26, passed as ``discount`` at sac.yaml:12); tau 0.005 (sac.yaml:23,
  utils.py:541-544); batch 1024 (sac.yaml:25); the actor and temperature update on every update
  (``actor_update_frequency: 1``, sac.yaml:19, sac.py:234), the target every 2 (sac.yaml:24,
  sac.py:237).
- critic loss: the two mean squared errors summed, no factor 1/2 (sac.py:161; ``avec_loss`` off,
  sac.yaml:27). The target critics start as copies of the critics (sac.py:66).
- bootstrapping: the target uses ``not_done_no_max`` (sac.py:232), the flag that counts a time
  limit cut as not done (sac_trainer.py:409, replay_buffer.py:59). In the reference's loop that
  branch never fires, though: ``for episode_step in range(max_episode_steps - 1)``
  (sac_trainer.py:392) stops before ``episode_step + 1 == max_episode_steps``, so the stored flag
  is the environment's own ``done``. Here the buffer's ``not_done`` is whatever its writer says
  (``zone.learners.replay``); a time-limit cut should be written as not done.
- the loop (for the trainer; not this module's): replay capacity 10M (train.yaml:66
  ``${num_env_steps}`` = 10e6, train.yaml:21); one update per environment step, before the step
  (sac_trainer.py:398-401), once more than 5,000 steps have been taken (train.yaml:67; the test
  at sac_trainer.py:398 is ``agent_step > num_seed_steps``). During those seed steps the reference
  draws a uniformly random action and then overwrites it with the policy's sample
  (sac_trainer.py:393-396), so its seed steps act with the initial policy, not uniformly;
  ``tests/test_sac.py`` and ``benchmarks/sac_learning.py`` follow the code (they update after
  the step, not before it).

Differences from the reference, none of which changes an update's arithmetic:

- The target update counts updates, not environment steps: it happens after every update whose
  count (from 1) is a multiple of 2. The reference tests the environment step (sac.py:237), and
  its first update is at step 5,001, so its target moves after its 2nd, 4th, ... update too.
- Only the reference's configuration is built: the actor updates on every update (no
  ``actor_update_frequency``), the temperature is always learned (no ``learnable_temperature``),
  no AVEC loss, no goal-conditioned embeddings (the trainer sets ``goal_dim = 0``,
  sac_trainer.py:31), no behavioural cloning.
- ``loss_gradient_norms`` (for GRAD) has no counterpart in the reference.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import distrax
import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from zone.learners.replay import Transition
from zone.nets.mlp import MLP

# Twin critics (critic.py:30-31), stacked on a leading axis.
NUM_CRITICS = 2
# utils.py:562-567: nn.init.orthogonal_ at its default gain, zero biases.
ORTHOGONAL_GAIN = 1.0


@dataclass(frozen=True)
class SACConfig:
    """SAC's settings; defaults the reference's (see the module's docstring for file and line)."""

    hidden: tuple[int, ...] = (1024, 1024)
    """hidden layer sizes of the actor and of each critic (ReLU after each)"""
    actor_lr: float = 1e-4
    """Adam learning rate of the actor"""
    critic_lr: float = 1e-4
    """Adam learning rate of the twin critics"""
    alpha_lr: float = 1e-4
    """Adam learning rate of log alpha"""
    adam_b1: float = 0.9
    """Adam's first-moment decay, all three optimisers"""
    adam_b2: float = 0.999
    """Adam's second-moment decay, all three optimisers"""
    adam_eps: float = 1e-8
    """Adam's epsilon (PyTorch's default; the reference sets none)"""
    batch_size: int = 1024
    """transitions per update, sampled from the replay buffer"""
    gamma: float = 0.99
    """discount"""
    tau: float = 0.005
    """Polyak rate of the target critics: target <- tau * critic + (1 - tau) * target"""
    target_update_every: int = 2
    """the target critics move after every update whose count is a multiple of this"""
    init_temperature: float = 0.1
    """alpha before the first update (alpha = exp(log alpha) is learned)"""
    target_entropy: Optional[float] = None
    """the temperature's entropy target; None: -action_dim"""
    log_std_min: float = -5.0
    """the policy's log-std lower bound (tanh-rescaled into [min, max])"""
    log_std_max: float = 2.0
    """the policy's log-std upper bound"""
    replay_capacity: int = 10_000_000
    """replay buffer slots (for the trainer: ``zone.learners.replay.init``)"""
    num_seed_steps: int = 5000
    """environment steps before the first update (for the trainer)"""


@struct.dataclass
class SACState:
    """Everything an update changes: actor params, critic params (every leaf with a leading axis
    of 2, one slice per critic), target critic params (same structure), log_alpha (), the three
    Adam states and ``step`` () int32, the number of updates done."""

    actor_params: dict
    critic_params: dict
    target_critic_params: dict
    log_alpha: jax.Array
    actor_opt_state: optax.OptState
    critic_opt_state: optax.OptState
    alpha_opt_state: optax.OptState
    step: jax.Array


# -- the networks -------------------------------------------------------------------------------


def squash_log_std(raw: jax.Array, low: float, high: float) -> jax.Array:
    """The reference's log-std bound (actor.py:106-109): tanh(raw) rescaled from [-1, 1] onto
    [low, high]: a smooth bound, not a clip. Any shape."""
    return low + 0.5 * (high - low) * (jnp.tanh(raw) + 1.0)


def squashed_gaussian(mean: jax.Array, log_std: jax.Array) -> distrax.Distribution:
    """tanh(Normal(mean, exp(log_std))), the dimensions independent: (..., A) parameters give a
    distribution of batch shape (...) and event (A,) whose log-prob is the sum over A."""
    base = distrax.MultivariateNormalDiag(mean, jnp.exp(log_std))
    return distrax.Transformed(base, distrax.Block(distrax.Tanh(), ndims=1))


class Actor(nn.Module):
    """obs (..., obs_dim) -> (mean (..., A), log_std (..., A)), log_std within
    [log_std_min, log_std_max]."""

    hidden: tuple[int, ...]
    action_dim: int
    log_std_min: float
    log_std_max: float

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        init = nn.initializers.orthogonal(ORTHOGONAL_GAIN)
        out = MLP(self.hidden, nn.relu, 2 * self.action_dim, kernel_init=init,
                  output_kernel_init=init, name="trunk")(obs)
        mean, raw_log_std = jnp.split(out, 2, axis=-1)
        return mean, squash_log_std(raw_log_std, self.log_std_min, self.log_std_max)


class Critic(nn.Module):
    """(obs (..., obs_dim), action (..., A)) -> Q (...): one critic; ``SAC`` stacks two."""

    hidden: tuple[int, ...]

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        init = nn.initializers.orthogonal(ORTHOGONAL_GAIN)
        q = MLP(self.hidden, nn.relu, 1, kernel_init=init, output_kernel_init=init,
                name="q")(jnp.concatenate([obs, action], axis=-1))
        return q[..., 0]


# -- the losses, on plain numbers ---------------------------------------------------------------


def masked_mean(x: jax.Array, mask: Optional[jax.Array] = None) -> jax.Array:
    """The mean of x (B,), over the rows where mask (B,) is 1 when given (0 for an empty mask)."""
    if mask is None:
        return x.mean()
    return (x * mask).sum() / jnp.maximum(mask.sum(), 1.0)


def critic_target(reward: jax.Array, not_done: jax.Array, next_q: jax.Array,
                  next_log_prob: jax.Array, alpha: jax.Array, gamma: float) -> jax.Array:
    """The soft Bellman target (sac.py:149-153): r + gamma * not_done * (min(Q1', Q2') - alpha *
    log pi(a'|s')). reward, not_done, next_log_prob (B,); next_q (2, B), the target critics at
    (s', a'); alpha (). Returns (B,), gradients stopped (the reference detaches it)."""
    soft_value = next_q.min(axis=0) - alpha * next_log_prob
    return jax.lax.stop_gradient(reward + gamma * not_done * soft_value)


def critic_loss(q: jax.Array, target: jax.Array, mask: Optional[jax.Array] = None) -> jax.Array:
    """mse(Q1, y) + mse(Q2, y) (sac.py:161): q (2, B), target (B,), optional mask (B,) weighting
    the rows that count. Returns ()."""
    return masked_mean(((q - target) ** 2).sum(axis=0), mask)


def actor_loss(log_prob: jax.Array, q: jax.Array, alpha: jax.Array,
               mask: Optional[jax.Array] = None) -> jax.Array:
    """mean(alpha * log pi(a|s) - min(Q1, Q2)(s, a)) (sac.py:183-184): log_prob (B,) of the
    reparameterised actions, q (2, B) the critics at them, alpha () held fixed, optional mask
    (B,). Returns ()."""
    return masked_mean(jax.lax.stop_gradient(alpha) * log_prob - q.min(axis=0), mask)


def temperature_loss(log_alpha: jax.Array, log_prob: jax.Array,
                     target_entropy: float) -> jax.Array:
    """alpha * mean(-log pi(a|s) - target_entropy) with alpha = exp(log_alpha) (sac.py:208-209):
    the loss multiplies alpha, not log alpha, and is minimised over log alpha; log_prob (B,) held
    fixed. Its gradient alpha * (entropy - target) lowers alpha while the policy's entropy
    (-mean log_prob) is above the target and raises it below. Returns ()."""
    gap = jax.lax.stop_gradient(-log_prob - target_entropy)
    return jnp.exp(log_alpha) * gap.mean()


def polyak(target, online, tau: float):
    """tau * online + (1 - tau) * target, leaf by leaf (utils.py:541-544)."""
    return jax.tree_util.tree_map(lambda t, o: tau * o + (1.0 - tau) * t, target, online)


@struct.dataclass
class SACPolicy:
    """pi(.|obs) as zone's shared evaluation reads a policy (``zone.evaluate``): indexable over
    its leading axes, ``sample(seed)`` the squashed Gaussian's sample and ``mode()`` the
    reference's deterministic action tanh(mean) (its ``dist.mean``, sac.py:121: the squashed
    Gaussian's median, neither its mode nor its mean). mean, log_std (..., A)."""

    mean: jax.Array
    log_std: jax.Array

    def __getitem__(self, index) -> "SACPolicy":
        return SACPolicy(self.mean[index], self.log_std[index])

    def mode(self) -> jax.Array:
        return jnp.tanh(self.mean)

    def sample(self, seed: jax.Array) -> jax.Array:
        return squashed_gaussian(self.mean, self.log_std).sample(seed=seed)


# -- the learner --------------------------------------------------------------------------------


class SAC:
    """SAC for observations (..., obs_dim) and actions (..., action_dim) in [-1, 1].

    Every method is pure over ``SACState`` and traceable: ``jax.jit(sac.update)`` compiles one
    update, and ``update`` runs as the body of ``jax.lax.scan`` for several per compiled call.
    """

    def __init__(self, obs_dim: int, action_dim: int, config: SACConfig = SACConfig(),
                 action_low=None, action_high=None):
        self.obs_dim, self.action_dim, self.config = obs_dim, action_dim, config
        # An action box other than [-1, 1]: the squashed sample is mapped affinely onto it, and
        # its log-probs lose sum(log(half width)), as the reference's ``scale_action``
        # (sac.py:330-343) does for its goal-emitting teacher; the critics see the mapped action.
        self.action_box = (None if action_low is None else
                           (jnp.asarray(action_low, jnp.float32),
                            jnp.asarray(action_high, jnp.float32)))
        self.actor = Actor(config.hidden, action_dim, config.log_std_min, config.log_std_max)
        self.critic = Critic(config.hidden)
        self.target_entropy = (-float(action_dim) if config.target_entropy is None
                               else config.target_entropy)

        def adam(lr):
            return optax.adam(lr, b1=config.adam_b1, b2=config.adam_b2, eps=config.adam_eps)

        self.actor_tx = adam(config.actor_lr)
        self.critic_tx = adam(config.critic_lr)
        self.alpha_tx = adam(config.alpha_lr)

    def init(self, key: jax.Array) -> SACState:
        """Fresh parameters (the two critics from independent keys), the target critics equal to
        the critics, log alpha = log(init_temperature), Adam states at zero, step 0."""
        actor_key, critic_key = jax.random.split(key)
        obs = jnp.zeros((1, self.obs_dim))
        action = jnp.zeros((1, self.action_dim))
        actor_params = self.actor.init(actor_key, obs)
        # One init per critic, stacked: not ``vmap(self.critic.init)``, whose batched orthogonal
        # initialisers of several layers 512 or more wide never return under jit on XLA:CPU
        # (jax 0.10.2: every thread waits; one critic at a time is fine).
        critic_params = jax.tree_util.tree_map(
            lambda *leaves: jnp.stack(leaves),
            *(self.critic.init(k, obs, action) for k in jax.random.split(critic_key, NUM_CRITICS)))
        log_alpha = jnp.log(jnp.asarray(self.config.init_temperature, jnp.float32))
        return SACState(
            actor_params=actor_params,
            critic_params=critic_params,
            target_critic_params=critic_params,
            log_alpha=log_alpha,
            actor_opt_state=self.actor_tx.init(actor_params),
            critic_opt_state=self.critic_tx.init(critic_params),
            alpha_opt_state=self.alpha_tx.init(log_alpha),
            step=jnp.zeros((), jnp.int32),
        )

    def policy(self, actor_params, obs: jax.Array) -> distrax.Distribution:
        """pi(.|obs): obs (..., obs_dim) -> the tanh-squashed Gaussian (mapped onto the action
        box where one is given), batch shape (...), event (action_dim,)."""
        squashed = squashed_gaussian(*self.actor.apply(actor_params, obs))
        if self.action_box is None:
            return squashed
        return distrax.Transformed(squashed, distrax.Block(self._onto_box(), ndims=1))

    def _onto_box(self) -> distrax.ScalarAffine:
        low, high = self.action_box
        return distrax.ScalarAffine(shift=(high + low) / 2, scale=(high - low) / 2)

    def evaluation_apply(self, actor_params, obs: jax.Array, first: jax.Array, carry):
        """The actor in the shape of zone's policy networks, for ``zone.evaluate``: (obs (...,
        obs_dim), first, carry) -> (``SACPolicy``, no value, the carry unchanged); actions in
        [-1, 1] (a student's, without an action box)."""
        del first
        return SACPolicy(*self.actor.apply(actor_params, obs)), None, carry

    def q_values(self, critic_params, obs: jax.Array, action: jax.Array) -> jax.Array:
        """Both critics: obs (..., obs_dim), action (..., action_dim) -> (2, ...)."""
        return jax.vmap(self.critic.apply, in_axes=(0, None, None))(critic_params, obs, action)

    def act(self, key: jax.Array, state: SACState, obs: jax.Array,
            deterministic: bool = False) -> jax.Array:
        """Actions (..., action_dim) in [-1, 1] (or the action box) for obs (..., obs_dim): a
        sample of pi, or with ``deterministic`` (a Python bool: static under jit) tanh of the
        Gaussian's mean, the reference's evaluation action (sac.py:121)."""
        if deterministic:
            mean, _ = self.actor.apply(state.actor_params, obs)
            action = jnp.tanh(mean)
            return action if self.action_box is None else self._onto_box().forward(action)
        return self.policy(state.actor_params, obs).sample(seed=key)

    # The losses as functions of the parameters they train, shared by ``update`` and
    # ``loss_gradient_norms``.

    def _target(self, key: jax.Array, state: SACState, batch: Transition) -> jax.Array:
        next_action, next_log_prob = self.policy(state.actor_params, batch.next_obs) \
            .sample_and_log_prob(seed=key)
        next_q = self.q_values(state.target_critic_params, batch.next_obs, next_action)
        return critic_target(batch.reward, batch.not_done, next_q, next_log_prob,
                             jnp.exp(state.log_alpha), self.config.gamma)

    def _critic_loss(self, critic_params, batch: Transition, target: jax.Array,
                     mask: Optional[jax.Array] = None):
        q = self.q_values(critic_params, batch.obs, batch.action)
        return critic_loss(q, target, mask), q

    def _actor_loss(self, actor_params, critic_params, alpha: jax.Array, obs: jax.Array,
                    key: jax.Array, mask: Optional[jax.Array] = None):
        action, log_prob = self.policy(actor_params, obs).sample_and_log_prob(seed=key)
        q = self.q_values(critic_params, obs, action)
        return actor_loss(log_prob, q, alpha, mask), log_prob

    def update(self, key: jax.Array, state: SACState, batch: Transition) -> tuple[SACState, dict]:
        """One update on ``batch`` (a ``Transition`` with leading axis B): critic, then actor and
        temperature, then, every ``target_update_every`` updates, the target critics.

        ``key`` is split into (next-action key, action key): the first samples a' for the critic's
        target, the second the actor's reparameterised actions. Metrics (all ()): critic_loss,
        actor_loss, temperature_loss, alpha (the value this update used), entropy (-mean log pi of
        the actor's actions, sac.py:188) and q_mean (both critics' mean on the batch).
        """
        next_key, action_key = jax.random.split(key)
        alpha = jnp.exp(state.log_alpha)

        target = self._target(next_key, state, batch)
        (c_loss, q), critic_grads = jax.value_and_grad(self._critic_loss, has_aux=True)(
            state.critic_params, batch, target)
        critic_updates, critic_opt_state = self.critic_tx.update(
            critic_grads, state.critic_opt_state, state.critic_params)
        critic_params = optax.apply_updates(state.critic_params, critic_updates)

        # The actor learns against the critics just stepped (sac.py:170 before :181).
        (a_loss, log_prob), actor_grads = jax.value_and_grad(self._actor_loss, has_aux=True)(
            state.actor_params, critic_params, alpha, batch.obs, action_key)
        actor_updates, actor_opt_state = self.actor_tx.update(
            actor_grads, state.actor_opt_state, state.actor_params)
        actor_params = optax.apply_updates(state.actor_params, actor_updates)

        t_loss, alpha_grad = jax.value_and_grad(temperature_loss)(
            state.log_alpha, log_prob, self.target_entropy)
        alpha_updates, alpha_opt_state = self.alpha_tx.update(
            alpha_grad, state.alpha_opt_state, state.log_alpha)
        log_alpha = optax.apply_updates(state.log_alpha, alpha_updates)

        step = state.step + 1
        # A select, not lax.cond: on a GPU a cond reads its predicate back to the host each update.
        moves = step % self.config.target_update_every == 0
        target_critic_params = jax.tree_util.tree_map(
            lambda moved, kept: jnp.where(moves, moved, kept),
            polyak(state.target_critic_params, critic_params, self.config.tau),
            state.target_critic_params)

        new_state = SACState(
            actor_params=actor_params,
            critic_params=critic_params,
            target_critic_params=target_critic_params,
            log_alpha=log_alpha,
            actor_opt_state=actor_opt_state,
            critic_opt_state=critic_opt_state,
            alpha_opt_state=alpha_opt_state,
            step=step,
        )
        metrics = {"critic_loss": c_loss, "actor_loss": a_loss, "temperature_loss": t_loss,
                   "alpha": alpha, "entropy": -log_prob.mean(), "q_mean": q.mean()}
        return new_state, metrics

    def loss_gradient_norms(self, key: jax.Array, state: SACState, batch: Transition,
                            task_ids: jax.Array, num_tasks: int) -> jax.Array:
        """GRAD's per-task scores: for each task k, || (d L_actor,k / d actor params,
        d L_critic,k / d critic params) ||, where L_actor,k and L_critic,k are ``update``'s actor
        and critic losses averaged over task k's rows of the batch only.

        Each loss is differentiated with respect to the parameters it trains (the actor loss
        holds the critics fixed), both at ``state``'s parameters (before any update) and both
        against ``state``'s critics. ``key`` is split as ``update`` splits it; the policy's
        samples are drawn once for the whole batch, so every task sees the noise its rows see in
        the whole batch's loss. batch: leading axis B; task_ids (B,) int in [0, num_tasks);
        returns (num_tasks,), 0 for a task without rows. The forward passes do not depend on the
        task and are computed once; ``vmap`` batches the backward passes over the tasks.
        """
        next_key, action_key = jax.random.split(key)
        alpha = jnp.exp(state.log_alpha)
        target = self._target(next_key, state, batch)
        masks = (task_ids[None, :] == jnp.arange(num_tasks)[:, None]).astype(jnp.float32)

        def norm(mask):
            critic_grads, _ = jax.grad(self._critic_loss, has_aux=True)(
                state.critic_params, batch, target, mask)
            actor_grads, _ = jax.grad(self._actor_loss, has_aux=True)(
                state.actor_params, state.critic_params, alpha, batch.obs, action_key, mask)
            return optax.tree.norm((actor_grads, critic_grads))

        return jax.vmap(norm)(masks)
