"""The kinds of loop, in one table: for each module of ``zone.curricula``, how a config builds it,
how many student steps an update is planned at, how its student is evaluated on held-out tasks,
and which pictures and task logs its run keeps. The trainer, ``zone eval`` and ``zone bench`` read
this table; none of them asks which world a run is on.

Every loop the table builds gives (``zone.curricula.Loop``): ``init(key) -> state``,
``update(state) -> (state, metrics, tasks)``, ``run(state, num_updates)`` (a chunk of updates in
one program, metrics stacked) and ``steps_per_update``; its state has ``protagonist``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, NamedTuple, Optional

import numpy as np

from zone.curricula.base import Loop
from zone.run import factory, pictures
from zone.run.config import TrainConfig, replace_nested
from zone.run.validate import field_at

EVAL_STREAM = 1   # the held-out evaluation's random stream


class HeldOut(NamedTuple):
    """A held-out evaluation: its metrics (``eval/...``), the episodes per task it played,
    whether the student acted greedily, and a record to keep beside the run's pictures (a goal
    world's per-goal coverage), or None."""

    metrics: dict
    episodes: int
    greedy: bool
    record: Optional[dict] = None


def _maze_evaluation(key, config: TrainConfig, loop, protagonist, episodes=None,
                     greedy=None) -> HeldOut:
    """Solve rate and return on each held-out maze family (``--eval.mazes``)."""
    from zone.evaluate import evaluate
    episodes = episodes or config.eval.episodes
    greedy = config.eval.greedy if greedy is None else greedy
    return HeldOut(evaluate(key, protagonist.params, protagonist.apply_fn, loop.net.initial_carry,
                            config.maze.view_size, tuple(config.eval.mazes), episodes, greedy,
                            config.eval.start_direction, config.eval.max_steps),
                   episodes, greedy)


def coverage_grid(key, config: TrainConfig, loop, params, episodes: int | None = None,
                  greedy: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """A goal run's coverage evaluation: (grid goals (N, 2), each one's success rate (N,)) over
    ``episodes`` (the config's by default) episodes of the evaluation's length; the mean of the
    rates is ``eval/coverage``."""
    from zone.evaluate import goal_success_rates
    world = factory.goal_world(config, config.goals.eval_horizon)
    goals = world.coverage_goals()
    rates = goal_success_rates(key, params, loop.net.apply, loop.net.initial_carry, world, goals,
                               episodes or config.goals.eval_episodes, greedy)
    return np.asarray(goals), np.asarray(rates)


def _coverage_evaluation(key, config: TrainConfig, loop, protagonist, episodes=None,
                         greedy=None) -> HeldOut:
    """``eval/coverage``: the mean success over the world's grid of goals, with each goal's
    success as the record (the report's heat map)."""
    episodes = episodes or config.goals.eval_episodes
    greedy = config.eval.greedy if greedy is None else greedy
    goals, rates = coverage_grid(key, config, loop, loop.learner.params(protagonist), episodes,
                                 greedy)
    return HeldOut({"eval/coverage": float(rates.mean())}, episodes, greedy,
                   {"goals": goals.tolist(), "success": rates.tolist()})


def _domain_evaluation(key, config: TrainConfig, loop, protagonist, episodes=None,
                       greedy=None) -> HeldOut:
    """Success and return on the domain's held-out test cases (CuSP's evaluation)."""
    from zone.evaluate import domain_evaluation
    episodes = episodes or config.domains.eval_episodes
    greedy = config.domains.eval_greedy if greedy is None else greedy
    return HeldOut(domain_evaluation(key, protagonist.actor_params, loop.sac.evaluation_apply,
                                     loop.env, episodes, greedy), episodes, greedy)


def _rounds_steps(config: TrainConfig, loop=None) -> int:
    # A goal domain's round is planned at K goals x the horizon; rounds that end early take
    # fewer steps, and the logs count those taken.
    return config.num_levels * factory.domain_world(config).max_steps


@dataclass(frozen=True)
class LoopKind:
    """How the run layer handles one kind of loop.

    build: config -> the loop. planned_steps: (config, the loop or None) -> the student steps an
    update is planned at (``total_steps`` is divided by it; a loop already built is read, not
    built again). evaluate: ``(key, config, loop, protagonist,
    episodes=None, greedy=None) -> HeldOut``, None meaning the config's. draw_tasks: ``(seed
    run, tasks, update)``, a picture of an update's tasks. final_pictures: ``(seed run, loop,
    protagonist) -> paths``. task_rows: ``(tasks of a chunk, first update) -> goals.jsonl
    rows``, for a loop whose tasks the run logs (the goal domains'), else None.
    """

    build: Callable
    planned_steps: Callable[[TrainConfig, Optional[Loop]], int]
    evaluate: Callable[..., HeldOut]
    draw_tasks: Callable
    final_pictures: Callable
    task_rows: Optional[Callable] = None


LOOPS: dict[str, LoopKind] = {
    "on_policy": LoopKind(
        build=factory.build_on_policy,
        planned_steps=lambda config, loop: config.num_levels * config.ppo.num_steps,
        evaluate=_maze_evaluation, draw_tasks=pictures.maze_levels,
        final_pictures=pictures.maze_gifs),
    "goal_lists": LoopKind(
        build=factory.build_goal_lists,
        planned_steps=lambda config, loop: (
            loop or factory.build_goal_lists(config)).steps_per_update,
        evaluate=_coverage_evaluation, draw_tasks=pictures.goal_map,
        final_pictures=pictures.goal_trajectories),
    "off_policy_goals": LoopKind(
        build=factory.build_off_policy_goals, planned_steps=_rounds_steps,
        evaluate=_domain_evaluation, draw_tasks=pictures.domain_goals,
        final_pictures=pictures.no_final_picture, task_rows=pictures.round_rows),
    "goal_rounds": LoopKind(
        build=factory.build_goal_rounds, planned_steps=_rounds_steps,
        evaluate=_domain_evaluation, draw_tasks=pictures.domain_goals,
        final_pictures=pictures.no_final_picture, task_rows=pictures.round_rows),
}


def kind(config: TrainConfig) -> LoopKind:
    """The table's entry for the loop that trains ``config`` (``TrainConfig.loop``)."""
    return LOOPS[config.loop]


def build_curriculum(config: TrainConfig):
    """The loop a config describes: its world, teacher, students and ZONE techniques bound into
    one of ``zone.curricula``'s loops."""
    return kind(config).build(with_schedule_lengths(config))


# The PPO learners a config holds, by field path: the students' and PAIRED's teacher's.
PPO_FIELDS = ("ppo", "paired.ppo")


def with_schedule_lengths(config: TrainConfig) -> TrainConfig:
    """``config`` with each linear learning-rate schedule that names no length annealed over the
    run's update count, as JaxUED's linear_schedule anneals over its num_updates."""
    unset = [path for path in PPO_FIELDS if field_at(config, path).lr_schedule == "linear"
             and field_at(config, path).anneal_updates == 0]
    if not unset:
        return config
    updates = updates_for(config)
    changes: dict = {}
    for path in unset:
        *parents, leaf = path.split(".")
        where = changes
        for part in parents:
            where = where.setdefault(part, {})
        where[leaf] = {"anneal_updates": updates}
    return replace_nested(config, changes)


def schedule_lengths(config: TrainConfig) -> tuple[int, ...]:
    """The updates each learner's linear learning-rate schedule anneals over (``PPO_FIELDS``'
    order; 0 where a learner's rate is constant)."""
    resolved = with_schedule_lengths(config)
    learners = (field_at(resolved, path) for path in PPO_FIELDS)
    return tuple(ppo.anneal_updates if ppo.lr_schedule == "linear" else 0 for ppo in learners)


def updates_for(config: TrainConfig, loop: Optional[Loop] = None) -> int:
    """The number of updates a run of ``config`` trains: ``rounds``, or total_steps rounded up
    to updates; ``loop``, the config's loop where it is already built."""
    if config.rounds is not None:
        return config.rounds
    return math.ceil(config.total_steps / kind(config).planned_steps(config, loop))
