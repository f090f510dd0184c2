"""Collecting experience in a batch of worlds, and what a student's rollout says about each task.

``collect`` serves every learner (students in the maze and the goal worlds, the PAIRED teacher
in the editor) and any policy: one that maps ``(params, obs (T, B, ...), resets (T, B), carry)``
to ``(policy, values (T, B), carry)``, where the policy is a ``distrax`` distribution with batch
shape (T, B) (categorical over a ``Discrete`` action space, diagonal Gaussian over a ``Box``) and
the carry is a recurrent state (an LSTM's) or ``()`` for a feedforward policy. One student
rollout plays ``num_steps`` steps on each of B tasks in parallel, starting a new episode on the
same task when one ends (episode replay), from the policy's initial carry. The stored
``Trajectory`` is what the learner's update replays; ``episode_stats`` reduces it to per-task
results (returns of the episodes finished inside the rollout) for teachers and ZONE.
"""

from __future__ import annotations

from typing import Any, Callable, Optional

import jax
import jax.numpy as jnp
from flax import struct

from zone.envs.base import World, with_new_episodes


@struct.dataclass
class Trajectory:
    """Arrays are (T, B, ...), time first; ``obs`` is the world's observation pytree.

    resets: the LSTM state is zeroed before this step (an episode starts here).
    done: the episode ended at this step; truncated: it ended at the time limit, not the goal.
    task: the index of the task each step plays, where the world reports it (``info["task"]``:
    worlds that draw each episode's task from a list); None otherwise.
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
    task: Optional[jax.Array] = None


@struct.dataclass
class RolloutEnd:
    """What follows the last step: the world's observation and state, whether an episode starts
    there, the carry, and the critic's value there (B,) for bootstrapping."""

    obs: Any
    state: Any
    resets: jax.Array
    carry: Any
    value: jax.Array


def collect(key: jax.Array, step_env: Callable, apply_fn: Callable, params,
            initial_carry, obs, state, num_steps: int, resets: Optional[jax.Array] = None
            ) -> tuple[Trajectory, RolloutEnd]:
    """Plays ``num_steps`` steps of a policy in B worlds at once, from their first observations
    (every episode starting there, unless ``resets`` (B,) says which do).

    ``step_env(keys (B,), state, actions (B, ...)) -> (obs, state, reward, done, info)`` is a
    batched world step that starts a new episode where one ends (``info`` holds ``solved`` and
    ``truncated``); ``apply_fn(params, obs, resets, carry) -> (policy, values, carry)`` runs on
    (T, B) inputs (see the module's docstring).
    """
    batch = jax.tree_util.tree_leaves(obs)[0].shape[0]
    if resets is None:
        resets = jnp.ones((batch,), jnp.bool_)

    def step(carry, step_key):
        obs, state, resets, policy_carry = carry
        act_key, env_key = jax.random.split(step_key)
        policy, values, policy_carry = apply_fn(params, add_time_axis(obs), resets[None],
                                                policy_carry)
        policy, values = policy[0], values[0]
        actions = policy.sample(seed=act_key)
        log_probs = policy.log_prob(actions)
        next_obs, state, rewards, done, info = step_env(
            jax.random.split(env_key, batch), state, actions)
        record = Trajectory(obs=obs, resets=resets, actions=actions, log_probs=log_probs,
                            values=values, rewards=rewards, done=done,
                            truncated=info["truncated"], solved=info["solved"],
                            task=info.get("task"))
        return (next_obs, state, done, policy_carry), record

    (obs, state, resets, policy_carry), trajectory = jax.lax.scan(
        step, (obs, state, resets, initial_carry), jax.random.split(key, num_steps))
    _, last_values, _ = apply_fn(params, add_time_axis(obs), resets[None], policy_carry)
    return trajectory, RolloutEnd(obs=obs, state=state, resets=resets, carry=policy_carry,
                                  value=last_values[0])


def collect_on_tasks(key: jax.Array, world: World, apply_fn: Callable, params, initial_carry,
                     tasks, num_steps: int, next_task: Optional[Callable[[jax.Array], Any]] = None
                     ) -> tuple[Trajectory, RolloutEnd]:
    """A student's rollout of ``num_steps`` on each of B tasks (a batched pytree: maze levels,
    goals). When an episode ends the task is replayed, or with ``next_task(key) -> task``
    replaced by a fresh one (DR as ucl-dark/paired runs it); the episode's statistics stay with
    its environment slot."""
    batch = jax.tree_util.tree_leaves(tasks)[0].shape[0]
    reset_key, steps_key = jax.random.split(key)
    obs, state = jax.vmap(world.reset_to_level)(jax.random.split(reset_key, batch), tasks)
    step_env = jax.vmap(with_new_episodes(world, next_task))
    return collect(steps_key, step_env, apply_fn, params, initial_carry, obs, state, num_steps)


def continue_on_tasks(key: jax.Array, world: World, apply_fn: Callable, params,
                      start: RolloutEnd, num_steps: int,
                      next_task: Optional[Callable[[jax.Array], Any]] = None
                      ) -> tuple[Trajectory, RolloutEnd]:
    """A rollout of ``num_steps`` that goes on where an earlier one ended (``start``, its
    ``RolloutEnd``): the same worlds, observations and policy carry, running episodes carried on
    rather than restarted (JaxUED's DR). Episodes that end start again as in
    ``collect_on_tasks``."""
    step_env = jax.vmap(with_new_episodes(world, next_task))
    return collect(key, step_env, apply_fn, params, start.carry, start.obs, start.state,
                   num_steps, start.resets)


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
