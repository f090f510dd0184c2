"""ZONE's two techniques as small pure functions that work with any teacher.

REJECT: a difficulty criterion maps per-task student results to an accept mask; ``reject``
keeps the accepted tasks and refills the rejected slots by sampling accepted tasks with
replacement, so shapes stay fixed (K tasks) and it jits. No extra rollouts are run.

GRAD: the norm of the gradient of the student's loss on each task's trajectory alone, for all K
tasks at once with ``vmap``; the teacher's reward combines it with its original reward.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Literal

import jax
import jax.numpy as jnp
import optax

# -- REJECT -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RejectConfig:
    """REJECT's settings. The criterion: ``regret`` accepts a task when regret > 0 (PAIRED's:
    the protagonist does worse than the antagonist); ``return`` when the protagonist's mean
    return lies in [return_min, return_max] (DR, or any teacher); ``auto`` is regret when there
    is an antagonist and return otherwise. With every task rejected the protagonist's update is
    skipped, unless ``train_when_all_rejected``. The filtered batch trains the protagonist;
    ``filter_antagonist`` and ``filter_teacher`` filter theirs too (off by default: the teacher
    needs the zero-regret tasks to learn what lies outside the zone). With ``filter_teacher`` and
    nothing accepted, the teacher still learns from the whole batch: skipping it would leave a
    teacher whose every task is rejected with no signal to change."""

    criterion: Literal["auto", "regret", "return"] = "auto"
    return_min: float = 0.1
    return_max: float = 0.9
    train_when_all_rejected: bool = False
    filter_antagonist: bool = False
    filter_teacher: bool = False


def positive_regret(regret: jax.Array) -> jax.Array:
    """PAIRED's criterion: the task is in the zone when the protagonist does worse than the
    antagonist (regret > 0). (K,) -> (K,) bool."""
    return regret > 0


def return_in_range(returns: jax.Array, r_min: float, r_max: float) -> jax.Array:
    """The task is in the zone when the student's return lies in [r_min, r_max] (Goal GAN's
    [0.1, 0.9] on success rates; any teacher). (K,) -> (K,) bool."""
    return (returns >= r_min) & (returns <= r_max)


def refill_indices(key: jax.Array, accept: jax.Array) -> jax.Array:
    """(K,) indices: accepted slots keep their own task, rejected slots get an accepted task
    drawn uniformly with replacement. With nothing accepted, every slot keeps its own."""
    k = accept.shape[0]
    draws = jax.random.categorical(key, jnp.where(accept, 0.0, -jnp.inf), shape=(k,))
    own = jnp.arange(k)
    return jnp.where(accept | ~accept.any(), own, draws)


def select(tasks, indices: jax.Array, axis: int = 0):
    """The tasks at ``indices`` along ``axis`` of every leaf."""
    return jax.tree_util.tree_map(lambda x: jnp.take(x, indices, axis=axis), tasks)


def reject(key: jax.Array, tasks, accept: jax.Array, axis: int = 0):
    """REJECT: the batch of K tasks (any pytree with the task axis at ``axis``) with rejected
    tasks replaced by accepted ones. Returns (tasks, indices)."""
    indices = refill_indices(key, accept)
    return select(tasks, indices, axis), indices


def rejection_rate(accept: jax.Array) -> jax.Array:
    """The share of the K tasks rejected."""
    return 1.0 - accept.mean()


# -- GRAD ---------------------------------------------------------------------------------------


def grad_scores(loss_fn: Callable, params, tasks, axis: int = 1) -> tuple[jax.Array, jax.Array]:
    """GRAD's scores: g_k = || d loss(params, task k alone) / d params || for every task, by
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


GradMode = Literal["add", "multiply", "grad_only"]


def teacher_reward(original: jax.Array, grad_norms: jax.Array, mode: GradMode = "add",
                   weight: float = 1.0) -> jax.Array:
    """GRAD's teacher reward: ``original + weight * g`` (sparse rewards), ``original * g``
    (dense rewards, where the original is often negative), or ``g`` alone (the ablation)."""
    if mode == "add":
        return original + weight * grad_norms
    if mode == "multiply":
        return original * grad_norms
    if mode == "grad_only":
        return grad_norms
    raise ValueError(f"unknown GRAD mode {mode!r}; expected add, multiply or grad_only")
