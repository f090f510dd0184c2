"""The teacher interface: propose a batch of tasks, then learn from how the student did.

A teacher is an object with three pure functions over its own state pytree:

- ``init(key) -> state``
- ``propose(key, state, n) -> (levels, proposal)``: n levels, batched, and whatever the teacher
  needs later to learn from them (its own trajectory for PAIRED, noise and goals for Goal GAN).
- ``update(key, state, proposal, scores) -> (state, metrics)``: ``scores`` carries per-task
  results of the student (``zone.rollout.EpisodeStats`` and, with ZONE, regret, gradient norms
  and the accept mask); metrics is a dict of scalars.

The curriculum loop (``zone.curriculum``) calls nothing else, so a new teacher plugs in without
touching it.
"""

from __future__ import annotations

from typing import Any, Protocol

import jax

from zone.envs.maze.level import Level


class Teacher(Protocol):
    def init(self, key: jax.Array) -> Any: ...

    def propose(self, key: jax.Array, state: Any, n: int) -> tuple[Level, Any]: ...

    def update(self, key: jax.Array, state: Any, proposal: Any, scores: Any) -> tuple[Any, dict]: ...
