"""Algorithm 1, one module per kind of loop. Each binds a world, a teacher and its students and
gives the trainer ``init(key) -> state``, ``update(state) -> (state, metrics, tasks)``,
``run(state, num_updates)`` and ``steps_per_update``; REJECT and GRAD come from ``zone.zpd``.

- ``on_policy``: PPO students on a batch of K tasks per update (the maze's DR, PAIRED,
  GRAD-only, PLR, Robust PLR, ACCEL, SFL).
- ``goal_lists``: Goal GAN's outer loop (a list of goals labelled by the students' success, a
  GAN trained on the labels) with TRPO (or PPO) students, on the point mazes and the ants.
- ``off_policy_goals``: PAIRED and GRAD-only on a goal domain, with SAC students and a SAC
  teacher that emits goals, one round of goals at a time.
- ``goal_rounds``: Goal GAN on a goal domain with a SAC student, rounds of goals from a FIFO.
"""
