"""Algorithm 1 for a teacher that proposes a list of goals (Goal GAN), as rllab-curriculum runs it.

One update is one of the reference's outer iterations:

    propose N goals -> (REJECT: score each goal, keep those in the zone, refill the list)
    -> train the student: ``student_iterations`` times a rollout of B environments x T steps,
       each episode on the next goal of the list (``zone.envs.task_list``), and one learner step
    -> label the goals -> train the teacher on the labels

It differs from the maze's loop (``zone.curricula.on_policy``) where Goal GAN differs from
PAIRED: a proposal feeds several learner steps, each episode takes the next goal of the list
instead of each environment replaying its own task, and the teacher learns from labels, not a
reward (so GRAD does not apply). REJECT is ``zone.zpd``'s, as on the maze: the loop's
``ZoneSettings.criterion`` (the success rate strictly inside ``--reject.success-min/max``) and
``ZoneSettings.keep``.

Which rollouts decide what:

- Labels without REJECT are the reference's: ``paths`` (the point maze's rule) labels a goal from
  the student's training episodes of all the update's iterations (good when its success rate is
  strictly inside (0, 1), among goals with at least 2 episodes); ``rollouts`` (the ants' rule)
  plays ``label_episodes`` extra episodes on every goal after the student has trained and labels
  a goal good when 0.1 < success < 0.9.
- REJECT needs each goal's difficulty before the student trains on it (Algorithm 1's order), so
  it plays ``score_episodes`` episodes on every proposed goal first, with the student as it is;
  the goals whose success rate meets the criterion (the ants' rule, 0.1 < s < 0.9, by default)
  are accepted, the list is
  refilled from them (each rejected entry replaced by an accepted goal drawn with replacement),
  and the student's episodes play only that list. The teacher is trained on the same
  judgement: the labels are the accept mask. With nothing accepted the student's steps are
  skipped (``train_when_all_rejected`` trains on the unfiltered list instead).
- The rejection rate is logged for every variant: the share of the usable goals outside the zone
  (with REJECT: not accepted; without: not labelled good).

Every step the students play counts in ``env_steps``: training, REJECT's scoring episodes and the
extra labelling episodes at their full length (``N x episodes x horizon``, whether or not an
episode ends early: a bound that never favours REJECT), and the on-policy states added to the
buffer. Pretraining the GAN on the first policy's states happens once, in ``init``, identically
for every variant, and is not counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import jax
import jax.numpy as jnp
from flax import struct

from zone import tree, zpd
from zone.learners import rollout
from zone.curricula.on_policy import nan_like, run_updates
from zone.envs.base import add_batch_axes
from zone.envs.task_list import TaskList
from zone.evaluate import goal_success_rates
from zone.teachers import goalgan


@dataclass(frozen=True)
class GoalListSettings:
    """The outer loop's settings (defaults the point maze's in rllab-curriculum).

    student_iterations: learner steps per proposal (``inner_iters``).
    labels: ``paths`` (point maze) or ``rollouts`` (ants), see the module's docstring.
    label_episodes: extra episodes per goal for ``rollouts`` labels (``n_traj`` 3).
    score_episodes: the episodes per goal that score it first, with REJECT.
    only_feasible: play only goals in the world's free space (``only_feasible``).
    pretrain_states, on_policy_states: states of the student's episodes on uniform goals in the
        box for the GAN's pretraining and, each update, for the buffer (0: none).
    """

    student_iterations: int = 5
    labels: Literal["paths", "rollouts"] = "paths"
    label_episodes: int = 3
    score_episodes: int = 3
    only_feasible: bool = True
    pretrain_states: int = 10_000
    on_policy_states: int = 10_000


@struct.dataclass
class GoalSnapshot:
    """An update's goals (N, d), their labels, whether each was labelled, and the training
    episodes each was played in (N,)."""

    goals: jax.Array
    labels: jax.Array
    valid: jax.Array
    episodes: jax.Array


@struct.dataclass
class GoalListState:
    """What a run carries between updates; ``protagonist`` is the student's learner state."""

    student: Any
    teacher: Any
    key: jax.Array
    update: jax.Array

    @property
    def protagonist(self):
        return self.student


class GoalListCurriculum:
    """Binds a goal world, Goal GAN, a student network and its learner into the outer loop.

    Args:
        world: the goal world (``zone.envs.goals``): ``reset_to_level(key, goal)``, ``step``,
            ``restart``, ``max_steps`` (the horizon), ``feasible(goals)``, ``achieved(obs)``
            (the goal coordinates an observation's state has reached) and ``goal_low/high``.
        teacher: ``zone.teachers.goalgan.GoalGAN``.
        net: the student's policy network (``initial_carry`` and the policy call).
        learner: ``zone.learners`` (TRPO, or PPO).
        num_envs: B, the environments of each training rollout (T is the world's horizon).
        settings: ``GoalListSettings``.
        zone: the ZONE techniques (``zone.zpd.ZoneSettings``: REJECT, with a criterion on the
            goals' success rates; Goal GAN's teacher learns from labels, so GRAD does not apply).
    """

    def __init__(self, world, teacher: goalgan.GoalGAN, net, learner, num_envs: int,
                 settings: GoalListSettings = GoalListSettings(),
                 zone: zpd.ZoneSettings = zpd.ZoneSettings()):
        self.env, self.teacher, self.net, self.learner = world, teacher, net, learner
        self.num_envs, self.settings, self.zone = num_envs, settings, zone
        self.num_steps = world.max_steps
        self.num_goals = teacher.num_goals

    def _states_steps(self, count: int) -> int:
        return math.ceil(count / self.num_steps) * self.num_steps if count else 0

    @property
    def steps_per_update(self) -> int:
        """The student's steps per update, every kind counted (see the module's docstring)."""
        s, horizon = self.settings, self.num_steps
        steps = s.student_iterations * self.num_envs * horizon
        if self.zone.reject:
            steps += self.num_goals * s.score_episodes * horizon
        elif s.labels == "rollouts":
            steps += self.num_goals * s.label_episodes * horizon
        return steps + self._states_steps(s.on_policy_states)

    # -- set-up -------------------------------------------------------------------------------

    def init(self, key: jax.Array) -> GoalListState:
        """A fresh student, and the GAN pretrained on the first policy's visited states."""
        student_key, teacher_key, states_key, pretrain_key, run_key = jax.random.split(key, 5)
        obs = add_batch_axes(self.env.example_observation(), 1, 1)
        params = self.net.init(student_key, obs, jnp.ones((1, 1), jnp.bool_))
        teacher = self.teacher.init(teacher_key)
        if self.settings.pretrain_states:
            visited = self.visited_states(states_key, params, self.settings.pretrain_states)
            teacher, _ = self.teacher.pretrain(pretrain_key, teacher, visited)
        # The learner's own randomness (an MLP baseline's weights) on a stream of its own,
        # so that the other draws stay those of runs with a linear baseline.
        student = self.learner.init(jax.random.fold_in(student_key, 1), params)
        return GoalListState(student=student, teacher=teacher,
                                   key=run_key, update=jnp.zeros((), jnp.int32))

    # -- one update ---------------------------------------------------------------------------

    def update(self, state: GoalListState) -> tuple[GoalListState, dict, Any]:
        """One outer iteration. Returns the new state, scalar metrics, and the proposed goals
        with their labels (``GoalSnapshot``)."""
        (key, propose_key, score_key, reject_key, student_key, label_key, states_key,
         teacher_key) = jax.random.split(state.key, 8)
        s, n = self.settings, self.num_goals
        params = self.learner.params(state.student)

        # Generate tasks.
        goals, proposal = self.teacher.propose(propose_key, state.teacher)
        usable = proposal.valid
        if s.only_feasible:
            usable = usable & self.env.feasible(goals)

        # Evaluate tasks and REJECT: the goals in the zone, refilled to N.
        list_index, list_usable = jnp.arange(n), usable
        zone_metrics = {}
        trained = jnp.ones((), jnp.bool_)
        if self.zone.reject:
            rates = self.success_rates(score_key, params, goals, s.score_episodes)
            accept = self.zone.criterion(rates) & usable
            kept = self.zone.keep(reject_key, accept, judged=usable)
            list_index, trained = kept.indices, kept.trains
            list_usable = usable[list_index]
            zone_metrics["zone/student_trained"] = trained.astype(jnp.float32)

        # Train the student on episodes over the list.
        world = TaskList(self.env, goals[list_index], list_usable, self.num_envs,
                         jax.random.fold_in(student_key, 0))
        student, episodes, learner_metrics = self._train_student(student_key, state.student,
                                                                 world, list_index, trained)

        # Label the goals and train the teacher (with REJECT, on the criterion's judgement).
        if self.zone.reject:
            labels, valid = accept, usable
        elif s.labels == "paths":
            labels, valid = goalgan.labels_from_counts(episodes["rate"], episodes["count"])
            valid = valid & usable
            labels = labels & valid
        else:
            rates = self.success_rates(label_key, self.learner.params(student), goals,
                                       s.label_episodes)
            labels, valid = goalgan.labels_from_rates(rates, valid=usable)
        zone_metrics["zone/rejection_rate"] = zpd.rejection_rate(labels, judged=valid)
        visited = (self.visited_states(states_key, self.learner.params(student),
                                       s.on_policy_states) if s.on_policy_states else None)
        teacher, teacher_metrics = self.teacher.update(
            teacher_key, state.teacher, proposal, goalgan.GoalLabels(labels, valid, visited))

        metrics = {
            "student/return": episodes["return"],
            "student/solve_rate": episodes["solve_rate"],
            "student/episodes": episodes["episodes"],
            **{f"learner/{name}": v for name, v in learner_metrics.items()},
            **zone_metrics,
            "teacher/usable_goals": usable.mean(),
            **{f"teacher/{name}": v for name, v in self.env.task_metrics(goals).items()},
            **{f"teacher/{name}": v for name, v in teacher_metrics.items()},
        }
        state = GoalListState(student=student, teacher=teacher, key=key,
                                    update=state.update + 1)
        return state, metrics, GoalSnapshot(goals=goals, labels=labels, valid=valid,
                                            episodes=episodes["count"])

    def _train_student(self, key, student, world: TaskList, list_index, trained):
        """``student_iterations`` rollouts and learner steps; per proposed goal, the count and
        success rate of its finished training episodes, and the episodes' mean return."""
        n = self.num_goals

        def iteration(carry, iteration_key):
            student, counts, successes, returns = carry
            rollout_key, learn_key = jax.random.split(iteration_key)
            trajectory, end = rollout.collect_on_tasks(
                rollout_key, world, self.net.apply, self.learner.params(student),
                self.net.initial_carry(self.num_envs), jnp.arange(self.num_envs), self.num_steps)
            learned, metrics = self.learner.update(learn_key, student, trajectory, end)
            student = tree.where(trained, learned, student)
            goal = jnp.where(trajectory.done, list_index[trajectory.task], n).reshape(-1)
            counts = counts + jax.ops.segment_sum(jnp.ones_like(goal), goal, n)
            successes = successes + jax.ops.segment_sum(
                trajectory.solved.reshape(-1).astype(jnp.float32), goal, n)
            returns = returns + jnp.where(trajectory.done, rollout.episode_returns(trajectory),
                                          0.0).sum()
            return (student, counts, successes, returns), metrics

        start = (student, jnp.zeros(n, jnp.int32), jnp.zeros(n, jnp.float32), jnp.zeros(()))
        (student, counts, successes, returns), metrics = jax.lax.scan(
            iteration, start, jax.random.split(key, self.settings.student_iterations))
        total = counts.sum()
        episodes = {
            "count": counts,
            "rate": successes / jnp.maximum(counts, 1),
            "episodes": total.astype(jnp.float32),
            "solve_rate": jnp.where(total > 0, successes.sum() / jnp.maximum(total, 1), jnp.nan),
            "return": jnp.where(total > 0, returns / jnp.maximum(total, 1), jnp.nan),
        }
        metrics = jax.tree_util.tree_map(jnp.mean, metrics)
        metrics = tree.where(trained, metrics, nan_like(metrics))
        return student, episodes, metrics

    # -- the pieces ---------------------------------------------------------------------------

    def success_rates(self, key: jax.Array, params, goals: jax.Array, episodes: int) -> jax.Array:
        """(N,): each goal's success over ``episodes`` first episodes of the student on it."""
        return goal_success_rates(key, params, self.net.apply, self.net.initial_carry, self.env,
                                  goals, episodes)

    def visited_states(self, key: jax.Array, params, count: int) -> jax.Array:
        """(count, d): the goal coordinates the student's states reach on episodes towards
        goals drawn uniformly from the box, environment by environment in the order visited
        (the reference's ``generate_initial_goals``)."""
        num_envs = math.ceil(count / self.num_steps)
        low, high = jnp.asarray(self.teacher.goal_low), jnp.asarray(self.teacher.goal_high)

        def uniform_goal(k):
            return jax.random.uniform(k, low.shape, minval=low, maxval=high)

        goal_key, rollout_key = jax.random.split(key)
        first_goals = jax.vmap(uniform_goal)(jax.random.split(goal_key, num_envs))
        trajectory, _ = rollout.collect_on_tasks(
            rollout_key, self.env, self.net.apply, params, self.net.initial_carry(num_envs),
            first_goals, self.num_steps, next_task=uniform_goal)
        reached = self.env.achieved(trajectory.obs).swapaxes(0, 1)
        return reached.reshape(-1, reached.shape[-1])[:count]

    def run(self, state: GoalListState, num_updates: int):
        """``num_updates`` updates in one program (``zone.curricula.on_policy.run_updates``)."""
        return run_updates(self.update, state, num_updates)


# The names before the layout's move, kept for one release.
GoalCurriculum, GoalLoopSettings, GoalCurriculumState = (GoalListCurriculum, GoalListSettings,
                                                         GoalListState)
