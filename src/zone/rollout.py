"""Collecting experience in a batch of worlds, and what a student's rollout says about each level.

``collect`` serves every learner (students in the maze, the PAIRED teacher in the editor). One
student rollout plays ``num_steps`` steps on each of B levels in parallel, replaying each level when
an episode ends (MiniGrid auto-replay), starting from a zero LSTM state. The stored
``Trajectory`` is what the PPO update replays; ``episode_stats`` reduces it to per-level
results (returns of the episodes finished inside the rollout) for teachers and ZONE.
"""

from __future__ import annotations

from typing import Any, Callable, Optional

import jax
import jax.numpy as jnp
from flax import struct

from zone import tree
from zone.envs.maze.env import Maze
from zone.envs.maze.level import Level
from zone.lstm import LSTMCarry

# Keys for new levels are folded from each step's environment key with this stream number.
NEW_LEVEL_STREAM = 1


@struct.dataclass
class Trajectory:
    """Arrays are (T, B, ...), time first; ``obs`` is the world's observation pytree.

    resets: the LSTM state is zeroed before this step (an episode starts here).
    done: the episode ended at this step; truncated: it ended at the time limit, not the goal.
    """

    obs: Any
    resets: jax.Array
    actions: jax.Array
    log_probs: jax.Array
    values: jax.Array
    rewards: jax.Array
    done: jax.Array
    truncated: jax.Array
    solved: jax.Array


@struct.dataclass
class RolloutEnd:
    """What follows the last step: the world's observation and state, whether an episode starts
    there, the carry, and the critic's value there (B,) for bootstrapping."""

    obs: Any
    state: Any
    resets: jax.Array
    carry: LSTMCarry
    value: jax.Array


def collect(key: jax.Array, step_env: Callable, apply_fn: Callable, params,
            initial_carry: LSTMCarry, obs, state, num_steps: int) -> tuple[Trajectory, RolloutEnd]:
    """Plays ``num_steps`` steps of a policy in B worlds at once, from their first observations.

    ``step_env(keys (B,), state, actions (B,)) -> (obs, state, reward, done, info)`` is a batched
    world step with auto-reset (``info`` holds ``solved`` and ``truncated``);
    ``apply_fn(params, obs, resets, carry) -> (logits, values, carry)`` runs on (T, B) inputs.
    """
    batch = initial_carry.h.shape[0]
    resets = jnp.ones((batch,), jnp.bool_)

    def step(carry, step_key):
        obs, state, resets, lstm = carry
        act_key, env_key = jax.random.split(step_key)
        logits, values, lstm = apply_fn(params, add_time_axis(obs), resets[None], lstm)
        logits, values = logits[0], values[0]
        actions = jax.random.categorical(act_key, logits)
        log_probs = jnp.take_along_axis(jax.nn.log_softmax(logits), actions[:, None], -1)[:, 0]
        next_obs, state, rewards, done, info = step_env(
            jax.random.split(env_key, batch), state, actions)
        record = Trajectory(obs=obs, resets=resets, actions=actions, log_probs=log_probs,
                            values=values, rewards=rewards, done=done,
                            truncated=info["truncated"], solved=info["solved"])
        return (next_obs, state, done, lstm), record

    (obs, state, resets, lstm), trajectory = jax.lax.scan(
        step, (obs, state, resets, initial_carry), jax.random.split(key, num_steps))
    _, last_values, _ = apply_fn(params, add_time_axis(obs), resets[None], lstm)
    return trajectory, RolloutEnd(obs=obs, state=state, resets=resets, carry=lstm,
                                  value=last_values[0])


def collect_on_levels(key: jax.Array, env: Maze, apply_fn: Callable, params,
                      initial_carry: LSTMCarry, levels: Level, num_steps: int,
                      next_level: Optional[Callable[[jax.Array], Level]] = None
                      ) -> tuple[Trajectory, RolloutEnd]:
    """A student's rollout of ``num_steps`` on each of B levels (batched). When an episode ends
    the level is replayed, or with ``next_level(key) -> Level`` replaced by a fresh one (DR as
    ucl-dark/paired runs it); the episode's statistics stay with its environment slot."""
    batch = levels.agent_dir.shape[0]
    reset_key, steps_key = jax.random.split(key)
    obs, state = jax.vmap(env.reset_to_level)(jax.random.split(reset_key, batch), levels)
    step_env = jax.vmap(env.step)
    if next_level is not None:
        step_env = _with_new_levels(step_env, env, next_level)
    return collect(steps_key, step_env, apply_fn, params, initial_carry, obs, state, num_steps)


def _with_new_levels(step_env: Callable, env: Maze, next_level: Callable) -> Callable:
    """A batched step that starts each environment whose episode ended on a new level."""
    def step(keys, state, actions):
        obs, state, reward, done, info = step_env(keys, state, actions)
        level_keys = jax.vmap(lambda k: jax.random.fold_in(k, NEW_LEVEL_STREAM))(keys)
        fresh_obs, fresh_state = jax.vmap(env.reset_to_level)(
            level_keys, jax.vmap(next_level)(level_keys))
        obs, state = tree.where(done, (fresh_obs, fresh_state), (obs, state))
        return obs, state, reward, done, info

    return step


def add_time_axis(obs):
    """Adds a leading length-1 axis to every field."""
    return jax.tree_util.tree_map(lambda x: x[None], obs)


@struct.dataclass
class EpisodeStats:
    """Per level (B,): episodes finished in the rollout, the mean and best of their returns
    (0 where none finished), and the share of them that reached the goal."""

    num_episodes: jax.Array
    mean_return: jax.Array
    max_return: jax.Array
    solve_rate: jax.Array


def episode_returns(trajectory: Trajectory) -> jax.Array:
    """(T, B): the return of the episode ending at each step (meaningful where ``done``)."""

    def step(running, inputs):
        reward, done = inputs
        total = running + reward
        return jnp.where(done, 0.0, total), total

    _, totals = jax.lax.scan(step, jnp.zeros_like(trajectory.rewards[0]),
                             (trajectory.rewards, trajectory.done))
    return totals


def episode_stats(trajectory: Trajectory) -> EpisodeStats:
    """Reduces a trajectory to per-level results over its finished episodes."""
    done = trajectory.done
    returns = episode_returns(trajectory)
    count = done.sum(0)
    safe = jnp.maximum(count, 1)
    mean_return = jnp.where(done, returns, 0.0).sum(0) / safe
    max_return = jnp.where(count > 0, jnp.where(done, returns, -jnp.inf).max(0), 0.0)
    solve_rate = (done & trajectory.solved).sum(0) / safe
    return EpisodeStats(num_episodes=count, mean_return=mean_return, max_return=max_return,
                        solve_rate=solve_rate)
