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
from typing import Any, Callable, Literal, NamedTuple, Optional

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
    [low, high] (the maze's band; any teacher). (K,) -> (K,) bool."""
    return (values >= low) & (values <= high)


def strictly_inside(values: jax.Array, low: float, high: float) -> jax.Array:
    """The task is in the zone when the student's success rate lies in (low, high), ends
    excluded: Goal GAN's rule (rllab's ``0.1 < s < 0.9``). (K,) -> (K,) bool."""
    return (values > low) & (values < high)


def criterion(reject: RejectConfig, loop: str, name: str = "regret"
              ) -> Callable[[Any], jax.Array]:
    """REJECT's difficulty criterion in a loop of kind ``loop``, ``scores -> (K,) accept``:

    - ``on_policy``: scores are ``zone.curricula.on_policy.TaskScores``; by ``name``, regret > 0,
      or the success rate or mean return in [low, high];
    - ``goal_lists``, ``goal_rounds``: scores are the goals' success rates (N,), strictly inside
      the success band;
    - ``off_policy_goals``: scores are each goal's regret of ``--domains.difficulty``, > 0.
    """
    if loop in ("goal_lists", "goal_rounds"):
        low, high = reject.success_min, reject.success_max
        return lambda rates: strictly_inside(rates, low, high)
    if loop == "off_policy_goals":
        return positive_regret
    if name == "regret":
        return lambda scores: positive_regret(scores.regret)
    if name == "success":
        low, high = reject.success_min, reject.success_max
        return lambda scores: in_range(scores.protagonist.solve_rate, low, high)
    low, high = reject.return_min, reject.return_max
    return lambda scores: in_range(scores.protagonist.mean_return, low, high)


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


def rejection_rate(accept: jax.Array, judged: Optional[jax.Array] = None) -> jax.Array:
    """The share of the K tasks rejected; with ``judged`` (K,) bool, the share of the judged
    tasks not accepted (NaN when none was judged: not measured)."""
    if judged is None:
        return 1.0 - accept.mean()
    count = judged.sum()
    return jnp.where(count > 0, 1.0 - (accept & judged).sum() / jnp.maximum(count, 1), jnp.nan)


class Kept(NamedTuple):
    """REJECT's verdict on a batch of K tasks, as every loop applies it.

    indices (K,) int: the task each slot trains on (``refill_indices``); trains () bool: whether
    the learner trains on the batch (something accepted, or ``train_when_all_rejected``);
    teacher_mask (K,) bool: the tasks the teacher learns from (the accepted ones where REJECT
    filters the teacher, else all); rejection_rate (): the share rejected.
    """

    indices: jax.Array
    trains: jax.Array
    teacher_mask: jax.Array
    rejection_rate: jax.Array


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


# -- how every loop applies them ----------------------------------------------------------------


@dataclass(frozen=True)
class ZoneSettings:
    """The ZONE techniques a loop applies (every loop of ``zone.curricula`` takes one), and how.

    criterion: REJECT's difficulty criterion, ``scores -> (K,) accept`` (``criterion``), or None.
        The maze's loop evaluates it (and logs its rejection rate) whether or not REJECT is on.
    reject: REJECT: train on the accepted tasks only (needs a criterion).
    train_when_all_rejected: train on the whole batch when every task is rejected (otherwise
        that update's learner step, and a filtered teacher's, are skipped).
    filter_antagonist, filter_teacher: let the antagonist / the teacher learn from the filtered
        batch too (the teacher does by default, as in Algorithm 1).
    grad_mode: GRAD's reward combination (``teacher_reward``: add, multiply, grad_only); None is
        no GRAD.
    grad_weight: lambda in ``regret + lambda * g``.
    grad_signal: what g is: ``task``, each task's gradient norm at the parameters before the
        update (the paper's GRAD); ``update``, the norm of the protagonist's actual parameter
        change in the update, ||delta theta||, the same for every task of the batch (Algorithm 1
        passes delta theta to the teacher; PPO students only). It is 0 for a skipped update.
    grad_norms: compute the per-task gradient norms for the diagnostics even without GRAD.
    """

    criterion: Optional[Callable[[Any], jax.Array]] = None
    reject: bool = False
    train_when_all_rejected: bool = False
    filter_antagonist: bool = False
    filter_teacher: bool = True
    grad_mode: Optional[GradMode] = None
    grad_weight: float = 1.0
    grad_signal: Literal["task", "update"] = "task"
    grad_norms: bool = True

    def __post_init__(self):
        if self.reject and self.criterion is None:
            raise ValueError("REJECT needs a difficulty criterion")

    @property
    def needs_task_norms(self) -> bool:
        """Whether an update computes the per-task gradient norms: GRAD pays them, or the
        diagnostics log them."""
        return (self.grad_mode is not None and self.grad_signal == "task") or self.grad_norms

    def teacher_mask(self, accept: Optional[jax.Array], num_tasks: int) -> jax.Array:
        """(K,) bool: the tasks the teacher learns from, the accepted ones where REJECT filters
        the teacher, else every one of the ``num_tasks`` (``accept`` None: no criterion)."""
        if self.reject and self.filter_teacher:
            return accept
        return jnp.ones((num_tasks,), jnp.bool_)

    def keep(self, key: jax.Array, accept: jax.Array,
             judged: Optional[jax.Array] = None) -> Kept:
        """REJECT on a batch whose criterion gave ``accept`` (K,) (over the ``judged`` tasks,
        all by default): which task each slot trains on, whether the learner trains, what the
        teacher learns from, and the rejection rate."""
        return Kept(indices=refill_indices(key, accept),
                    trains=accept.any() | self.train_when_all_rejected,
                    teacher_mask=self.teacher_mask(accept, accept.shape[0]),
                    rejection_rate=rejection_rate(accept, judged))

    def teacher_reward(self, original: jax.Array, grad_norms: Optional[jax.Array]) -> jax.Array:
        """The teacher's reward (or a replay teacher's level score) per task: its own, combined
        with GRAD's gradient norms where GRAD is on (``teacher_reward``)."""
        if self.grad_mode is None:
            return original
        return teacher_reward(original, grad_norms, self.grad_mode, self.grad_weight)

