"""One training update is the paper's Algorithm 1; a chunk of updates is one ``lax.scan``.

    propose K tasks -> the students act on them -> score each task -> REJECT -> train students
    -> train teacher (its reward: the teacher's own, or with GRAD combined with gradient norms)

There are one or two students. DR trains one. PAIRED adds an antagonist: regret per task is
the antagonist's best return minus the protagonist's mean return. The students' parameters
are stacked on a leading axis (protagonist first) and every student step is one ``vmap`` over
it, so the pair runs as one program with the same code as a single student.

REJECT and GRAD are optional, and they work with any teacher:
- REJECT: a criterion on the task scores gives an accept mask. The protagonist trains on the
  accepted tasks, upsampled back to K, and so does the teacher (Algorithm 1 passes the filtered
  tasks to ``train teacher``); ``filter_teacher`` off lets the teacher see every task. When
  nothing is accepted both updates are skipped. The antagonist sees the full batch unless
  configured otherwise.
- GRAD: the per-task gradient norms of the protagonist's PPO loss, at the parameters before the
  update, combined with the teacher's own reward.
For a replay teacher (PLR, Robust PLR, ACCEL, SFL) the teacher's reward is each level's score
(``zone.scores``: positive value loss, MaxMC, learnability), so GRAD enters the score the buffer
ranks by; such a teacher may keep the students off a batch (``trains_student``: Robust PLR's new
levels) and may score candidate tasks of its own between updates (``refresh``: SFL).
The rollouts are the same with or without them, and every collected protagonist step counts,
rejected ones included. The criterion is evaluated in every variant that has one, REJECT or
not, so the share of tasks it would reject is logged for the base algorithm too (the paper's
Figure 5b). A learner whose update is skipped logs no PPO statistics for that update (NaN in
the compiled metrics, left out of the logs).
"""

from __future__ import annotations

import functools
from typing import Any, Callable, Optional

import jax
import jax.numpy as jnp
import optax
from flax import struct
from flax.training.train_state import TrainState

from zone import tree, zpd
from zone.zpd import ZoneSettings
from zone.learners import ppo, rollout
from zone import scores as scores_lib
from zone.envs.base import World, add_batch_axes
from zone.teachers.base import Teacher

PROTAGONIST, ANTAGONIST = 0, 1


@struct.dataclass
class CurriculumState:
    """Everything a run carries from one update to the next (and checkpoints). ``students``
    holds the protagonist (and the antagonist) stacked on a leading axis."""

    students: TrainState
    teacher: Any
    key: jax.Array
    update: jax.Array

    @property
    def protagonist(self) -> TrainState:
        return student_at(self.students, PROTAGONIST)


@struct.dataclass
class ContinuingState(CurriculumState):
    """The state of a curriculum whose episodes run on across updates (``continue_episodes``):
    also ``episodes``, where each student's last rollout ended (``rollout.RolloutEnd`` stacked
    over the students), the next one's start. A class of its own, so the other runs' states
    (and checkpoints) keep their fields."""

    episodes: Any = None


def student_at(students: TrainState, index: int) -> TrainState:
    return jax.tree_util.tree_map(lambda x: x[index], students)


@struct.dataclass
class TaskScores:
    """What the students' rollouts say about each of the K tasks, for ZONE and the teacher.

    protagonist, antagonist: ``rollout.EpisodeStats`` (K,) each (antagonist None without one);
    regret (K,): antagonist's best return minus protagonist's mean return (zeros without an
    antagonist); positive_value_loss, mean_value (K,): the protagonist's positive value loss and
    episode-averaged value (``zone.scores``: what PLR's scores are made of); grad_norms (K,) or
    None: the protagonist's per-task gradient norms (under ``grad_signal="update"``, once the
    students have trained, the update's ||delta theta|| for every task); accept (K,) bool: the
    criterion's mask;
    teacher_reward (K,): what the teacher is paid per task (a replay teacher: each level's
    score); teacher_indices (K,): the tasks the teacher learns from, refilled to K as REJECT
    refills, and teacher_mask (K,) bool the same set as a mask (all True unless REJECT filters
    the teacher).
    """

    protagonist: rollout.EpisodeStats
    antagonist: Optional[rollout.EpisodeStats]
    regret: jax.Array
    positive_value_loss: Optional[jax.Array] = None
    mean_value: Optional[jax.Array] = None
    grad_norms: Optional[jax.Array] = None
    accept: Optional[jax.Array] = None
    teacher_reward: Optional[jax.Array] = None
    teacher_indices: Optional[jax.Array] = None
    teacher_mask: Optional[jax.Array] = None


def value_scores(trajectory: rollout.Trajectory, end: rollout.RolloutEnd,
                 config: ppo.PPOConfig) -> tuple[jax.Array, jax.Array]:
    """A student's positive value loss and episode-averaged value per task (K,) from its
    (T, K) rollout, with the GAE of its own PPO settings (not normalised)."""
    advantages, _ = ppo.gae(trajectory.rewards, trajectory.values, trajectory.done,
                            trajectory.truncated, end.value, config.gamma, config.gae_lambda,
                            config.bootstrap_time_limits, config.bootstrap_rollout_end)
    return (scores_lib.positive_value_loss(advantages, trajectory.done),
            scores_lib.episode_time_average(trajectory.values, trajectory.done))


class Curriculum:
    """Binds a world, a teacher and one or two students into Algorithm 1.

    Args:
        env: the students' world (``zone.envs.base.World``: the curriculum reads its example
            observation and task metrics, never its type).
        teacher: proposes levels (``zone.teachers.base.Teacher``).
        net: the student network, a flax module with ``initial_carry(batch)`` whose call is a
            policy as ``zone.learners.rollout`` runs it (the antagonist has the same one).
        ppo_config: the students' PPO settings (``num_steps`` per rollout).
        num_levels: K, the tasks per update (one parallel environment each).
        antagonist: train an antagonist beside the protagonist (PAIRED) and score regret.
        zone: the ZONE techniques to apply (none by default).
        clip_regret: clip regret at 0.
        new_level_per_episode: start every episode after the first of a rollout on a fresh level
            from ``teacher.sample_level(key, teacher_state)`` (DR as ucl-dark/paired runs it)
            instead of replaying the proposed one. A task's scores then pool the episodes of
            every level its environment slot played.
        continue_episodes: each update's rollouts go on where the last update's ended (the
            worlds, observations and LSTM carries kept in the state, PPO replaying from the
            carried LSTM state) instead of starting K proposed levels afresh: JaxUED's DR. With
            ``new_level_per_episode``, for one student and no REJECT (whose tasks it would
            need); the levels an update reports are those its rollout started on.
    """

    def __init__(self, env: World, teacher: Teacher, net, ppo_config: ppo.PPOConfig,
                 num_levels: int, antagonist: bool = False, zone: ZoneSettings = ZoneSettings(),
                 clip_regret: bool = True, new_level_per_episode: bool = False,
                 continue_episodes: bool = False):
        if new_level_per_episode and not hasattr(teacher, "sample_level"):
            raise ValueError(f"{type(teacher).__name__} cannot draw a new level per episode")
        if continue_episodes and (antagonist or zone.reject or not new_level_per_episode):
            raise ValueError("continue_episodes runs one student with a new level per episode "
                             "and no REJECT")
        if continue_episodes and zone.needs_task_norms:
            raise ValueError("continue_episodes keeps no episode starts to score GRAD's per-task "
                             "norms from")
        self.env, self.teacher, self.net = env, teacher, net
        self.ppo_config, self.num_levels = ppo_config, num_levels
        self.learner = ppo.PPOLearner(net.apply, ppo_config)
        self.num_students = 2 if antagonist else 1
        self.zone, self.clip_regret = zone, clip_regret
        self.new_level_per_episode = new_level_per_episode
        self.continue_episodes = continue_episodes

    @property
    def steps_per_update(self) -> int:
        """Protagonist transitions collected per update (every one counts, rejected or not)."""
        return self.num_levels * self.ppo_config.num_steps

    def init(self, key: jax.Array) -> CurriculumState:
        student_key, teacher_key, run_key = jax.random.split(key, 3)
        obs = add_batch_axes(self.env.example_observation(), 1, 1)

        def new_student(k):
            return self.learner.init(k, self.net.init(k, obs, jnp.ones((1, 1), jnp.bool_)))

        students = jax.vmap(new_student)(jax.random.split(student_key, self.num_students))
        teacher = self.teacher.init(teacher_key)
        fields = dict(students=students, teacher=teacher, key=run_key,
                      update=jnp.zeros((), jnp.int32))
        if not self.continue_episodes:
            return CurriculumState(**fields)
        # The first rollout's start: K proposed levels, every episode starting.
        propose_key, reset_key = jax.random.split(jax.random.fold_in(run_key, 1))
        levels, _ = self.teacher.propose(propose_key, teacher, self.num_levels)
        obs, world = jax.vmap(self.env.reset_to_level)(
            jax.random.split(reset_key, self.num_levels), levels)
        start = rollout.RolloutEnd(obs=obs, state=world,
                                   resets=jnp.ones((self.num_levels,), jnp.bool_),
                                   carry=self.net.initial_carry(self.num_levels),
                                   value=jnp.zeros((self.num_levels,), jnp.float32))
        episodes = jax.tree_util.tree_map(
            lambda x: jnp.broadcast_to(x, (self.num_students,) + x.shape), start)
        return ContinuingState(**fields, episodes=episodes)

    def update(self, state: CurriculumState) -> tuple[CurriculumState, dict, Any]:
        """One round of Algorithm 1. Returns the new state, scalar metrics, and the levels."""
        key, propose_key, rollout_key, reject_key, student_key, teacher_key = jax.random.split(state.key, 6)
        k, s = self.num_levels, self.num_students
        students = state.students

        # Generate tasks (or, continuing episodes, play on the levels the last update left).
        next_level = (functools.partial(self.teacher.sample_level, state=state.teacher)
                      if self.new_level_per_episode else None)
        rollout_keys = jax.random.split(rollout_key, s)
        if self.continue_episodes:
            levels, proposal = student_at(state.episodes, PROTAGONIST).state.level, ()
            trajectories, ends = jax.vmap(
                lambda key, params, start: rollout.continue_on_tasks(
                    key, self.env, self.net.apply, params, start, self.ppo_config.num_steps,
                    next_level))(rollout_keys, students.params, state.episodes)
        else:
            levels, proposal = self.teacher.propose(propose_key, state.teacher, k)
            # Evaluate tasks: each student's rollouts on every level, and what each says.
            trajectories, ends = jax.vmap(
                lambda key, params: self._rollout(key, params, levels, next_level))(
                rollout_keys, students.params)
        scores, zone_metrics = self._score(trajectories, ends, state.protagonist.params)
        protagonist, antagonist = scores.protagonist, scores.antagonist

        everything = jnp.arange(k)
        indices = jnp.broadcast_to(everything, (s, k))
        train = jnp.ones((s,), jnp.bool_)
        # Whether the teacher trains: None when nothing can skip it (no masking in the program).
        teacher_indices, teacher_trained = everything, None
        teacher_mask = self.zone.teacher_mask(scores.accept, k)

        # REJECT: the protagonist (and the teacher) keep the tasks in the zone, refilled to K.
        if self.zone.reject:
            kept = self.zone.keep(reject_key, scores.accept)
            indices = indices.at[PROTAGONIST].set(kept.indices)
            train = train.at[PROTAGONIST].set(kept.trains)
            if s > 1 and self.zone.filter_antagonist:
                indices = indices.at[ANTAGONIST].set(kept.indices)
                train = train.at[ANTAGONIST].set(kept.trains)
            if self.zone.filter_teacher:
                teacher_indices, teacher_trained = kept.indices, kept.trains
                zone_metrics["zone/teacher_trained"] = kept.trains.astype(jnp.float32)

        # A replay teacher may keep the students off a batch (Robust PLR's new levels).
        gate = self.teacher.trains_student(proposal) if hasattr(self.teacher, "trains_student") else None
        if gate is not None:
            train = train & gate
        zone_metrics["zone/student_trained"] = train[PROTAGONIST].astype(jnp.float32)

        # Train the students (from the carried LSTM states where episodes continue).
        start_carries = state.episodes.carry if self.continue_episodes else None

        def train_students(_):
            return jax.vmap(self._train_student)(
                jax.random.split(student_key, s), students, trajectories, ends, indices,
                start_carries)

        if gate is None:
            new_students, ppo_metrics = train_students(None)
        else:
            # A real branch, so a batch the students skip costs no PPO pass (with one seed per
            # program: under the seeds' vmap a cond runs both branches).
            skipped = nan_like(jax.eval_shape(train_students, None)[1])
            new_students, ppo_metrics = jax.lax.cond(gate, train_students,
                                                     lambda _: (students, skipped), None)
        if self.zone.reject or gate is not None:
            students = tree.where(train, new_students, students)
            ppo_metrics = tree.where(train, ppo_metrics, nan_like(ppo_metrics))
        else:
            students = new_students

        if self.zone.grad_mode is not None and self.zone.grad_signal == "update":
            change = optax.global_norm(jax.tree_util.tree_map(
                jnp.subtract, student_at(students, PROTAGONIST).params, state.protagonist.params))
            scores = scores.replace(grad_norms=jnp.full((k,), change))
            zone_metrics["zone/update_norm"] = change

        # Train the teacher, with GRAD's reward (or level score) where it is on.
        scores = scores.replace(teacher_reward=self._teacher_reward(scores, proposal),
                                teacher_indices=teacher_indices, teacher_mask=teacher_mask)
        teacher, teacher_metrics = self.teacher.update(teacher_key, state.teacher, proposal, scores)
        if teacher_trained is not None:
            teacher = tree.where(teacher_trained, teacher, state.teacher)
            teacher_metrics = tree.where(teacher_trained, teacher_metrics, nan_like(teacher_metrics))

        metrics = {
            **student_metrics("student", protagonist),
            **{f"ppo/{name}": v[PROTAGONIST] for name, v in ppo_metrics.items()},
            **zone_metrics,
            **{f"teacher/{name}": v for name, v in self.env.task_metrics(levels).items()},
            **{f"teacher/{name}": v for name, v in teacher_metrics.items()},
        }
        if s > 1:
            metrics.update(student_metrics("antagonist", antagonist))
            metrics.update({f"antagonist/ppo/{name}": v[ANTAGONIST] for name, v in ppo_metrics.items()})
            metrics["teacher/regret"] = scores.regret.mean()
        state = state.replace(students=students, teacher=teacher, key=key, update=state.update + 1)
        if self.continue_episodes:
            state = state.replace(episodes=ends)
        return state, metrics, levels

    def _score(self, trajectories: rollout.Trajectory, ends: rollout.RolloutEnd, params
               ) -> tuple[TaskScores, dict]:
        """What the students' rollouts ((S, T, K) arrays, protagonist first) say about each of
        the K tasks: episode results, regret, value scores, GRAD's gradient norms (the
        protagonist's, at ``params``) and the difficulty criterion's mask. The criterion is
        evaluated REJECT or not, so the share it would reject is logged for every variant (the
        paper's Figure 5b). Returns the scores and the ZONE metrics."""
        s, k = trajectories.rewards.shape[0], trajectories.rewards.shape[2]
        stats = jax.vmap(rollout.episode_stats)(trajectories)
        protagonist = student_at(stats, PROTAGONIST)
        antagonist = student_at(stats, ANTAGONIST) if s > 1 else None
        trajectory, end = student_at(trajectories, PROTAGONIST), student_at(ends, PROTAGONIST)
        positive_value_loss, mean_value = value_scores(trajectory, end, self.ppo_config)
        scores = TaskScores(
            protagonist=protagonist, antagonist=antagonist,
            regret=(scores_lib.regret(protagonist, antagonist, self.clip_regret) if s > 1
                    else jnp.zeros((k,), jnp.float32)),
            positive_value_loss=positive_value_loss, mean_value=mean_value)

        metrics = {}
        # GRAD's scores: how far each task alone would move the protagonist.
        if self.zone.needs_task_norms:
            grad_norms, batch_grad_norm = self._grad_norms(params, trajectory, end)
            scores = scores.replace(grad_norms=grad_norms)
            metrics.update({"zone/grad_norm_mean": grad_norms.mean(),
                            "zone/grad_norm_max": grad_norms.max(),
                            "zone/batch_grad_norm": batch_grad_norm})
        if self.zone.criterion is not None:
            accept = self.zone.criterion(scores)
            scores = scores.replace(accept=accept)
            metrics["zone/rejection_rate"] = zpd.rejection_rate(accept)
        return scores, metrics

    def _grad_norms(self, params, trajectory, end) -> tuple[jax.Array, jax.Array]:
        """The per-task gradient norms of a (T, B) rollout. The per-task gradients of a batch
        are held at once, so a B larger than K is taken in batches of the largest size up to K
        that divides B, each normalised as an update's batch is. Returns ((B,), batch norm ())."""
        def one(chunk):
            part, part_end = chunk
            batch = ppo.make_batch(part, part_end, self.ppo_config)
            return scores_lib.gradient_norms(self._loss, params, batch, axis=1)

        b = trajectory.rewards.shape[1]
        k = max(d for d in range(1, min(b, self.num_levels) + 1) if b % d == 0)
        if b == k:  # an update's own batch: no loop around it (XLA's CPU loops run slower)
            return one((trajectory, end))

        def split(x, axis):
            x = jnp.moveaxis(x, axis, 0)
            return jnp.moveaxis(x.reshape((b // k, k) + x.shape[1:]), 1, axis + 1)

        chunks = (jax.tree_util.tree_map(lambda x: split(x, 1), trajectory),
                  jax.tree_util.tree_map(lambda x: split(x, 0), end))
        norms, batch_norms = jax.lax.map(one, chunks)
        return norms.reshape(b), batch_norms.mean()

    def _teacher_reward(self, scores: TaskScores, proposal) -> jax.Array:
        """What the teacher is paid per task: its own reward, combined with GRAD's gradient
        norms where GRAD is on."""
        return self.zone.teacher_reward(self.teacher.reward(scores, proposal), scores.grad_norms)

    # -- a teacher's own evaluation of candidate tasks (SFL), between updates -----------------

    @property
    def refresh_every(self) -> Optional[int]:
        """Updates between two ``refresh`` calls, for a teacher that scores candidate tasks of
        its own (SFL); None for the others."""
        return getattr(self.teacher, "refresh_every", None)

    def refresh(self, state: CurriculumState) -> tuple[CurriculumState, dict]:
        """The teacher's ``refresh(key, state, evaluate)``, where ``evaluate(key, levels (N,),
        num_steps, batch_size) -> TaskScores`` has the protagonist play ``num_steps`` on each
        level (episodes replayed, ``batch_size`` levels at a time) and scores them as an
        update scores its batch: episode results, GRAD's norms, the criterion, the teacher's
        reward (GRAD-combined) and mask. Nothing trains. Returns the state and the teacher's
        metrics."""
        key, refresh_key = jax.random.split(state.key)
        params = state.protagonist.params

        def evaluate(eval_key, levels, num_steps: int, batch_size: int) -> TaskScores:
            return self._evaluate(eval_key, params, levels, num_steps, batch_size)

        teacher, metrics = self.teacher.refresh(refresh_key, state.teacher, evaluate)
        return (state.replace(teacher=teacher, key=key),
                {f"teacher/{name}": v for name, v in metrics.items()})

    def _evaluate(self, key, params, levels, num_steps: int, batch_size: int) -> TaskScores:
        n = jax.tree_util.tree_leaves(levels)[0].shape[0]
        if n % batch_size:
            raise ValueError(f"{n} levels do not split into batches of {batch_size}")
        chunks = jax.tree_util.tree_map(
            lambda x: x.reshape((n // batch_size, batch_size) + x.shape[1:]), levels)

        def one(inputs):
            chunk_key, chunk = inputs
            trajectory, end = rollout.collect_on_tasks(
                chunk_key, self.env, self.net.apply, params, self.net.initial_carry(batch_size),
                chunk, num_steps)
            one_student = functools.partial(jax.tree_util.tree_map, lambda x: x[None])
            return self._score(one_student(trajectory), one_student(end), params)[0]

        scores = jax.lax.map(one, (jax.random.split(key, n // batch_size), chunks))
        scores = jax.tree_util.tree_map(lambda x: x.reshape((n,) + x.shape[2:]), scores)
        return scores.replace(teacher_reward=self._teacher_reward(scores, None),
                              teacher_mask=self.zone.teacher_mask(scores.accept, n))

    # -- the pieces, each for one student (vmapped over the students) ------------------------

    def _rollout(self, key, params, levels, next_level):
        return rollout.collect_on_tasks(key, self.env, self.net.apply, params,
                                        self.net.initial_carry(self.num_levels), levels,
                                        self.ppo_config.num_steps, next_level)

    def _loss(self, params, batch: ppo.Batch) -> jax.Array:
        return ppo.loss(params, self.net.apply, batch, self.ppo_config)[0]

    def _train_student(self, key, student: TrainState, trajectory, end, indices,
                       start_carry=None):
        trajectory = zpd.select(trajectory, indices, axis=1)
        end = zpd.select(end, indices, axis=0)
        if start_carry is None:
            return self.learner.update(key, student, trajectory, end)
        return self.learner.update(key, student, trajectory, end,
                                   start_carry=zpd.select(start_carry, indices, axis=0))

    def run(self, state: CurriculumState, num_updates: int):
        """``num_updates`` updates in one program (``run_updates``)."""
        return run_updates(self.update, state, num_updates)


def run_updates(update: Callable, state, num_updates: int):
    """``num_updates`` calls of ``update(state) -> (state, metrics, tasks)`` in one ``lax.scan``.
    Returns the state, the metrics stacked per update, and the tasks of the last update."""
    if num_updates == 1:
        # Measured on a 2-core CPU: the paper-sized update runs about 1.5x faster as a
        # program of its own than as the body of a scan, so a chunk of one skips the scan.
        state, metrics, tasks = update(state)
        return state, jax.tree_util.tree_map(lambda m: m[None], metrics), tasks

    def body(state, _):
        state, metrics, tasks = update(state)
        return state, (metrics, tasks)

    state, (metrics, tasks) = jax.lax.scan(body, state, None, length=num_updates)
    return state, metrics, jax.tree_util.tree_map(lambda x: x[-1], tasks)


def nan_like(metrics: dict) -> dict:
    """NaN for every metric: what a skipped learner reports (left out of the logs)."""
    return {name: jnp.full(jnp.shape(v), jnp.nan) for name, v in metrics.items()}


def student_metrics(prefix: str, stats: rollout.EpisodeStats) -> dict:
    """Return and solve rate over every episode a student finished in its rollouts."""
    episodes = stats.num_episodes.sum()
    safe = jnp.maximum(episodes, 1)
    return {
        f"{prefix}/return": jnp.where(episodes > 0,
                                      (stats.mean_return * stats.num_episodes).sum() / safe, jnp.nan),
        f"{prefix}/solve_rate": jnp.where(episodes > 0,
                                          (stats.solve_rate * stats.num_episodes).sum() / safe, jnp.nan),
        f"{prefix}/episodes": episodes,
    }
