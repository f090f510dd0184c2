"""Algorithm 1, one module per kind of loop. Each binds a world, a teacher and its students and
gives the run layer the ``Loop`` protocol (``base``): ``init(key) -> state``, ``update(state) ->
(state, metrics, tasks)``, ``run(state, num_updates)`` and ``steps_per_update``. REJECT and GRAD
are ``zone.zpd``'s: every loop takes a ``ZoneSettings`` and calls its ``keep`` (REJECT's verdict:
which tasks train the learner, whether it trains, what the teacher learns from) and
``teacher_reward`` (GRAD); a loop keeps only what truly differs (on-policy batches, goal lists,
an off-policy replay buffer, rounds of goals). ``zone.run.loops`` is the table from a config to
a loop.

- ``on_policy``: PPO students on a batch of K tasks per update (the maze's DR, PAIRED,
  GRAD-only, PLR, Robust PLR, ACCEL, SFL).
- ``goal_lists``: Goal GAN's outer loop (a list of goals labelled by the students' success, a
  GAN trained on the labels) with TRPO (or PPO) students, on the point mazes and the ants.
- ``off_policy_goals``: PAIRED and GRAD-only on a goal domain, with SAC students and a SAC
  teacher that emits goals, one round of goals at a time.
- ``goal_rounds``: Goal GAN on a goal domain with a SAC student, rounds of goals from a FIFO.
"""

from zone.curricula.base import Loop

__all__ = ["Loop"]
