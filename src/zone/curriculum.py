"""One training update is the paper's Algorithm 1; a chunk of updates is one ``lax.scan``.

    propose K tasks -> the student acts on them -> score each task -> REJECT -> train student
    -> train teacher

REJECT is optional (a criterion on the per-task scores); the rollouts are the same with or
without it, and every collected step counts, rejected ones included.

The whole update, and a chunk of several, compiles to one program; Python only runs between
chunks (logging, evaluation, checkpoints).
"""

from __future__ import annotations

from typing import Any, Callable, Optional

import jax
import jax.numpy as jnp
from flax import struct
from flax.training.train_state import TrainState

from zone import ppo, rollout, zpd
from zone.envs.maze.env import Maze, Observation
from zone.envs.maze.level import Level
from zone.envs.maze.solver import solve
from zone.nets import StudentNet
from zone.teachers.base import Teacher


@struct.dataclass
class CurriculumState:
    """Everything a run carries from one update to the next (and checkpoints)."""

    student: TrainState
    teacher: Any
    key: jax.Array
    update: jax.Array


class Curriculum:
    """Binds a world, a teacher and a student into Algorithm 1.

    Args:
        env: the student's world.
        teacher: proposes levels (``zone.teachers.base.Teacher``).
        net: the student network.
        ppo_config: the student's PPO settings (``num_steps`` per rollout).
        num_levels: K, the tasks per update (one parallel environment each).
        criterion: REJECT's difficulty criterion, per-task scores -> (K,) accept mask; None
            trains on every task.
        train_when_all_rejected: with a criterion, train on the whole batch when it rejects
            every task (otherwise that update's student step is skipped).
    """

    def __init__(self, env: Maze, teacher: Teacher, net: StudentNet, ppo_config: ppo.PPOConfig,
                 num_levels: int,
                 criterion: Optional[Callable[[rollout.EpisodeStats], jax.Array]] = None,
                 train_when_all_rejected: bool = False):
        self.env, self.teacher, self.net = env, teacher, net
        self.ppo_config, self.num_levels = ppo_config, num_levels
        self.criterion, self.train_when_all_rejected = criterion, train_when_all_rejected

    @property
    def steps_per_update(self) -> int:
        """Student transitions collected per update (every one counts, rejected or not)."""
        return self.num_levels * self.ppo_config.num_steps

    def init(self, key: jax.Array) -> CurriculumState:
        student_key, teacher_key, run_key = jax.random.split(key, 3)
        view = self.env.view_size
        obs = Observation(image=jnp.zeros((1, 1, view, view, 3), jnp.uint8),
                          agent_dir=jnp.zeros((1, 1), jnp.int32))
        params = self.net.init(student_key, obs, jnp.ones((1, 1), jnp.bool_), self.net.initial_carry(1))
        student = TrainState.create(apply_fn=self.net.apply, params=params,
                                    tx=ppo.make_optimizer(self.ppo_config))
        return CurriculumState(student=student, teacher=self.teacher.init(teacher_key),
                               key=run_key, update=jnp.zeros((), jnp.int32))

    def update(self, state: CurriculumState) -> tuple[CurriculumState, dict, Level]:
        """One round of Algorithm 1. Returns the new state, scalar metrics, and the levels."""
        key, propose_key, rollout_key, reject_key, student_key, teacher_key = jax.random.split(state.key, 6)

        # Generate tasks.
        levels, proposal = self.teacher.propose(propose_key, state.teacher, self.num_levels)

        # Evaluate tasks: the student's rollouts on them.
        student = state.student
        trajectory, end = rollout.collect(
            rollout_key, self.env, student.apply_fn, student.params,
            self.net.initial_carry(self.num_levels), levels, self.ppo_config.num_steps)
        scores = rollout.episode_stats(trajectory)

        # REJECT: drop the tasks outside the zone and refill the batch with the accepted ones.
        zone_metrics, train = {}, jnp.bool_(True)
        if self.criterion is not None:
            accept = self.criterion(scores)
            indices = zpd.refill_indices(reject_key, accept)
            trajectory = zpd.select(trajectory, indices, axis=1)
            end = zpd.select(end, indices, axis=0)
            train = accept.any() | self.train_when_all_rejected
            zone_metrics = {"zone/rejection_rate": zpd.rejection_rate(accept),
                            "zone/student_trained": train.astype(jnp.float32)}

        # Train the student.
        batch = ppo.make_batch(trajectory, end, self.ppo_config)
        trained, ppo_metrics = ppo.update(student_key, student, batch, self.ppo_config)
        student = jax.tree_util.tree_map(lambda new, old: jnp.where(train, new, old), trained, student)

        # Train the teacher.
        teacher, teacher_metrics = self.teacher.update(teacher_key, state.teacher, proposal, scores)

        metrics = {
            **student_metrics(scores),
            **{f"ppo/{k}": v for k, v in ppo_metrics.items()},
            **zone_metrics,
            **level_metrics(levels),
            **{f"teacher/{k}": v for k, v in teacher_metrics.items()},
        }
        state = CurriculumState(student=student, teacher=teacher, key=key, update=state.update + 1)
        return state, metrics, levels

    def run(self, state: CurriculumState, num_updates: int):
        """``num_updates`` updates in one ``lax.scan``. Returns the state, the metrics stacked
        per update, and the levels of the last update."""

        if num_updates == 1:
            # Measured on a 2-core CPU: the paper-sized update runs about 1.5x faster as a
            # program of its own than as the body of a scan, so a chunk of one skips the scan.
            state, metrics, levels = self.update(state)
            return state, jax.tree_util.tree_map(lambda m: m[None], metrics), levels

        def body(state, _):
            state, metrics, levels = self.update(state)
            return state, (metrics, levels)

        state, (metrics, levels) = jax.lax.scan(body, state, None, length=num_updates)
        return state, metrics, jax.tree_util.tree_map(lambda x: x[-1], levels)


def student_metrics(scores: rollout.EpisodeStats) -> dict:
    """Return and solve rate over every episode the student finished in the rollouts."""
    episodes = scores.num_episodes.sum()
    safe = jnp.maximum(episodes, 1)
    return {
        "train/return": jnp.where(episodes > 0,
                                  (scores.mean_return * scores.num_episodes).sum() / safe, jnp.nan),
        "train/solve_rate": jnp.where(episodes > 0,
                                      (scores.solve_rate * scores.num_episodes).sum() / safe, jnp.nan),
        "train/episodes": episodes,
    }


def level_metrics(levels: Level) -> dict:
    """What the proposed levels look like: walls over interior cells, solvable share, and the
    mean shortest path over the solvable ones."""
    solution = jax.vmap(solve)(levels)
    solvable = solution.solvable
    return {
        "teacher/wall_fraction": levels.wall_map.mean(),
        "teacher/solvable_fraction": solvable.mean(),
        "teacher/shortest_path": jnp.where(
            solvable.any(),
            jnp.where(solvable, solution.path_length, 0).sum() / jnp.maximum(solvable.sum(), 1),
            jnp.nan),
    }
