"""The networks of PAIRED (ucl-dark/paired), in flax: the student and the teacher.

Both are an encoder, an LSTM core and two heads:

    student: view (5, 5, 3) -> conv 3x3, 16 filters, valid -> ReLU -> flatten (144)
             direction one-hot (4) -> linear 5
    teacher: grid (15, 15, 3) -> conv 3x3, 128 filters, valid -> ReLU -> flatten (21,632)
             step one-hot (num_steps + 1) -> linear 10;  noise (50)
    both:    concat -> LSTM 256 -> actor: linear 32 -> tanh -> linear (7 actions | 169 cells)
                                          -> a categorical distribution (distrax)
                                -> critic: linear 32 -> tanh -> linear 1

What the networks see and how they start are the reference's: the grid encoding is divided by
``OBSERVATION_SCALE`` (10) before the convolution, and every layer is initialised as
ucl-dark/paired initialises it (``models/common.py``, ``models/distributions.py``): the
convolution Glorot-uniform, the LSTM's weights orthogonal with zero biases, the heads' hidden
layers orthogonal with gain sqrt(2), the policy output orthogonal with gain 0.01 (a near-uniform
first policy), the value output orthogonal with gain 1, and the direction and step embeddings
PyTorch's default for a linear layer (weights and biases uniform in +-1/sqrt(fan_in)).
The student's ``init = "jaxued"`` starts it as JaxUED's maze scripts do instead
(``examples/maze_dr.py``'s ``ActorCritic``): the convolution and the LSTM's input weights
flax's default (LeCun-normal), its recurrent weights orthogonal gate by gate, the direction
embedding orthogonal with gain sqrt(2) and a zero bias, the heads' hidden layers orthogonal with
gain 2; ``head_activation = "relu"`` is that network's activation between the heads' layers.

The networks run over whole sequences ``(T, B, ...)``: everything but the LSTM's recurrence
(the convolution, the LSTM's input projection, the heads) is one batched product over all
``T * B`` steps, and only ``h @ W_hh`` stays sequential (``zone.nets.lstm``). A rollout calls them
with ``T = 1``; the PPO update replays the whole rollout in one call. For the teacher this
matters most: its input projection (21,692 x 1,024) is nearly all of its 22M weights.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Literal, Optional

import distrax
import jax
import jax.numpy as jnp
import flax.linen as nn
import numpy as np

from zone.envs.maze.editor import EditorObservation
from zone.envs.maze.env import NUM_ACTIONS, NUM_DIRECTIONS, Observation
from zone.nets.lstm import LSTMCarry, lstm_recurrence

# ucl-dark/paired (and jaxued) divide MiniGrid's integer encoding by 10 before the networks.
OBSERVATION_SCALE = 10.0
# The reference's gains: tanh hidden layers (init_tanh_), the policy output (its Categorical
# head) and the value output (init_).
HIDDEN_GAIN = 2.0 ** 0.5
POLICY_GAIN = 0.01
VALUE_GAIN = 1.0
# The reference's convolutions start Glorot-uniform with zero biases (its apply_init_).
CONV_INIT = nn.initializers.xavier_uniform()
# JaxUED's ActorCritic: its heads' hidden layers orthogonal with gain 2, its direction
# embedding with gain sqrt(2).
JAXUED_HIDDEN_GAIN = 2.0
JAXUED_EMBEDDING_GAIN = 2.0 ** 0.5
ACTIVATIONS = {"tanh": nn.tanh, "relu": nn.relu}


def orthogonal(gain: float = 1.0):
    """A 2-D kernel with orthonormal columns (or rows, whichever are fewer) times ``gain``: the
    Haar-random matrix that ``flax.linen.initializers.orthogonal`` and PyTorch's ``orthogonal_``
    draw, from the QR of a Gaussian matrix with the signs of R's diagonal taken out.

    The QR runs on the host (numpy) because XLA's CPU runtime deadlocked here when one
    compiled program held many LAPACK QRs at once: a run's jitted initialisation with the
    twelve orthogonal kernels of PAIRED's two students and teacher never returned. Under
    ``vmap`` (students initialised together) the host gets the whole stack of matrices in one
    call: a sequential ``vmap`` would wrap each call in a loop, a program that JAX's persistent
    cache refuses for its callback, so every run compiled it again.
    """
    def init(key, shape, dtype=jnp.float32):
        rows, cols = shape
        tall = (max(rows, cols), min(rows, cols))
        gaussian = jax.random.normal(key, tall, jnp.float32)
        q = jax.pure_callback(_host_orthonormal_columns, jax.ShapeDtypeStruct(tall, jnp.float32),
                              gaussian, vmap_method="expand_dims")
        return (gain * (q if rows >= cols else q.T)).astype(dtype)

    return init


def _host_orthonormal_columns(matrices: np.ndarray) -> np.ndarray:
    """(..., m, n) Gaussian matrices, m >= n -> (..., m, n) orthonormal columns: each Q of its
    QR with the signs of R's diagonal taken out."""
    q, r = np.linalg.qr(np.asarray(matrices, np.float32))
    signs = np.sign(np.diagonal(r, axis1=-2, axis2=-1))[..., None, :]
    return (q * signs).astype(np.float32)


def gatewise_orthogonal(key, shape, dtype=jnp.float32):
    """(H, 4H) recurrent weights as flax's LSTM cells start them: one orthogonal (H, H) block
    per gate, side by side."""
    size, gates = shape[0], shape[1] // shape[0]
    blocks = [orthogonal()(k, (size, size), dtype) for k in jax.random.split(key, gates)]
    return jnp.concatenate(blocks, axis=1)


def torch_default_dense(features: int, fan_in: int, name: str) -> nn.Dense:
    """A linear layer initialised as PyTorch's ``nn.Linear`` is by default: weights and biases
    uniform in +-1/sqrt(fan_in) (the reference leaves its embeddings so)."""
    bound = fan_in ** -0.5

    def bias_init(key, shape, dtype=jnp.float32):
        return jax.random.uniform(key, shape, dtype, -bound, bound)

    return nn.Dense(features, name=name, bias_init=bias_init,
                    kernel_init=nn.initializers.variance_scaling(1.0 / 3.0, "fan_in", "uniform"))


def _flat_steps(x: jax.Array) -> jax.Array:
    """(T, B, ...) -> (T * B, ...)."""
    return x.reshape((x.shape[0] * x.shape[1],) + x.shape[2:])


def scaled_image(image: jax.Array) -> jax.Array:
    """(T, B, H, W, 3) uint8 encoding -> (T * B, H, W, 3) float32, as the reference scales it."""
    return _flat_steps(image).astype(jnp.float32) / OBSERVATION_SCALE


class PatchConv(nn.Module):
    """A valid, stride-1 convolution over observations, as one matrix product over image
    patches: (N, H, W, C) -> (N, H - kh + 1, W - kw + 1, features).

    Same parameters as ``flax.linen.Conv`` (kernel (kh, kw, C, features), bias), and by default
    its initialisation (``kernel_init``; the networks below use the reference's). Written as a 2-D product because XLA's CPU convolution measured 2-3x slower here,
    forward and weight gradient (the teacher's conv over 1,664 grids: about 190 ms against
    80 ms). No gradient flows to the images: they are observations, not parameters.
    """

    features: int
    kernel_size: tuple[int, int] = (3, 3)
    kernel_init: Callable = nn.initializers.lecun_normal()

    @nn.compact
    def __call__(self, images: jax.Array) -> jax.Array:
        kh, kw = self.kernel_size
        n, h, w, c = images.shape
        out_h, out_w = h - kh + 1, w - kw + 1
        kernel = self.param("kernel", self.kernel_init, (kh, kw, c, self.features))
        bias = self.param("bias", nn.initializers.zeros, (self.features,))
        images = jax.lax.stop_gradient(images)
        patches = jnp.concatenate([images[:, i:i + out_h, j:j + out_w, :]
                                   for i in range(kh) for j in range(kw)], axis=-1)
        out = patches.reshape(-1, kh * kw * c) @ kernel.reshape(-1, self.features) + bias
        return out.reshape(n, out_h, out_w, self.features)


class RecurrentActorCritic(nn.Module):
    """The shared core: features (T*B, F) -> LSTM -> (policy, values (T, B), carry). The policy
    is a ``distrax.Categorical`` over ``num_actions`` with batch shape (T, B). ``carry`` None
    starts from the zero state."""

    num_actions: int
    lstm_size: int = 256
    head_size: int = 32
    initialisers: str = "paired"
    head_activation: str = "tanh"

    @nn.compact
    def __call__(self, features: jax.Array, resets: jax.Array, carry: Optional[LSTMCarry]):
        t, b = resets.shape
        if carry is None:
            carry = LSTMCarry.zeros(b, self.lstm_size)
        jaxued = self.initialisers == "jaxued"
        # One bias for the gates: PyTorch's two (b_ih, b_hh) start at zero and only their sum
        # acts (flax's cells: one zero bias, on the recurrent side).
        input_init = nn.initializers.lecun_normal() if jaxued else orthogonal()
        gates_in = nn.Dense(4 * self.lstm_size, name="lstm_in", kernel_init=input_init)(features)
        gates_in = gates_in.reshape(t, b, -1)
        w_hh = self.param("lstm_hh", gatewise_orthogonal if jaxued else orthogonal(),
                          (self.lstm_size, 4 * self.lstm_size))
        hidden, carry = lstm_recurrence(gates_in, w_hh, resets, carry)
        hidden = hidden.reshape(t * b, self.lstm_size)

        def dense(features, name, gain):
            return nn.Dense(features, name=name, kernel_init=orthogonal(gain))

        activation = ACTIVATIONS[self.head_activation]
        hidden_gain = JAXUED_HIDDEN_GAIN if jaxued else HIDDEN_GAIN
        actor = activation(dense(self.head_size, "actor_hidden", hidden_gain)(hidden))
        logits = dense(self.num_actions, "actor_out", POLICY_GAIN)(actor)
        critic = activation(dense(self.head_size, "critic_hidden", hidden_gain)(hidden))
        values = dense(1, "critic_out", VALUE_GAIN)(critic)
        return distrax.Categorical(logits=logits.reshape(t, b, -1)), values.reshape(t, b), carry


@dataclass(frozen=True)
class StudentConfig:
    """The student network's sizes (PAIRED's by default)."""

    conv_filters: int = 16
    direction_embedding: int = 5
    lstm_size: int = 256
    head_size: int = 32
    init: Literal["paired", "jaxued"] = "paired"
    """how the layers start: ucl-dark/paired's initialisers, or JaxUED's maze scripts'
    (flax's defaults for the convolution and the LSTM, orthogonal gain 2 hidden layers)"""
    head_activation: Literal["tanh", "relu"] = "tanh"
    """the activation between each head's two layers: ucl-dark/paired's tanh or JaxUED's ReLU"""


class StudentNet(nn.Module):
    """The student. Call: (obs, resets, carry) -> (policy, values, carry).

    Shapes: obs fields (T, B, ...); resets (T, B) bool, True where the hidden state is zeroed
    before the step (an episode starts there); carry (B, lstm_size) twice, or None for zeros.
    Returns the policy (a categorical distribution over ``num_actions``, batch shape (T, B)),
    values (T, B) and the carry after the last step.
    """

    num_actions: int = NUM_ACTIONS
    conv_filters: int = 16
    direction_embedding: int = 5
    lstm_size: int = 256
    head_size: int = 32
    initialisers: str = "paired"
    head_activation: str = "tanh"

    @nn.compact
    def __call__(self, obs: Observation, resets: jax.Array, carry: Optional[LSTMCarry] = None):
        jaxued = self.initialisers == "jaxued"
        image = scaled_image(obs.image)
        conv_init = nn.initializers.lecun_normal() if jaxued else CONV_INIT
        features = PatchConv(self.conv_filters, kernel_init=conv_init, name="conv")(image)
        features = nn.relu(features).reshape(image.shape[0], -1)
        direction = jax.nn.one_hot(_flat_steps(obs.agent_dir), NUM_DIRECTIONS)
        if jaxued:
            embed = nn.Dense(self.direction_embedding, name="direction",
                             kernel_init=orthogonal(JAXUED_EMBEDDING_GAIN))
        else:
            embed = torch_default_dense(self.direction_embedding, NUM_DIRECTIONS, "direction")
        inputs = jnp.concatenate([features, embed(direction)], axis=-1)
        return RecurrentActorCritic(self.num_actions, self.lstm_size, self.head_size,
                                    self.initialisers, self.head_activation,
                                    name="core")(inputs, resets, carry)

    def initial_carry(self, batch: int) -> LSTMCarry:
        return LSTMCarry.zeros(batch, self.lstm_size)


def make_student(config: StudentConfig) -> StudentNet:
    return StudentNet(conv_filters=config.conv_filters,
                      direction_embedding=config.direction_embedding,
                      lstm_size=config.lstm_size, head_size=config.head_size,
                      initialisers=config.init,
                      head_activation=config.head_activation)


@dataclass(frozen=True)
class TeacherNetConfig:
    """The PAIRED teacher network's sizes (ucl-dark/paired's adversary by default)."""

    conv_filters: int = 128
    time_embedding: int = 10
    lstm_size: int = 256
    head_size: int = 32


class TeacherNet(nn.Module):
    """The PAIRED teacher over editor observations: (obs, resets, carry) -> (policy over cells
    (categorical, batch shape (T, B)), values (T, B), carry). ``num_steps`` is the editor episode length (the
    step one-hot has ``num_steps + 1`` entries, one per possible step count)."""

    num_cells: int
    num_steps: int
    conv_filters: int = 128
    time_embedding: int = 10
    lstm_size: int = 256
    head_size: int = 32

    @nn.compact
    def __call__(self, obs: EditorObservation, resets: jax.Array,
                 carry: Optional[LSTMCarry] = None):
        image = scaled_image(obs.image)
        features = PatchConv(self.conv_filters, kernel_init=CONV_INIT, name="conv")(image)
        features = nn.relu(features).reshape(image.shape[0], -1)
        time = jax.nn.one_hot(_flat_steps(obs.time), self.num_steps + 1)
        time = torch_default_dense(self.time_embedding, self.num_steps + 1, "time")(time)
        inputs = jnp.concatenate([features, time, _flat_steps(obs.noise)], axis=-1)
        return RecurrentActorCritic(self.num_cells, self.lstm_size, self.head_size,
                                    name="core")(inputs, resets, carry)

    def initial_carry(self, batch: int) -> LSTMCarry:
        return LSTMCarry.zeros(batch, self.lstm_size)


def make_teacher_net(config: TeacherNetConfig, num_cells: int, num_steps: int) -> TeacherNet:
    return TeacherNet(num_cells=num_cells, num_steps=num_steps, conv_filters=config.conv_filters,
                      time_embedding=config.time_embedding, lstm_size=config.lstm_size,
                      head_size=config.head_size)


def count_params(params) -> int:
    return sum(x.size for x in jax.tree_util.tree_leaves(params))
