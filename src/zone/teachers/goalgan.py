"""Goal GAN's teacher (Florensa et al. 2018) as pure JAX pieces, after rllab-curriculum.

The reference's pieces and where they live there:

- ``curriculum/gan/gan.py`` (``FCGAN``): an LSGAN. Generator: noise (4, standard normal) -> 256
  -> 256 ReLU -> tanh; discriminator: 128 -> 128 LeakyReLU(0.1) -> 1; dense layers Glorot-uniform
  with zero biases; TF1's ``RMSPropOptimizer(0.001)`` for both; batch 64. Each GAN iteration is
  one discriminator step on a batch of labelled goals plus 64 generated ones (label 0), then one
  generator step on the same noise against the updated discriminator.
- ``curriculum/state/generator.py`` (``StateGAN``): the box. Goals are normalised by the box's
  *full* width around its centre, ``(g - centre) / (high - low)``, so the goals in the box fill
  only [-0.5, 0.5] of tanh's range and the generator's outputs map to ``centre + tanh * (high -
  low)``: up to a whole width past each edge. Only the sampled goals with noise are clipped to
  the box (``_add_noise_to_states``); the noise is in the box's own units.
- ``curriculum/state/evaluator.py``: the label rules (``labels_from_paths``,
  ``labels_from_rates`` here).
- ``curriculum/experiments/goals/*/..._gan_algo.py``: the outer loop: 200 goals from the
  generator plus 100 from the buffer (``zone.teachers.goal_buffer``), train the student, label,
  train the GAN, add the good goals (and in the point maze and maze Ant the on-policy states) to
  the buffer.

Every function is pure over ``GoalGANState`` (a flax struct whose config is static), with
explicit keys and fixed shapes, so each one jits and a teacher wrapping them stays thin.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from zone import zpd
from zone.nets.mlp import MLP
from zone.teachers.goal_buffer import GoalBuffer, buffer_add, buffer_init, buffer_sample

# The networks are ``zone.nets.mlp.MLP``s, whose defaults are the reference's: tf.layers.dense with
# its xavier_initializer() (Glorot-uniform kernels, uniform=True over fan_avg) and zero biases.

# The label bounds: the point maze's label_states_from_paths defaults (min_reward 0, max_reward
# 1, at least n_traj = 2 episodes of the goal), the ants' label_states defaults (0.1, 0.9).
PATHS_LOW, PATHS_HIGH, PATHS_MIN_EPISODES = 0.0, 1.0, 2
RATES_LOW, RATES_HIGH = 0.1, 0.9


@dataclass(frozen=True)
class GoalGANConfig:
    """The reference's defaults (``DEFAULT_GAN_CONFIGS`` in ``gan.py`` and the experiments'
    variants in ``curriculum/experiments/goals/goal_ant/ant_gan.py``)."""

    noise_dim: int = 4
    generator_hidden: tuple[int, ...] = (256, 256)
    discriminator_hidden: tuple[int, ...] = (128, 128)
    discriminator_leak: float = 0.1
    """LeakyReLU slope of the discriminator's hidden layers (``max(0.1 x, x)``)"""
    learning_rate: float = 1e-3
    rmsprop_decay: float = 0.9
    rmsprop_eps: float = 1e-10
    """TF1 RMSPropOptimizer's defaults: decay 0.9, epsilon 1e-10 inside the square root"""
    rmsprop_initial_scale: float = 1.0
    """TF1 starts RMSProp's mean square at ones (``init_ops.ones_initializer``), not zeros"""
    batch_size: int = 64
    fake_target: float = -1.0
    real_target: float = 1.0
    generator_target: float = 1.0
    """LSGAN's a, b, c as gan.py has them: D = mean((2y - 1 - D(x))^2), G = mean((D(G(z)) - 1)^2)"""
    gan_iterations: int = 250
    """per outer iteration and for pretraining; the point-maze experiment uses 300"""
    num_new_goals: int = 200
    num_old_goals: int = 100
    goal_noise: float = 0.5
    """std of the Gaussian added to generated goals, in the box's units (free Ant: 0.3)"""
    buffer_distance: float = 0.3
    buffer_capacity: int = 20_000


@struct.dataclass
class GoalBox:
    """The box goals are proposed in (the reference's goal_center +- goal_range)."""

    low: jax.Array
    """(goal_dim,)"""
    high: jax.Array
    """(goal_dim,)"""

    @property
    def centre(self) -> jax.Array:
        return (self.low + self.high) / 2

    @property
    def width(self) -> jax.Array:
        return self.high - self.low


def normalise(box: GoalBox, goals: jax.Array) -> jax.Array:
    """Goals (..., d) in the GAN's coordinates: the box becomes [-0.5, 0.5]^d (StateGAN.train)."""
    return (goals - box.centre) / box.width


def to_box_units(box: GoalBox, normalised: jax.Array) -> jax.Array:
    """The inverse of ``normalise``: tanh's [-1, 1] spans the box's centre +- its full width."""
    return box.centre + normalised * box.width


class Generator(MLP):
    """noise (..., noise_dim) -> normalised goals (..., goal_dim) in (-1, 1): the MLP with ReLU
    hidden layers, then tanh."""

    def __call__(self, noise: jax.Array) -> jax.Array:
        return jnp.tanh(super().__call__(noise))


class Discriminator(MLP):
    """normalised goals (..., goal_dim) -> scores (...,): near 1 for good goals, -1 otherwise
    (the MLP with LeakyReLU hidden layers and one output)."""

    def __call__(self, goals: jax.Array) -> jax.Array:
        return super().__call__(goals)[..., 0]


@struct.dataclass
class GoalGANState:
    generator_params: Any
    discriminator_params: Any
    generator_opt_state: Any
    discriminator_opt_state: Any
    buffer: GoalBuffer
    box: GoalBox
    config: GoalGANConfig = struct.field(pytree_node=False)


def networks(config: GoalGANConfig, goal_dim: int) -> tuple[Generator, Discriminator]:
    """The config's generator and discriminator for goals of goal_dim coordinates."""
    leaky = functools.partial(nn.leaky_relu, negative_slope=config.discriminator_leak)
    return (Generator(config.generator_hidden, nn.relu, goal_dim),
            Discriminator(config.discriminator_hidden, leaky, 1))


def rmsprop(config: GoalGANConfig) -> optax.GradientTransformation:
    """TF1's RMSPropOptimizer in optax: ms = decay ms + (1 - decay) g^2 from ms = 1, step
    -lr g / sqrt(ms + eps), no momentum, not centred."""
    return optax.rmsprop(config.learning_rate, decay=config.rmsprop_decay, eps=config.rmsprop_eps,
                         initial_scale=config.rmsprop_initial_scale, eps_in_sqrt=True,
                         centered=False, momentum=None)


def init(key: jax.Array, config: GoalGANConfig, goal_low: jax.Array,
         goal_high: jax.Array) -> GoalGANState:
    """Fresh networks, optimisers and an empty buffer for goals in the box [goal_low, goal_high]
    (each (goal_dim,))."""
    box = GoalBox(low=jnp.asarray(goal_low, jnp.float32), high=jnp.asarray(goal_high, jnp.float32))
    goal_dim = box.low.shape[0]
    generator, discriminator = networks(config, goal_dim)
    generator_key, discriminator_key = jax.random.split(key)
    generator_params = generator.init(generator_key, jnp.zeros((1, config.noise_dim)))
    discriminator_params = discriminator.init(discriminator_key, jnp.zeros((1, goal_dim)))
    optimiser = rmsprop(config)
    return GoalGANState(
        generator_params=generator_params,
        discriminator_params=discriminator_params,
        generator_opt_state=optimiser.init(generator_params),
        discriminator_opt_state=optimiser.init(discriminator_params),
        buffer=buffer_init(config.buffer_capacity, goal_dim),
        box=box,
        config=config,
    )


def lsgan_discriminator_loss(config, real_scores: jax.Array, labels: jax.Array,
                             real_weights: jax.Array, fake_scores: jax.Array,
                             fake_weights: jax.Array | None = None) -> jax.Array:
    """Mean squared distance to LSGAN's targets over the real goals that count (real_weights
    (B,) bool) and the generated ones that count (fake_weights (F,) bool, default all): real
    goals aim at a + (b - a) y (labels (B,) in [0, 1]), generated ones at a. ``config`` holds
    a, b as ``fake_target``, ``real_target``."""
    targets = config.fake_target + (config.real_target - config.fake_target) * labels
    if fake_weights is None:
        fake_weights = jnp.ones(fake_scores.shape, bool)
    # where, not a product: an unused slot's score may be NaN.
    real_errors = jnp.where(real_weights, (targets - real_scores) ** 2, 0.0)
    fake_errors = jnp.where(fake_weights, (config.fake_target - fake_scores) ** 2, 0.0)
    return ((real_errors.sum() + fake_errors.sum())
            / jnp.maximum(real_weights.sum() + fake_weights.sum(), 1))


def lsgan_generator_loss(config, fake_scores: jax.Array,
                         weights: jax.Array | None = None) -> jax.Array:
    """mean((D(G(z)) - c)^2) over the generated goals' scores (B,) that count (weights (B,)
    bool, default all); c is ``config.generator_target``."""
    errors = (fake_scores - config.generator_target) ** 2
    if weights is None:
        return jnp.mean(errors)
    return jnp.where(weights, errors, 0.0).sum() / jnp.maximum(weights.sum(), 1)


def feed_indices(iteration: jax.Array, num_rows: jax.Array,
                 batch_size: int) -> tuple[jax.Array, jax.Array]:
    """The rows of a GAN iteration's real batch: (rows (B,), used (B,) bool).

    The reference (``batch_feed_array`` in gan.py) does not sample: it walks the data in order,
    64 rows at a time, wrapping round the end, from row 0 at each call of train. With no more
    rows than a batch it feeds all of them, each once, and the batch is that much shorter.
    """
    slots = jnp.arange(batch_size)
    short = num_rows <= batch_size
    rows = jnp.where(short, slots, iteration * batch_size + slots) % jnp.maximum(num_rows, 1)
    return rows, jnp.where(short, slots < num_rows, True)


def _safe_mean(total: jax.Array, count: jax.Array) -> jax.Array:
    """total / count, NaN where nothing was counted (the project's mark of 'not measured')."""
    return jnp.where(count > 0, total / jnp.maximum(count, 1), jnp.nan)


def train_gan(key: jax.Array, state: GoalGANState, goals: jax.Array, labels: jax.Array,
              valid: jax.Array, iterations: int) -> tuple[GoalGANState, dict]:
    """``iterations`` GAN iterations (FCGAN.train) on labelled goals (N, d) in box units.

    labels (N,) bool or float in [0, 1]; valid (N,) bool marks the goals that enter (the others
    are ignored, as the reference never sees them). The valid goals are fed in the order given
    (see ``feed_indices``). Each iteration: one discriminator step on that batch plus
    ``batch_size`` generated goals, then one generator step on the same noise against the
    updated discriminator. metrics: the mean over iterations of both losses (each taken before
    its own step, as the reference reports them), and the mean discriminator score on the good,
    bad and generated goals it was trained on (NaN where there were none).
    """
    config = state.config
    generator, discriminator = networks(config, state.box.low.shape[0])
    optimiser = rmsprop(config)
    # Valid goals first, in their given order: the reference's X holds only these.
    order = jnp.argsort(~valid, stable=True)
    real_goals = normalise(state.box, goals)[order]
    real_labels = labels.astype(jnp.float32)[order]
    num_valid = valid.sum()

    def iteration(carry, inputs):
        generator_params, discriminator_params, generator_opt, discriminator_opt = carry
        index, noise_key = inputs
        rows, used = feed_indices(index, num_valid, config.batch_size)
        batch_goals, batch_labels = real_goals[rows], real_labels[rows]
        noise = jax.random.normal(noise_key, (config.batch_size, config.noise_dim))
        fake_goals = generator.apply(generator_params, noise)

        def discriminator_objective(params):
            real_scores = discriminator.apply(params, batch_goals)
            fake_scores = discriminator.apply(params, fake_goals)
            loss = lsgan_discriminator_loss(config, real_scores, batch_labels, used, fake_scores)
            return loss, (real_scores, fake_scores)

        (d_loss, (real_scores, fake_scores)), d_grads = jax.value_and_grad(
            discriminator_objective, has_aux=True)(discriminator_params)
        updates, discriminator_opt = optimiser.update(d_grads, discriminator_opt,
                                                      discriminator_params)
        discriminator_params = optax.apply_updates(discriminator_params, updates)

        def generator_objective(params):
            scores = discriminator.apply(discriminator_params, generator.apply(params, noise))
            return lsgan_generator_loss(config, scores)

        g_loss, g_grads = jax.value_and_grad(generator_objective)(generator_params)
        updates, generator_opt = optimiser.update(g_grads, generator_opt, generator_params)
        generator_params = optax.apply_updates(generator_params, updates)

        good = used & (batch_labels > 0.5)
        bad = used & ~(batch_labels > 0.5)
        sums = {
            "discriminator_loss": d_loss,
            "generator_loss": g_loss,
            "good_score": jnp.where(good, real_scores, 0.0).sum(),
            "good_count": good.sum(),
            "bad_score": jnp.where(bad, real_scores, 0.0).sum(),
            "bad_count": bad.sum(),
            "generated_score": fake_scores.mean(),
        }
        return (generator_params, discriminator_params, generator_opt, discriminator_opt), sums

    carry = (state.generator_params, state.discriminator_params, state.generator_opt_state,
             state.discriminator_opt_state)
    inputs = (jnp.arange(iterations), jax.random.split(key, iterations))
    carry, sums = jax.lax.scan(iteration, carry, inputs)
    generator_params, discriminator_params, generator_opt, discriminator_opt = carry
    state = state.replace(generator_params=generator_params,
                          discriminator_params=discriminator_params,
                          generator_opt_state=generator_opt,
                          discriminator_opt_state=discriminator_opt)
    metrics = {
        "discriminator_loss": sums["discriminator_loss"].mean(),
        "generator_loss": sums["generator_loss"].mean(),
        "score_good": _safe_mean(sums["good_score"].sum(), sums["good_count"].sum()),
        "score_bad": _safe_mean(sums["bad_score"].sum(), sums["bad_count"].sum()),
        "score_generated": sums["generated_score"].mean(),
        "labelled_goals": num_valid,
    }
    return state, metrics


def pretrain(key: jax.Array, state: GoalGANState, visited: jax.Array,
             iterations: int) -> tuple[GoalGANState, dict]:
    """StateGAN.pretrain: train on states the initial policy visited (N, d), all labelled good.

    The reference passes them in the order visited (its trajectories, ``generate_initial_goals``),
    so each batch of 64 is a stretch of one or two episodes; pass them shuffled to feed it i.i.d.
    """
    every = jnp.ones(visited.shape[0], bool)
    return train_gan(key, state, visited, every, every, iterations)


def generate(state: GoalGANState, noise: jax.Array) -> jax.Array:
    """The generator's goals for noise (n, noise_dim), in box units and not clipped: (n, d)."""
    generator, _ = networks(state.config, state.box.low.shape[0])
    return to_box_units(state.box, generator.apply(state.generator_params, noise))


def sample_goals(key: jax.Array, state: GoalGANState) -> tuple[jax.Array, jax.Array, jax.Array]:
    """One outer iteration's goals: (goals (n_new + n_old, d), from_buffer (n,), valid (n,)).

    The first ``num_new_goals`` come from the generator with Gaussian noise of std
    ``goal_noise`` and are clipped to the box (StateGAN.sample_states_with_noise); the last
    ``num_old_goals`` are drawn from the buffer without replacement (StateCollection.sample), not
    clipped. Buffer slots the buffer could not fill are not valid (the reference proposes fewer
    goals); they hold copies of generated goals so that a caller ignoring ``valid`` still gets
    goals in the box.
    """
    config = state.config
    noise_key, jitter_key, buffer_key = jax.random.split(key, 3)
    noise = jax.random.normal(noise_key, (config.num_new_goals, config.noise_dim))
    new_goals = generate(state, noise)
    new_goals = new_goals + config.goal_noise * jax.random.normal(jitter_key, new_goals.shape)
    new_goals = jnp.clip(new_goals, state.box.low, state.box.high)
    old_goals, old_valid = buffer_sample(buffer_key, state.buffer, config.num_old_goals)
    stand_ins = new_goals[jnp.arange(config.num_old_goals) % config.num_new_goals]
    old_goals = jnp.where(old_valid[:, None], old_goals, stand_ins)
    goals = jnp.concatenate([new_goals, old_goals])
    from_buffer = jnp.arange(goals.shape[0]) >= config.num_new_goals
    valid = jnp.concatenate([jnp.ones(config.num_new_goals, bool), old_valid])
    return goals, from_buffer, valid


def add_to_buffer(state: GoalGANState, goals: jax.Array, keep: jax.Array) -> GoalGANState:
    """``buffer_add`` with the config's distance: goals (N, d) where keep (N,) holds."""
    buffer = buffer_add(state.buffer, goals, keep, state.config.buffer_distance)
    return state.replace(buffer=buffer)


def success_rates(goal_index: jax.Array, success: jax.Array,
                  num_goals: int) -> tuple[jax.Array, jax.Array]:
    """Per goal, over episodes (E,) that had goal ``goal_index`` (out-of-range indices such as -1
    are ignored): (mean success (num_goals,), episode count (num_goals,)); rate 0 where unseen."""
    counts = jax.ops.segment_sum(jnp.ones_like(goal_index), goal_index, num_goals)
    totals = jax.ops.segment_sum(success.astype(jnp.float32), goal_index, num_goals)
    return totals / jnp.maximum(counts, 1), counts


def labels_from_paths(goal_index: jax.Array, success: jax.Array, num_goals: int,
                      low: float = PATHS_LOW, high: float = PATHS_HIGH,
                      min_episodes: int = PATHS_MIN_EPISODES) -> tuple[jax.Array, jax.Array]:
    """The point maze's rule (label_states_from_paths over the training episodes): (labels
    (num_goals,) bool, valid (num_goals,) bool).

    A goal with fewer than ``min_episodes`` episodes is not valid: the reference leaves it out of
    the GAN's training set (and so out of the buffer), it is not labelled bad. A valid goal is
    good when low < its success rate < high, strictly.
    """
    rates, counts = success_rates(goal_index, success, num_goals)
    return labels_from_counts(rates, counts, low, high, min_episodes)


def labels_from_counts(rates: jax.Array, counts: jax.Array, low: float = PATHS_LOW,
                       high: float = PATHS_HIGH, min_episodes: int = PATHS_MIN_EPISODES
                       ) -> tuple[jax.Array, jax.Array]:
    """``labels_from_paths`` from each goal's success rate and episode count (N,) each."""
    valid = counts >= min_episodes
    return valid & (rates > low) & (rates < high), valid


def labels_from_rates(success_rate: jax.Array, low: float = RATES_LOW, high: float = RATES_HIGH,
                      valid: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
    """The ants' rule (label_states over extra rollouts): good when low < rate < high, strictly.
    success_rate (N,); valid (N,) passes through (all goals when None)."""
    valid = jnp.ones(success_rate.shape, bool) if valid is None else valid
    return valid & zpd.strictly_inside(success_rate, low, high), valid


def labelled_share(labels: jax.Array, valid: jax.Array) -> jax.Array:
    """The share of valid goals labelled good (NaN when none is valid)."""
    return _safe_mean((labels & valid).sum(), valid.sum())


# The teacher interface (``zone.teachers.base``), for ``zone.curricula.goal_lists``.

@struct.dataclass
class GoalProposal:
    """One outer iteration's goals (N, d), whether each came from the buffer and is valid (N,)."""

    goals: jax.Array
    from_buffer: jax.Array
    valid: jax.Array


@struct.dataclass
class GoalLabels:
    """What the curriculum tells the teacher about its goals: labels and valid (N,) bool (the
    goals the GAN trains on, and which of them are good), and ``visited`` (M, d): on-policy
    states for the buffer (the point maze's and maze Ant's ``add_on_policy``), or None."""

    labels: jax.Array
    valid: jax.Array
    visited: Any = None


class GoalGAN:
    """Goal GAN as a teacher over goals in the box [goal_low, goal_high].

    ``propose`` samples ``num_new_goals`` from the generator (with noise, clipped) and
    ``num_old_goals`` from the buffer; ``update`` trains the GAN for ``gan_iterations`` on the
    labelled goals and adds the good ones (and any visited states) to the buffer. It is not
    trained on a reward, so GRAD does not apply to it.
    """

    def __init__(self, config: GoalGANConfig, goal_low, goal_high):
        self.config = config
        self.goal_low, self.goal_high = tuple(goal_low), tuple(goal_high)
        self.num_goals = config.num_new_goals + config.num_old_goals

    def init(self, key: jax.Array) -> GoalGANState:
        return init(key, self.config, jnp.asarray(self.goal_low), jnp.asarray(self.goal_high))

    def pretrain(self, key: jax.Array, state: GoalGANState, visited: jax.Array):
        return pretrain(key, state, visited, self.config.gan_iterations)

    def propose(self, key: jax.Array, state: GoalGANState, n: int | None = None):
        """(goals (N, d), GoalProposal); N is the config's new plus old goals."""
        if n is not None and n != self.num_goals:
            raise ValueError(f"Goal GAN proposes {self.num_goals} goals, not {n}")
        goals, from_buffer, valid = sample_goals(key, state)
        return goals, GoalProposal(goals=goals, from_buffer=from_buffer, valid=valid)

    def update(self, key: jax.Array, state: GoalGANState, proposal: GoalProposal,
               scores: GoalLabels) -> tuple[GoalGANState, dict]:
        state, metrics = train_gan(key, state, proposal.goals, scores.labels, scores.valid,
                                   self.config.gan_iterations)
        state = add_to_buffer(state, proposal.goals, scores.labels & scores.valid)
        if scores.visited is not None:
            state = add_to_buffer(state, scores.visited,
                                  jnp.ones(scores.visited.shape[0], jnp.bool_))
        metrics = dict(metrics, labelled_share=labelled_share(scores.labels, scores.valid),
                       buffer_size=state.buffer.count.astype(jnp.float32))
        return state, metrics
