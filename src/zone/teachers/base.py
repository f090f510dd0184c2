"""The teacher interface: propose a batch of tasks, then learn from how the student did.

A teacher is an object with three pure functions over its own state pytree:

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
    def init(self, key: jax.Array) -> Any: ...

    def propose(self, key: jax.Array, state: Any, n: int) -> tuple[Level, Any]: ...

    def reward(self, scores: Any, proposal: Any) -> jax.Array: ...

    def update(self, key: jax.Array, state: Any, proposal: Any, scores: Any) -> tuple[Any, dict]: ...
