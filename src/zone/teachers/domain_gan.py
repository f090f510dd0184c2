"""Goal GAN as CuSP (Du et al. 2022, yuqingd/cusp) runs it on its goal domains: the paper's Goal
GAN on the MuJoCo domains (its Figure 4 d-g), whose GAN and goal list differ from
rllab-curriculum's (``zone.teachers.goalgan``).

The reference's pieces (paths in yuqingd/cusp):

- ``agents/gan.py`` (``StateGAN``, ``FCGAN``): an LSGAN, generator noise (4, standard normal) ->
  256 -> 256 ReLU -> tanh, discriminator 128 -> 128 LeakyReLU (PyTorch's slope 0.01) -> 1; every
  Linear Xavier-uniform with biases 0.01 (``init_weights``); PyTorch's RMSprop at lr 1e-3 (decay
  0.99, eps 1e-8 outside the square root, mean square from 0) for both. Goals are normalised by
  the box's half width, ``(g - mid) / half``, so tanh's range is the box exactly. Training is
  full batch: each iteration one discriminator step on all the labelled goals plus as many
  generated ones (label 0), then one generator step on the same noise; the losses are
  ``zone.teachers.goalgan``'s LSGAN ones (targets 2y - 1, generator target 1).
- ``sample_states_with_noise``: generated goals plus N(0, 0.5^2) noise in goal units, clipped to
  the box.
- ``agents/goal_generator_trainer.py`` (``generate_goal``, ``goal_algo=goalgan``): the first
  proposal is 500 generated goals; every later one 200 generated and 100 drawn with replacement
  from the last 500 proposed (a FIFO of every proposed goal, ``goal_buffer_size: 500``: no label
  filter, no distance rule), and the proposal enters the FIFO at its front.
- ``update_gan``: label 1 where a goal's mean success over its evaluations lies strictly inside
  (0.1, 0.9), 250 iterations on the goals that were evaluated.

Every function is pure over ``DomainGANState``; shapes are fixed (the proposal has
``first_goals`` slots, of which a later one fills ``new_goals + old_goals``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from zone.nets.mlp import GLOROT_UNIFORM
from zone.teachers.goalgan import (Discriminator, Generator, lsgan_discriminator_loss,
                                   lsgan_generator_loss)


@dataclass(frozen=True)
class DomainGANConfig:
    """CuSP's Goal GAN (defaults the reference's; see the module's docstring)."""

    noise_dim: int = 4
    generator_hidden: tuple[int, ...] = (256, 256)
    discriminator_hidden: tuple[int, ...] = (128, 128)
    discriminator_leak: float = 0.01
    """PyTorch's LeakyReLU default slope"""
    bias_init: float = 0.01
    learning_rate: float = 1e-3
    rmsprop_decay: float = 0.99
    rmsprop_eps: float = 1e-8
    """PyTorch's RMSprop: eps added to the root of the mean square, which starts at 0"""
    fake_target: float = -1.0
    real_target: float = 1.0
    generator_target: float = 1.0
    gan_iterations: int = 250
    """per retraining and for pretraining"""
    goal_noise: float = 0.5
    """std of the Gaussian added to generated goals, in goal units"""
    first_goals: int = 500
    new_goals: int = 200
    old_goals: int = 100
    fifo_size: int = 500
    """the last proposed goals the old ones are drawn from (goal_buffer_size)"""


@struct.dataclass
class DomainGANState:
    """The networks, their optimisers, the FIFO of past proposals (fifo_size, d) with its
    filled count, and the box."""

    generator_params: dict
    discriminator_params: dict
    generator_opt_state: optax.OptState
    discriminator_opt_state: optax.OptState
    fifo: jax.Array
    fifo_count: jax.Array
    low: jax.Array
    high: jax.Array


class DomainGAN:
    """The GAN of ``DomainGANConfig`` over goals in [goal_low, goal_high]."""

    def __init__(self, config: DomainGANConfig, goal_low, goal_high):
        self.config = config
        self.goal_low, self.goal_high = tuple(goal_low), tuple(goal_high)
        self.goal_dim = len(goal_low)
        bias = nn.initializers.constant(config.bias_init)
        leaky = functools.partial(nn.leaky_relu, negative_slope=config.discriminator_leak)
        self.generator = Generator(config.generator_hidden, nn.relu, self.goal_dim,
                                   kernel_init=GLOROT_UNIFORM, bias_init=bias)
        self.discriminator = Discriminator(config.discriminator_hidden, leaky, 1,
                                           kernel_init=GLOROT_UNIFORM, bias_init=bias)
        self.optimiser = optax.rmsprop(config.learning_rate, decay=config.rmsprop_decay,
                                       eps=config.rmsprop_eps, initial_scale=0.0,
                                       eps_in_sqrt=False, centered=False, momentum=None)

    def init(self, key: jax.Array) -> DomainGANState:
        generator_key, discriminator_key = jax.random.split(key)
        generator_params = self.generator.init(generator_key,
                                               jnp.zeros((1, self.config.noise_dim)))
        discriminator_params = self.discriminator.init(discriminator_key,
                                                       jnp.zeros((1, self.goal_dim)))
        return DomainGANState(
            generator_params=generator_params, discriminator_params=discriminator_params,
            generator_opt_state=self.optimiser.init(generator_params),
            discriminator_opt_state=self.optimiser.init(discriminator_params),
            fifo=jnp.zeros((self.config.fifo_size, self.goal_dim)),
            fifo_count=jnp.zeros((), jnp.int32),
            low=jnp.asarray(self.goal_low, jnp.float32),
            high=jnp.asarray(self.goal_high, jnp.float32))

    # -- the box ------------------------------------------------------------------------------

    @staticmethod
    def normalise(state: DomainGANState, goals: jax.Array) -> jax.Array:
        """Goals (..., d) in the GAN's coordinates: the box becomes [-1, 1]^d."""
        half, mid = (state.high - state.low) / 2, (state.high + state.low) / 2
        return (goals - mid) / half

    @staticmethod
    def to_goals(state: DomainGANState, normalised: jax.Array) -> jax.Array:
        half, mid = (state.high - state.low) / 2, (state.high + state.low) / 2
        return normalised * half + mid

    # -- training -----------------------------------------------------------------------------

    def train(self, key: jax.Array, state: DomainGANState, goals: jax.Array, labels: jax.Array,
              valid: jax.Array) -> tuple[DomainGANState, dict]:
        """``gan_iterations`` full-batch iterations on the valid (N,) goals (N, d) with their
        labels (N,): per iteration as many generated goals as valid ones."""
        config = self.config
        real = self.normalise(state, goals)
        targets = labels.astype(jnp.float32)
        count = valid.sum()
        generated_used = jnp.arange(goals.shape[0]) < count

        def iteration(carry, noise_key):
            g_params, d_params, g_opt, d_opt = carry
            noise = jax.random.normal(noise_key, (goals.shape[0], config.noise_dim))
            fake = self.generator.apply(g_params, noise)

            def d_objective(params):
                return lsgan_discriminator_loss(
                    config, self.discriminator.apply(params, real), targets, valid,
                    self.discriminator.apply(params, fake), generated_used)

            d_loss, d_grads = jax.value_and_grad(d_objective)(d_params)
            updates, d_opt = self.optimiser.update(d_grads, d_opt, d_params)
            d_params = optax.apply_updates(d_params, updates)

            def g_objective(params):
                scores = self.discriminator.apply(d_params, self.generator.apply(params, noise))
                return lsgan_generator_loss(config, scores, generated_used)

            g_loss, g_grads = jax.value_and_grad(g_objective)(g_params)
            updates, g_opt = self.optimiser.update(g_grads, g_opt, g_params)
            g_params = optax.apply_updates(g_params, updates)
            return (g_params, d_params, g_opt, d_opt), (d_loss, g_loss)

        carry = (state.generator_params, state.discriminator_params, state.generator_opt_state,
                 state.discriminator_opt_state)
        (g_params, d_params, g_opt, d_opt), (d_losses, g_losses) = jax.lax.scan(
            iteration, carry, jax.random.split(key, config.gan_iterations))
        state = state.replace(generator_params=g_params, discriminator_params=d_params,
                              generator_opt_state=g_opt, discriminator_opt_state=d_opt)
        trained = count > 0
        metrics = {"discriminator_loss": jnp.where(trained, d_losses.mean(), jnp.nan),
                   "generator_loss": jnp.where(trained, g_losses.mean(), jnp.nan),
                   "labelled_goals": count.astype(jnp.float32),
                   "good_share": jnp.where(trained, (valid & (labels > 0.5)).sum()
                                           / jnp.maximum(count, 1), jnp.nan)}
        return state, metrics

    def pretrain(self, key: jax.Array, state: DomainGANState, visited: jax.Array):
        """StateGAN.pretrain: the visited states (N, d), all labelled 1."""
        every = jnp.ones(visited.shape[0], bool)
        return self.train(key, state, visited, every, every)

    # -- proposals ----------------------------------------------------------------------------

    def generated(self, key: jax.Array, state: DomainGANState, n: int) -> jax.Array:
        """n generated goals (n, d) with the Gaussian noise, clipped to the box."""
        noise_key, jitter_key = jax.random.split(key)
        noise = jax.random.normal(noise_key, (n, self.config.noise_dim))
        goals = self.to_goals(state, self.generator.apply(state.generator_params, noise))
        goals = goals + self.config.goal_noise * jax.random.normal(jitter_key, goals.shape)
        return jnp.clip(goals, state.low, state.high)

    def propose(self, key: jax.Array, state: DomainGANState, first: bool
                ) -> tuple[DomainGANState, jax.Array, jax.Array]:
        """A proposal: (state with the proposal in its FIFO, goals (first_goals, d), valid
        (first_goals,)). The first (``first`` a traced bool) is ``first_goals`` generated goals,
        a later one ``new_goals`` generated then ``old_goals`` drawn with replacement from the
        FIFO's filled slots, the rest of the slots not valid."""
        config = self.config
        size = config.first_goals
        generate_key, old_key = jax.random.split(key)
        fresh = self.generated(generate_key, state, size)
        picks = jax.random.randint(old_key, (config.old_goals,), 0,
                                   jnp.maximum(state.fifo_count, 1))
        later = jnp.concatenate([fresh[:config.new_goals], state.fifo[picks],
                                 fresh[config.new_goals + config.old_goals:]])
        goals = jnp.where(first, fresh, later)
        count = jnp.where(first, size, config.new_goals + config.old_goals)
        valid = jnp.arange(size) < count
        # The FIFO: the proposal at the front, the older goals shifted back by its length.
        slot = jnp.arange(config.fifo_size)
        fifo = jnp.where((slot < count)[:, None], goals[jnp.minimum(slot, size - 1)],
                         state.fifo[jnp.maximum(slot - count, 0)])
        fifo_count = jnp.minimum(state.fifo_count + count, config.fifo_size)
        return state.replace(fifo=fifo, fifo_count=fifo_count), goals, valid
