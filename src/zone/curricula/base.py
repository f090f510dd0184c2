"""What every loop of Algorithm 1 gives the run layer (the trainer, ``zone eval``, ``zone bench``),
so that none of them asks which loop it holds. A loop binds a world, a teacher (the protocol of
its kind, ``zone.teachers.base``), its students and ``zone.zpd.ZoneSettings``."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import jax


@runtime_checkable
class Loop(Protocol):
    """``init(key) -> state``: fresh students and teacher; the state is a pytree of arrays (it is
    checkpointed as is) with a ``protagonist`` property, the learner state held-out evaluation
    reads. ``update(state) -> (state, metrics, tasks)``: one round of Algorithm 1, metrics a
    dict of scalars (``env_steps`` among them where rounds end early), tasks what the pictures
    draw. ``run(state, num_updates) -> (state, metrics, tasks)``: that many updates in one
    program, metrics (and tasks, where the run keeps every round's) stacked on a leading axis.
    ``steps_per_update``: the student steps of an update (its most, where rounds end early).

    Optional: ``refresh_every`` and ``refresh(state) -> (state, metrics)``, a teacher's own
    scoring of candidate tasks between updates (SFL)."""

    steps_per_update: int

    def init(self, key: jax.Array) -> Any: ...

    def update(self, state: Any) -> tuple[Any, dict, Any]: ...

    def run(self, state: Any, num_updates: int) -> tuple[Any, dict, Any]: ...
