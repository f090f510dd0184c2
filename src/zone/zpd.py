"""ZONE's two techniques as small pure functions that work with any teacher.

REJECT: a difficulty criterion maps per-task student results to an accept mask; ``reject``
keeps the accepted tasks and refills the rejected slots by sampling accepted tasks with
replacement, so shapes stay fixed (K tasks) and it jits. No extra rollouts are run.

GRAD: the norm of the gradient of the student's loss on each task's trajectory alone, for all K
tasks at once with ``vmap`` (``zone.scores.gradient_norms``); the teacher's reward, or a replay
teacher's level score, combines it with its original one.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Literal

import jax
import jax.numpy as jnp

# -- REJECT -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RejectConfig:
    """REJECT's settings.

    The criterion: ``regret`` accepts a task when regret > 0 (PAIRED's: the protagonist does
    worse than the antagonist); ``success`` when the protagonist's success rate over the
    episodes it finished on the task lies in [success_min, success_max] (Goal GAN's, the one the
    paper names for a teacher without an antagonist); ``return`` when its mean return lies in
    [return_min, return_max] (with MiniGrid's reward a solved episode returns at least 0.1 and
    above 0.9 only when shorter than 28 steps, so this reads "short", not "always solved");
    ``auto`` is regret with an antagonist and success without.

    With every task rejected the protagonist's update is skipped, unless
    ``train_when_all_rejected``. The filtered batch trains the protagonist and, as Algorithm 1
    has it, the teacher (``filter_teacher``, on by default: PAIRED's teacher then learns only from
    tasks with regret > 0; off, it sees every task, the zero-regret ones included). The teacher's
    update is skipped with the protagonist's when nothing is accepted. ``filter_antagonist``
    filters the antagonist's batch too (off by default).
    """

    criterion: Literal["auto", "regret", "success", "return"] = "auto"
    success_min: float = 0.1
    success_max: float = 0.9
    return_min: float = 0.1
    return_max: float = 0.9
    train_when_all_rejected: bool = False
    filter_antagonist: bool = False
    filter_teacher: bool = True


# The REJECT settings that act in each kind of loop (``zone.curricula``); the others are refused
# when set (``inactive_settings``), so that a flag acts or says it cannot. The maze's loop
# evaluates its criterion whether REJECT is on or not (its rejection rate is logged for every
# variant); the goal loops read their success band only with REJECT on. Goal GAN's band is
# exclusive (rllab's rule, 0.1 < s < 0.9); the maze's inclusive.
ACTING_SETTINGS = {
    "on_policy": ("criterion", "success_min", "success_max", "return_min", "return_max",
                  "train_when_all_rejected", "filter_antagonist", "filter_teacher"),
    "goal_lists": ("success_min", "success_max", "train_when_all_rejected"),
    "goal_rounds": ("success_min", "success_max", "train_when_all_rejected"),
    # PAIRED on the goal domains: REJECT keeps a goal by positive regret of --domains.difficulty.
    "off_policy_goals": ("train_when_all_rejected", "filter_teacher"),
}
# What a loop's criterion is, where --reject.criterion cannot choose it.
FIXED_CRITERION = {"goal_lists": "success", "goal_rounds": "success",
                   "off_policy_goals": "regret of --domains.difficulty"}


def inactive_settings(reject: RejectConfig, loop: str, reject_on: bool) -> list[str]:
    """The REJECT settings changed from their defaults that would not act in a run of ``loop``
    (a ``zone.curricula`` module's name) with REJECT on or off, each with why, in one line."""
    default = RejectConfig()
    acting = ACTING_SETTINGS[loop] if reject_on or loop == "on_policy" else ()
    out = []
    for name in (f.name for f in fields(RejectConfig)):
        value = getattr(reject, name)
        if value == getattr(default, name) or name in acting:
            continue
        if name == "criterion" and value == FIXED_CRITERION.get(loop):
            continue
        flag = f"--reject.{name.replace('_', '-')}"
        if not reject_on and name in ACTING_SETTINGS[loop]:
            out.append(f"{flag} acts only with REJECT on (--zone reject)")
        elif name == "criterion":
            out.append(f"{flag} {value} does not apply here: the criterion is "
                       f"{FIXED_CRITERION[loop]}")
        else:
            acting_flags = ", ".join(f"--reject.{n.replace('_', '-')}"
                                     for n in ACTING_SETTINGS[loop])
            out.append(f"{flag} does not act in this loop ({loop}); its REJECT settings are "
                       f"{acting_flags}")
    return out


def positive_regret(regret: jax.Array) -> jax.Array:
    """PAIRED's criterion: the task is in the zone when the protagonist does worse than the
    antagonist (regret > 0). (K,) -> (K,) bool."""
    return regret > 0


def in_range(values: jax.Array, low: float, high: float) -> jax.Array:
    """The task is in the zone when the student's score (success rate, return) lies in
    [low, high] (Goal GAN's [0.1, 0.9] on success rates; any teacher). (K,) -> (K,) bool."""
    return (values >= low) & (values <= high)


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
