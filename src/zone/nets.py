"""The student network of PAIRED (ucl-dark/paired), in flax.

    view (5, 5, 3) -> conv 3x3, 16 filters, valid -> ReLU -> flatten (144)
    direction one-hot (4) -> linear 5
    concat (149) -> LSTM 256 -> actor: linear 32 -> tanh -> linear 7
                             -> critic: linear 32 -> tanh -> linear 1

The network runs over whole sequences ``(T, B, ...)``: everything but the LSTM's recurrence
(the convolution, the LSTM's input projection, the heads) is one batched product over all
``T * B`` steps, and only ``h @ W_hh`` stays sequential (``zone.lstm``). A rollout calls it with
``T = 1``; the PPO update replays the whole rollout in one call.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import flax.linen as nn

from zone.envs.maze.env import NUM_ACTIONS, NUM_DIRECTIONS, Observation
from zone.lstm import LSTMCarry, lstm_recurrence


@dataclass(frozen=True)
class StudentConfig:
    """The student network's sizes (PAIRED's by default)."""

    conv_filters: int = 16
    direction_embedding: int = 5
    lstm_size: int = 256
    head_size: int = 32


class StudentNet(nn.Module):
    """Actor-critic with an LSTM core. Call: (obs, resets, carry) -> (logits, values, carry).

    Shapes: obs fields (T, B, ...); resets (T, B) bool, True where the hidden state is zeroed
    before the step (an episode starts there); carry (B, lstm_size) twice. Returns logits
    (T, B, num_actions), values (T, B) and the carry after the last step.
    """

    num_actions: int = NUM_ACTIONS
    conv_filters: int = 16
    direction_embedding: int = 5
    lstm_size: int = 256
    head_size: int = 32

    @nn.compact
    def __call__(self, obs: Observation, resets: jax.Array, carry: LSTMCarry):
        t, b = resets.shape
        image = obs.image.reshape((t * b,) + obs.image.shape[2:]).astype(jnp.float32)
        features = nn.Conv(self.conv_filters, (3, 3), padding="VALID", name="conv")(image)
        features = nn.relu(features).reshape(t * b, -1)
        direction = jax.nn.one_hot(obs.agent_dir.reshape(t * b), NUM_DIRECTIONS)
        direction = nn.Dense(self.direction_embedding, name="direction")(direction)
        inputs = jnp.concatenate([features, direction], axis=-1)

        gates_in = nn.Dense(4 * self.lstm_size, name="lstm_in")(inputs).reshape(t, b, -1)
        w_hh = self.param("lstm_hh", nn.initializers.orthogonal(), (self.lstm_size, 4 * self.lstm_size))
        hidden, carry = lstm_recurrence(gates_in, w_hh, resets, carry)
        hidden = hidden.reshape(t * b, self.lstm_size)

        actor = nn.tanh(nn.Dense(self.head_size, name="actor_hidden")(hidden))
        logits = nn.Dense(self.num_actions, name="actor_out")(actor)
        critic = nn.tanh(nn.Dense(self.head_size, name="critic_hidden")(hidden))
        values = nn.Dense(1, name="critic_out")(critic)
        return logits.reshape(t, b, -1), values.reshape(t, b), carry

    def initial_carry(self, batch: int) -> LSTMCarry:
        return LSTMCarry.zeros(batch, self.lstm_size)


def make_student(config: StudentConfig) -> StudentNet:
    return StudentNet(conv_filters=config.conv_filters,
                      direction_embedding=config.direction_embedding,
                      lstm_size=config.lstm_size, head_size=config.head_size)


def count_params(params) -> int:
    return sum(x.size for x in jax.tree_util.tree_leaves(params))
