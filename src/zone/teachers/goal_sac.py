"""PAIRED's teacher on the continuous goal domains: a SAC agent whose episodes are one step long,
as CuSP (Du et al. 2022, yuqingd/cusp) runs it with its symmetrisation off.

The reference's pieces (paths in yuqingd/cusp):

- ``agents/goal_generator_trainer.py`` (``GoalGeneratorTrainer``, ``goal_algo=cusp``): the
  teacher is a ``SACAgent`` with the students' settings (``config/agent/sac.yaml``: actor and twin
  critics 2 x 1024, Adam 1e-4 everywhere, batch 1024, tau .005, temperature from 0.1 learned,
  ``goal_actor_lr`` and ``goal_critic_lr`` 1e-4); its observation is the world's initial state
  without the goal (``full_state``) concatenated with a noise z ~ N(0, I_4) (``latent_dim: 4``,
  ``generate_goal``; the embedding layers of ``goal_generator.py`` are commented out in
  ``actor.py``/``critic.py``, so the networks read the raw concatenation).
- Its action is a tanh-squashed Gaussian mapped onto the teacher's box (``sac.py``
  ``scale_action``), log-probs adjusted by the map.
- Each round it proposes a goal, the students play it, and one transition (observation, goal,
  (U_antagonist, U_protagonist)) enters its replay buffer of 20,000 (``goal_replay_buffer_capacity``);
  it then takes 100 SAC updates (``num_goal_gen_updates``) on batches of that buffer, its reward
  regret = U_antagonist - U_protagonist (``update``, the annealing weight is 1 throughout by
  default), not clipped at 0.

Differences, each a setting here:

- ``bootstrap``: the reference writes the teacher's one-step transitions with ``done = 1`` but
  ``done_no_max = 0`` (``goal_generator_trainer.py`` ``sac_goal_buffer.add(..., 1.0, 0.0)``) and
  SAC learns from ``not_done_no_max``, so its critic's target bootstraps from the same initial
  state: Q = regret + 0.99 * V. A one-step episode has no next state; zone's default does not
  bootstrap (off), ``bootstrap`` on restores the reference's target.
- The target critics move every 2nd update (zone's SAC counts updates); the reference tests the
  round counter, so all 100 updates of an even round move them and none of an odd one.
- The stale-regret refresh (``check_regrets``) is off in the reference's default
  (``before_update_stale_regrets = num_steps``) and not built here.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
from flax import struct

from zone.learners import replay
from zone.learners.sac import SAC, SACConfig, SACState


@dataclass(frozen=True)
class GoalTeacherConfig:
    """The goal-emitting SAC teacher's settings (defaults the reference's)."""

    sac: SACConfig = field(default_factory=SACConfig)
    """the teacher's SAC (its replay capacity and seed steps are not used: see below)"""
    buffer_capacity: int = 20_000
    """the teacher's replay buffer (goal_replay_buffer_capacity)"""
    updates_per_round: int = 100
    """SAC updates after each round (num_goal_gen_updates)"""
    noise_dim: int = 4
    """the standard-normal noise the teacher reads besides the initial state (latent_dim)"""
    bootstrap: bool = False
    """bootstrap the one-step episodes' target from the same state (the reference's)"""
    clip_regret: bool = False
    """pay max(regret, 0) (the PAIRED paper's) instead of the reference's unclipped regret"""


@struct.dataclass
class GoalTeacherState:
    """The teacher's SAC state and its replay buffer of one-step transitions."""

    sac: SACState
    buffer: replay.ReplayBuffer


@struct.dataclass
class GoalProposal:
    """What the teacher saw and did: observations (K, state_dim + noise_dim), goals (K, d)."""

    obs: jax.Array
    goals: jax.Array


class GoalTeacher:
    """The teacher of ``GoalTeacherConfig`` for a domain with goals in [goal_low, goal_high] and
    an initial state (without the goal) of ``state_dim`` values."""

    def __init__(self, config: GoalTeacherConfig, state_dim: int, goal_low, goal_high):
        self.config = config
        self.goal_dim = len(goal_low)
        self.obs_dim = state_dim + config.noise_dim
        self.sac = SAC(self.obs_dim, self.goal_dim, config.sac, goal_low, goal_high)

    def init(self, key: jax.Array) -> GoalTeacherState:
        return GoalTeacherState(
            sac=self.sac.init(key),
            buffer=replay.init(self.config.buffer_capacity, self.obs_dim, self.goal_dim))

    def propose(self, key: jax.Array, state: GoalTeacherState, initial_state: jax.Array,
                n: int) -> tuple[jax.Array, GoalProposal]:
        """n goals (n, d) sampled from the policy, each for the initial state (state_dim,) and a
        fresh noise."""
        noise_key, act_key = jax.random.split(key)
        noise = jax.random.normal(noise_key, (n, self.config.noise_dim))
        obs = jnp.concatenate([jnp.broadcast_to(initial_state, (n,) + initial_state.shape),
                               noise], axis=-1)
        goals = self.sac.act(act_key, state.sac, obs)
        return goals, GoalProposal(obs=obs, goals=goals)

    def reward(self, regret: jax.Array) -> jax.Array:
        """PAIRED's teacher reward from regret (K,): unclipped (the reference's) or max(., 0)."""
        return jnp.maximum(regret, 0.0) if self.config.clip_regret else regret

    def update(self, key: jax.Array, state: GoalTeacherState, proposal: GoalProposal,
               reward: jax.Array, keep: jax.Array) -> tuple[GoalTeacherState, dict]:
        """Writes the kept (K,) one-step transitions with their rewards (K,) to the buffer, then
        takes ``updates_per_round`` SAC updates on it (none while it is empty). Metrics: the
        updates' means."""
        not_done = jnp.full(reward.shape, 1.0 if self.config.bootstrap else 0.0)
        buffer = replay.add(state.buffer, replay.Transition(
            obs=proposal.obs, action=proposal.goals, reward=reward, next_obs=proposal.obs,
            not_done=not_done), mask=keep)

        def one_update(sac_state, update_key):
            sample_key, learn_key = jax.random.split(update_key)
            batch = replay.sample(sample_key, buffer, self.config.sac.batch_size)
            return self.sac.update(learn_key, sac_state, batch)

        updated, metrics = jax.lax.scan(one_update, state.sac,
                                        jax.random.split(key, self.config.updates_per_round))
        has_data = buffer.size > 0
        sac_state = jax.tree_util.tree_map(lambda new, old: jnp.where(has_data, new, old),
                                           updated, state.sac)
        metrics = {name: jnp.where(has_data, v.mean(), jnp.nan) for name, v in metrics.items()}
        return GoalTeacherState(sac=sac_state, buffer=buffer), metrics
