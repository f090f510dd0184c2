"""Multilayer perceptrons in flax, and the Gaussian MLP policy of rllab's continuous students.

``MLP`` is the plain network (the Gaussian policy's mean and critic; other modules, e.g. a GAN,
may reuse it). ``GaussianMLPPolicy`` is rllab's ``GaussianMLPPolicy`` (rllab-curriculum's
``rllab/policies/gaussian_mlp_policy.py``) with the project's policy interface:

    obs (..., obs_dim) -> mean MLP -> mean (..., action_dim)
    log_std: one state-independent vector (action_dim,), floored at log(min_std)
    -> distrax.MultivariateNormalDiag(mean, exp(log_std))

Initialisation as rllab's: every layer Glorot-uniform with zero biases (``rllab/core/network.py``,
class ``MLP``: ``hidden_W_init=LI.GlorotUniform()``, ``hidden_b_init=LI.Constant(0.)``), the
mean's output layer Glorot-uniform times ``output_gain`` (``GaussianMLPPolicy.__init__``:
``output_W_init=LI.GlorotUniform(gain=output_gain)``, 1 in every Goal GAN experiment), and the
log-std at log(init_std) (its ``ParamLayer`` with ``Constant(np.log(init_std))``).
"""

from __future__ import annotations

import math
from typing import Callable, Optional

import distrax
import flax.linen as nn
import jax
import jax.numpy as jnp

# rllab's GaussianMLPPolicy defaults (gaussian_mlp_policy.py): std floored at 1e-6, output gain 1.
MIN_STD = 1e-6
OUTPUT_GAIN = 1.0
# The Goal GAN students' network (maze_gan_algo.py, ant_gan_algo.py: hidden_sizes=(64, 64),
# tanh is rllab's default hidden nonlinearity, policy_init_std 1).
HIDDEN_SIZES = (64, 64)
INIT_STD = 1.0


def glorot_uniform(gain: float = 1.0) -> Callable:
    """Lasagne's ``GlorotUniform(gain)``: U(+-gain * sqrt(6 / (fan_in + fan_out))), variance
    scaling with scale gain^2 over the fan average (flax's ``xavier_uniform`` at gain 1)."""
    return nn.initializers.variance_scaling(gain ** 2, "fan_avg", "uniform")


GLOROT_UNIFORM = glorot_uniform()


class MLP(nn.Module):
    """x (..., in_features) -> (..., out_features): dense layers of sizes ``hidden`` with
    ``activation`` after each, then a linear output layer. Any leading axes pass through.

    Layers are named ``hidden_0``, ``hidden_1``, ... and ``output`` (rllab's names). Biases start
    at zero; kernels Glorot-uniform unless ``kernel_init`` / ``output_kernel_init`` say otherwise.
    """

    hidden: tuple[int, ...]
    activation: Callable
    out_features: int
    kernel_init: Callable = GLOROT_UNIFORM
    output_kernel_init: Callable = GLOROT_UNIFORM
    bias_init: Callable = nn.initializers.zeros

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for index, size in enumerate(self.hidden):
            x = nn.Dense(size, kernel_init=self.kernel_init, bias_init=self.bias_init,
                         name=f"hidden_{index}")(x)
            x = self.activation(x)
        return nn.Dense(self.out_features, kernel_init=self.output_kernel_init,
                        bias_init=self.bias_init, name="output")(x)


class GaussianMLPPolicy(nn.Module):
    """rllab's Gaussian MLP policy, with an optional critic for learners that want one (PPO).

    Call: ``(obs, resets=None, carry=None) -> (distribution, values, carry)``.

    - ``obs``: (T, B, obs_dim) or any leading axes ``L``; cast to float32.
    - ``distribution``: ``distrax.MultivariateNormalDiag`` with batch shape ``L`` and event
      (action_dim,).
    - ``values``: shape ``L``; the critic MLP's output when ``critic`` is True, else zeros:
      TRPO's baseline is fitted outside the network (``zone.learners.baselines``).
    - ``resets`` is ignored and ``carry`` returned unchanged: an MLP has no recurrent state (callers
      give ``()``, or None as the PPO update does); they are there so that recurrent and
      feed-forward policies share one interface.

    With ``learn_std`` False the log-std is a constant of the module, not a parameter: it is then
    outside the parameter pytree, so no learner can move it and TRPO's flat parameter vector (its
    conjugate gradient, its Fisher products) leaves it out, as rllab's ``get_params(trainable=True)``
    leaves out its non-trainable ``ParamLayer``. With ``learn_std`` True it is the parameter
    ``log_std`` (action_dim,).
    """

    action_dim: int
    hidden: tuple[int, ...] = HIDDEN_SIZES
    activation: Callable = nn.tanh
    init_std: float = INIT_STD
    learn_std: bool = True
    min_std: float = MIN_STD
    output_gain: float = OUTPUT_GAIN
    critic: bool = False
    critic_hidden: tuple[int, ...] = HIDDEN_SIZES

    @nn.compact
    def __call__(self, obs: jax.Array, resets: Optional[jax.Array] = None, carry=None):
        obs = jnp.asarray(obs, jnp.float32)
        mean = MLP(self.hidden, self.activation, self.action_dim,
                   output_kernel_init=glorot_uniform(self.output_gain), name="mean")(obs)
        initial_log_std = math.log(self.init_std)
        if self.learn_std:
            log_std = self.param("log_std", nn.initializers.constant(initial_log_std),
                                 (self.action_dim,))
        else:
            log_std = jnp.full((self.action_dim,), initial_log_std, jnp.float32)
        # rllab floors the log-std (not the std) at log(min_std), in the graph, so the floor
        # also holds for the learned parameter.
        log_std = jnp.maximum(log_std, math.log(self.min_std))
        scale = jnp.broadcast_to(jnp.exp(log_std), mean.shape)
        distribution = distrax.MultivariateNormalDiag(loc=mean, scale_diag=scale)
        if self.critic:
            values = MLP(self.critic_hidden, self.activation, 1, name="critic")(obs)[..., 0]
        else:
            values = jnp.zeros(obs.shape[:-1], jnp.float32)
        return distribution, values, carry

    def initial_carry(self, batch: int) -> tuple:
        """No recurrent state: the empty tuple, whatever ``batch``."""
        return ()
