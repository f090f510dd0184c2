"""PAIRED's teacher (the "adversary" of Dennis et al. 2020, as ucl-dark/paired runs it).

It writes each level as an editor episode (``zone.envs.maze.editor``: 50 walls, then the goal,
then the agent) with a recurrent policy over the 169 interior cells, and learns by PPO with a
reward only at its last step. That reward is chosen by the curriculum: the regret of the
students on the level, or with ZONE's GRAD the regret plus the protagonist's per-task gradient
norm. The teacher never sees the students; it learns only from that one number per level.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
from flax import struct
from flax.training.train_state import TrainState

from zone import zpd
from zone.learners import ppo, rollout
from zone.envs.base import add_batch_axes
from zone.envs.maze.editor import Editor, to_level
from zone.nets.maze import TeacherNetConfig, make_teacher_net


@dataclass(frozen=True)
class PAIREDConfig:
    """The teacher's editor, network and PPO (ucl-dark/paired's adversary by default), and how
    regret is formed."""

    num_walls: int = 50
    noise_dim: int = 50
    net: TeacherNetConfig = field(default_factory=TeacherNetConfig)
    ppo: ppo.PPOConfig = field(default_factory=ppo.PPOConfig)
    """the teacher's PPO (its ``num_steps`` is unused: an episode is num_walls + 2 steps)"""
    clip_regret: bool = True
    """clip regret at 0, as the PyTorch ports do (the TF original did not)"""


@struct.dataclass
class Proposal:
    """The teacher's editor episodes: (T, K) trajectory and what follows its last step."""

    trajectory: rollout.Trajectory
    end: rollout.RolloutEnd


class PAIREDTeacher:
    """A learning teacher over an ``height x width`` editor."""

    def __init__(self, height: int, width: int, config: PAIREDConfig = PAIREDConfig()):
        self.config = config
        self.editor = Editor(height, width, config.num_walls, config.noise_dim)
        self.net = make_teacher_net(config.net, self.editor.num_cells, self.editor.num_steps)

    def init(self, key: jax.Array) -> TrainState:
        obs = add_batch_axes(self.editor.example_observation(), 1, 1)
        params = self.net.init(key, obs, jnp.ones((1, 1), jnp.bool_))
        return ppo.new_train_state(self.net.apply, params, self.config.ppo)

    def propose(self, key: jax.Array, state: TrainState, n: int):
        """Plays n editor episodes with the current policy; returns the levels and the episodes."""
        reset_key, play_key = jax.random.split(key)
        obs, editor_state = jax.vmap(self.editor.reset)(jax.random.split(reset_key, n))
        trajectory, end = rollout.collect(
            play_key, jax.vmap(self.editor.step), state.apply_fn, state.params,
            self.net.initial_carry(n), obs, editor_state, self.editor.num_steps)
        return jax.vmap(to_level)(end.state), Proposal(trajectory=trajectory, end=end)

    def reward(self, scores, proposal=None) -> jax.Array:
        """PAIRED's own reward per level: the students' regret (K,)."""
        return scores.regret

    def update(self, key: jax.Array, state: TrainState, proposal: Proposal, scores):
        """PPO on the episodes, each paid ``scores.teacher_reward`` at its last step; episodes
        are taken at ``scores.teacher_indices`` (all of them unless REJECT filters the teacher)."""
        indices = scores.teacher_indices
        trajectory = zpd.select(proposal.trajectory, indices, axis=1)
        end = zpd.select(proposal.end, indices, axis=0)
        reward = jnp.take(scores.teacher_reward, indices)
        trajectory = trajectory.replace(rewards=trajectory.rewards.at[-1].set(reward))
        batch = ppo.make_batch(trajectory, end, self.config.ppo)
        state, metrics = ppo.update(key, state, batch, self.config.ppo)
        return state, {"reward": reward.mean(), **{f"ppo/{k}": v for k, v in metrics.items()}}
