"""The teacher interfaces, one per kind of loop (``zone.curricula``): propose tasks, then learn
from how the students did. Every teacher is an object of pure functions over its own state
pytree, ``init(key) -> state`` first; what it is told after the students have played differs
with what the loop measures, so each kind of loop has its own protocol below:

- ``Teacher``, the on-policy loop's (the maze's DR, PAIRED, PLR, Robust PLR, ACCEL, SFL);
- ``GoalListTeacher``, the goal-list loop's (Goal GAN as rllab runs it: labels, not a reward);
- ``GoalSettingTeacher``, the off-policy goal loop's (PAIRED's SAC teacher on the goal domains);
- ``GoalRoundTeacher``, the goal-round loop's (Goal GAN as CuSP runs it).

The on-policy loop's teacher has these:

- ``init(key) -> state``
- ``propose(key, state, n) -> (levels, proposal)``: n levels, batched, and whatever the teacher
  needs later to learn from them (its own trajectory for PAIRED, noise and goals for Goal GAN).
- ``reward(scores, proposal) -> (K,)``: the teacher's own reward per task (PAIRED: regret; a
  replay teacher: each level's score, ``zone.scores``). With GRAD the curriculum combines it
  with the per-task gradient norms.
- ``update(key, state, proposal, scores) -> (state, metrics)``: ``scores`` is a
  ``zone.curricula.on_policy.TaskScores``: the students' per-task results, regret, value
  scores, and with ZONE the gradient norms and accept mask; ``scores.teacher_reward`` is what
  the teacher is paid and ``scores.teacher_indices`` (``teacher_mask``) the tasks it learns
  from. metrics is a dict of scalars.

Two optional pieces serve the replay teachers (``zone.teachers.plr``, ``accel``, ``sfl``):

- ``trains_student(proposal) -> () bool``: whether the students train on this batch (Robust
  PLR: only on replayed levels); the curriculum skips their update otherwise.
- ``refresh(key, state, evaluate) -> (state, metrics)`` with an int ``refresh_every``: run
  between updates every that many, where ``evaluate(key, levels, num_steps, batch_size) ->
  TaskScores`` has the protagonist play candidate levels (SFL's learnability sampling).

The curriculum loop (``zone.curricula.on_policy``) calls nothing else, so a new teacher plugs
in without touching it.
"""

from __future__ import annotations

from typing import Any, Protocol

import jax

from zone.envs.maze.level import Level


class Teacher(Protocol):
    """The on-policy loop's teacher (``zone.curricula.on_policy``), as the module says."""

    def init(self, key: jax.Array) -> Any: ...

    def propose(self, key: jax.Array, state: Any, n: int) -> tuple[Level, Any]: ...

    def reward(self, scores: Any, proposal: Any) -> jax.Array: ...

    def update(self, key: jax.Array, state: Any, proposal: Any, scores: Any) -> tuple[Any, dict]: ...


class GoalListTeacher(Protocol):
    """The goal-list loop's teacher (``zone.curricula.goal_lists``; ``zone.teachers.goalgan``).

    ``num_goals`` N goals per update in the box ``goal_low``..``goal_high``.
    ``pretrain(key, state, visited (M, d)) -> (state, metrics)``: once, on the goal coordinates
    the first policy reaches. ``propose(key, state) -> (goals (N, d), proposal)``, where
    ``proposal.valid`` (N,) marks the goals that may be played. ``update(key, state, proposal,
    labels) -> (state, metrics)``: ``labels`` a ``goalgan.GoalLabels`` (each goal good or not,
    which were labelled, and on-policy states for the buffer); with REJECT the labels are its
    accept mask. No reward, so GRAD does not apply.
    """

    num_goals: int
    goal_low: Any
    goal_high: Any

    def init(self, key: jax.Array) -> Any: ...

    def pretrain(self, key: jax.Array, state: Any, visited: jax.Array) -> tuple[Any, dict]: ...

    def propose(self, key: jax.Array, state: Any) -> tuple[jax.Array, Any]: ...

    def update(self, key: jax.Array, state: Any, proposal: Any, labels: Any) -> tuple[Any, dict]: ...


class GoalSettingTeacher(Protocol):
    """The off-policy goal loop's teacher (``zone.curricula.off_policy_goals``;
    ``zone.teachers.goal_sac``): a learner that acts once per goal.

    ``propose(key, state, initial_state (d0,), k) -> (goals (K, d), proposal)``: K goals for a
    round whose episodes start from ``initial_state``. ``reward(regret (K,)) -> (K,)``: its own
    reward, which GRAD combines with the gradient norms. ``update(key, state, proposal, reward
    (K,), keep (K,) bool) -> (state, metrics)``: it learns from the kept goals (REJECT's
    ``teacher_mask``).
    """

    def init(self, key: jax.Array) -> Any: ...

    def propose(self, key: jax.Array, state: Any, initial_state: jax.Array,
                n: int) -> tuple[jax.Array, Any]: ...

    def reward(self, regret: jax.Array) -> jax.Array: ...

    def update(self, key: jax.Array, state: Any, proposal: Any, reward: jax.Array,
               keep: jax.Array) -> tuple[Any, dict]: ...


class GoalRoundTeacher(Protocol):
    """The goal-round loop's teacher (``zone.curricula.goal_rounds``; ``zone.teachers.domain_gan``).

    ``config.first_goals`` N goals in a list. ``pretrain(key, state, visited (M, d))``: once.
    ``train(key, state, goals (N, d), labels (N,), labelled (N,)) -> (state, metrics)``: the GAN
    learns from the evaluated goals' labels. ``propose(key, state, first) -> (state, goals (N, d),
    valid (N,))``: the next list (``first``: the first list, all generated).
    """

    config: Any

    def init(self, key: jax.Array) -> Any: ...

    def pretrain(self, key: jax.Array, state: Any, visited: jax.Array) -> tuple[Any, dict]: ...

    def train(self, key: jax.Array, state: Any, goals: jax.Array, labels: jax.Array,
              labelled: jax.Array) -> tuple[Any, dict]: ...

    def propose(self, key: jax.Array, state: Any, first: jax.Array
                ) -> tuple[Any, jax.Array, jax.Array]: ...
