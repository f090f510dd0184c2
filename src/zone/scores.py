"""Task scores: what the students' rollouts say about each task, as small pure functions.

A teacher names the score it uses: PAIRED pays regret, PLR and ACCEL rank their buffers by
positive value loss or MaxMC, SFL keeps the levels of highest learnability; GRAD's score is the
per-task gradient norm, which ``zone.zpd.teacher_reward`` combines with any of the others.
Every function works on per-task arrays, the task axis last: (K,) results, or (T, K) rollouts
time first as ``zone.learners.rollout`` stores them.

Positive value loss and MaxMC average over the episodes a rollout finished, each episode's
steps first averaged over its own length (as JaxUED and minimax score levels), so that a level
is not scored higher for holding more episodes. A task whose rollout finished no episode is
scored over all of its steps as one episode (the references give it minus infinity, which a
run's state may not hold here; on the maze a rollout of 256 steps always finishes one of at
most 250).
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import optax


def regret(protagonist, antagonist, clip: bool = True) -> jax.Array:
    """PAIRED's regret per task (K,): the antagonist's best return over its finished episodes
    minus the protagonist's mean return over its own (``zone.learners.rollout.EpisodeStats`` each; 0
    for a student with none), clipped at 0."""
    value = antagonist.max_return - protagonist.mean_return
    return jnp.maximum(value, 0.0) if clip else value


def episode_time_average(values: jax.Array, done: jax.Array) -> jax.Array:
    """(T, K) per-step values -> (K,): the mean over the finished episodes of each episode's
    own time average (all steps as one episode where none finished)."""
    def step(carry, inputs):
        total, steps, episode_sum, episodes = carry
        value, end = inputs
        total, steps = total + value, steps + 1
        episode_sum = episode_sum + jnp.where(end, total / steps, 0.0)
        episodes = episodes + end
        return (jnp.where(end, 0.0, total), jnp.where(end, 0, steps), episode_sum, episodes), None

    zeros = jnp.zeros_like(values[0])
    init = (zeros, jnp.zeros(values.shape[1:], jnp.int32), zeros, jnp.zeros(values.shape[1:], jnp.int32))
    (_, _, episode_sum, episodes), _ = jax.lax.scan(step, init, (values, done))
    whole_rollout = values.mean(0)
    return jnp.where(episodes > 0, episode_sum / jnp.maximum(episodes, 1), whole_rollout)


def positive_value_loss(advantages: jax.Array, done: jax.Array) -> jax.Array:
    """PLR's positive value loss per task (K,): the episode-averaged mean of max(A_t, 0) over
    the (T, K) GAE advantages, not normalised."""
    return episode_time_average(jnp.maximum(advantages, 0.0), done)


def max_mc(best_return: jax.Array, mean_value: jax.Array) -> jax.Array:
    """MaxMC per task (K,): the best return ever reached on the task minus the critic's value,
    averaged as ``episode_time_average`` averages it. Because the best return is one number per
    task, that average is ``best_return - episode_time_average(values)``: ``mean_value``."""
    return best_return - mean_value


def learnability(success_rate: jax.Array) -> jax.Array:
    """SFL's learnability p(1 - p) per task (K,) from the student's success rate p over its
    episodes on the task: 0 for a task always or never solved, at most 1/4 at p = 1/2."""
    return success_rate * (1.0 - success_rate)


def gradient_norms(loss_fn: Callable, params, tasks, axis: int = 1) -> tuple[jax.Array, jax.Array]:
    """GRAD's score: g_k = || d loss(params, task k alone) / d params || for every task, by
    ``vmap`` over the tasks, and the norm of the whole batch's gradient.

    ``loss_fn(params, tasks)`` takes a batch with the task axis at ``axis`` and averages over its
    steps; each task is passed as a batch of one. With tasks of equal length the batch loss is
    the mean of the per-task losses, so the batch gradient is the mean of the per-task ones and
    comes at no extra cost. Norms cover every parameter (actor and critic), before clipping.
    Returns (per-task norms (K,), batch norm ()).
    """
    def one(task):
        single = jax.tree_util.tree_map(lambda x: jnp.expand_dims(x, axis), task)
        return jax.grad(loss_fn)(params, single)

    grads = jax.vmap(one, in_axes=(axis,))(tasks)
    per_task = jax.vmap(optax.tree.norm)(grads)
    batch = optax.tree.norm(jax.tree_util.tree_map(lambda g: g.mean(0), grads))
    return per_task, batch
