"""Algorithm 1 on the continuous goal domains (point mass, walker, reach, toss) with SAC students,
as CuSP (Du et al. 2022, yuqingd/cusp: ``cusp.py`` ``play_cusp``, ``agents/sac_trainer.py``
``generate_traj``) runs PAIRED there, with ZONE on it. One update is one of the reference's
rounds:

    propose K goals -> the antagonist and the protagonist each play one training episode per
    goal, learning as they go -> score each goal (regret; REJECT's difficulty) -> REJECT: the
    protagonist's episodes on rejected goals are kept out of its replay buffer -> train the
    teacher on the round's goals, paid regret (GRAD: times the protagonist's gradient norm)

The students learn online, as the reference's: each step of an episode takes one SAC update
(before the environment step, on a batch of the student's replay buffer) once the student has
taken more than ``num_seed_steps`` steps, then writes the step's transition to the buffer
(``not_done`` is 0 only where the goal was reached: the episode's end at the horizon is a cut,
bootstrapped). An episode runs until the goal is reached or the world's horizon. The two
students' episodes do not depend on each other within a round, so they run side by side (a
``vmap`` over the pair, protagonist first): the same numbers as the reference's antagonist-then-
protagonist order. With K goals the K episodes of a student run as one batch of environments and
each batch step takes one update (K = 1 is the reference's, one update per environment step).

Scores per goal: U = the discounted dense return of the episode (gamma of the students' SAC),
or its success (``utility``); regret = U_antagonist - U_protagonist, unclipped (the reference's)
unless the teacher clips it. REJECT's difficulty (``difficulty``, Appendix E's choice) is success
by default, as the paper uses here: a goal is in the zone when the protagonist's success is below
the antagonist's (success-regret > 0); ``return`` compares the discounted returns instead. The
criterion is evaluated in every variant, so the rejection rate is logged for PAIRED too.

What REJECT removes, exactly: the protagonist's transitions of a rejected goal's episode never
enter its replay buffer. The protagonist's episode transitions are therefore held back until the
round's verdict (in every REJECT variant; without REJECT they enter as they happen, as the
reference's), then the kept episodes are written, each rejected episode's place taken by a kept
episode drawn with replacement (REJECT's upsampling; with K = 1 there is nothing to draw from, so
a rejected round adds nothing). The updates themselves run during the episode as in every
variant, on the buffer as it was: REJECT changes the data, not the amount of learning. The
teacher learns only from the kept goals (``filter_teacher``, as on the maze). Every step the
students take counts in ``env_steps`` (the protagonist's steps), rejected ones included.

GRAD: the norm of the gradient of the protagonist's SAC actor and critic losses on each goal's
episode alone (``SAC.loss_gradient_norms``, the losses averaged over that episode's steps), at
the protagonist's parameters after its episode (the parameters that next learn from those
steps). The teacher's reward combines it with regret: ``multiply`` (regret x norm, the paper's
dense-reward form), ``add`` or ``grad_only``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Literal

import jax
import jax.numpy as jnp
from flax import struct

from zone import tree, zpd
from zone.learners import replay
from zone.learners.sac import SAC, SACState
from zone.teachers.goal_sac import GoalTeacher

PROTAGONIST, ANTAGONIST = 0, 1
NUM_STUDENTS = 2


@dataclass(frozen=True)
class OffPolicyGoalSettings:
    """The round's settings (see the module's docstring).

    num_goals: K, goals per round. difficulty: the measure whose regret REJECT's criterion
    reads (success or return). utility: U in regret (return: the discounted dense return, or
    success). REJECT's and GRAD's settings are the loop's ``zone``.
    """

    num_goals: int = 1
    difficulty: Literal["success", "return"] = "success"
    utility: Literal["return", "success"] = "return"


@struct.dataclass
class OffPolicyGoalState:
    """What a run carries between rounds: the students' SAC states and replay buffers (leading
    axis 2, protagonist first), each student's environment steps so far (2,), the teacher."""

    students: SACState
    buffers: replay.ReplayBuffer
    student_steps: jax.Array
    teacher: Any
    key: jax.Array
    update: jax.Array

    @property
    def protagonist(self) -> SACState:
        return jax.tree_util.tree_map(lambda x: x[PROTAGONIST], self.students)

    @property
    def steps_played(self) -> jax.Array:
        """The protagonist's steps so far (what ``env_steps`` counts), per seed when batched."""
        return self.student_steps[..., PROTAGONIST]


@struct.dataclass
class Episodes:
    """A student's K episodes of a round: every step's transition (T, K) (``alive`` (T, K): the
    step belongs to the episode), and per episode success, return, discounted return, length
    (K,)."""

    transitions: replay.Transition
    alive: jax.Array
    success: jax.Array
    returns: jax.Array
    discounted: jax.Array
    length: jax.Array


@struct.dataclass
class RoundSnapshot:
    """A round's goals (K, d), regret, REJECT's verdict and both students' success (K,)."""

    goals: jax.Array
    regret: jax.Array
    accept: jax.Array
    protagonist_success: jax.Array
    antagonist_success: jax.Array


def play(world, sac: SAC, key, students: SACState, buffers: replay.ReplayBuffer, steps, goals,
         holds, active=None):
    """S students' K episodes on ``goals`` (K, d), side by side (every argument but the goals
    with the students' leading axis S: 2 here, 1 for Goal GAN's single student). Each batch
    step: a student whose episodes are not all over, past its seed steps, takes an update;
    then the environments step and the transitions of live episodes join its buffer unless
    it ``holds`` them. ``active`` (S, K) bool: the episodes to play (the others are over
    before they start; default all). Returns (students, buffers, steps, ``Episodes`` and the
    updates' mean metrics, each with the leading axis S).

    The replay buffer stays out of the loop's carry: the round's transitions are kept in an
    episode store (T x K rows per student), an update samples the buffer as it would be with
    them written (``replay.sample_as_if_added``: the same slots, the same draws), and they are
    written once, after the loop. A loop that carried the buffer would, under a ``vmap`` over
    seeds, select between the old and the new buffer (millions of rows) at every step."""
    k, horizon, gamma = goals.shape[0], world.max_steps, sac.config.gamma
    batch_size, seed_steps = sac.config.batch_size, sac.config.num_seed_steps
    pair = steps.shape[0]
    rows = horizon * k
    obs_dim, action_dim = world.observation_space.shape[0], world.action_space.shape[0]
    reset_key, loop_key = jax.random.split(key)
    obs, env_state = jax.vmap(jax.vmap(world.reset_to_level), in_axes=(0, None))(
        split_grid(reset_key, pair, k), goals)
    act = jax.vmap(sac.act)
    learn = jax.vmap(sac.update)
    sample = jax.vmap(functools.partial(replay.sample_as_if_added, batch_size=batch_size))
    env_step = jax.vmap(jax.vmap(world.step))
    empty = replay.Transition(
        obs=jnp.zeros((pair, rows, obs_dim)), action=jnp.zeros((pair, rows, action_dim)),
        reward=jnp.zeros((pair, rows)), next_obs=jnp.zeros((pair, rows, obs_dim)),
        not_done=jnp.zeros((pair, rows)))
    no_order = jnp.zeros((pair, rows), jnp.int32)
    no_count = jnp.zeros(pair, jnp.int32)
    metric_shapes = jax.eval_shape(
        lambda: learn(jnp.stack([loop_key] * pair), students,
                      sample(jnp.stack([loop_key] * pair), buffers, empty, no_order,
                             no_count)))[1]
    metric_sums = jax.tree_util.tree_map(lambda m: jnp.zeros(m.shape, m.dtype), metric_shapes)

    def running(carry):
        t, alive = carry[0], carry[5]
        return (t < horizon) & alive.any()

    def step(carry):
        (t, students, steps, obs, env_state, alive, success, returns, discounted, length,
         stored, order, count, metric_sums, updates) = carry
        act_key, sample_key, update_key, env_key = jax.random.split(
            jax.random.fold_in(loop_key, t), 4)
        act_key, sample_key, update_key = (jax.random.split(x, pair)
                                           for x in (act_key, sample_key, update_key))
        action = act(act_key, students, obs)
        visible = jnp.where(holds, 0, count)
        learns = (alive.any(axis=1) & (steps > seed_steps)
                  & (buffers.size + visible > 0))
        learned, metrics = learn(update_key, students,
                                 sample(sample_key, buffers, stored, order, visible))
        students = tree.where(learns, learned, students)
        metric_sums = jax.tree_util.tree_map(
            lambda total, m: total + jnp.where(learns, m, 0.0), metric_sums, metrics)
        next_obs, env_state, reward, done, info = env_step(
            split_grid(env_key, pair, k), env_state, action)
        transition = replay.Transition(obs=obs, action=action, reward=reward,
                                       next_obs=next_obs,
                                       not_done=1.0 - info["solved"].astype(jnp.float32))
        # Step t's K transitions are rows t K .. t K + K - 1 of the store; the live ones join
        # the students' episode lists in order (as a buffer write would place them).
        stored = jax.tree_util.tree_map(
            lambda all_, x: jax.lax.dynamic_update_slice_in_dim(all_, x, t * k, axis=1),
            stored, transition)
        slots = count[:, None] + jnp.cumsum(alive, axis=1) - 1
        slots = jnp.where(alive, slots, rows)
        order = jax.vmap(lambda o, s, v: o.at[s].set(v, mode="drop"))(
            order, slots, jnp.broadcast_to(t * k + jnp.arange(k), (pair, k)))
        live = alive.astype(jnp.float32)
        return (t + 1, students, steps + alive.sum(axis=1, dtype=jnp.int32), next_obs,
                env_state, alive & ~done, success | (alive & info["solved"]),
                returns + live * reward, discounted + live * gamma ** t * reward,
                length + alive, stored, order, count + alive.sum(axis=1, dtype=jnp.int32),
                metric_sums, updates + learns)

    zeros = jnp.zeros((pair, k))
    alive = jnp.ones((pair, k), jnp.bool_) if active is None else active
    start = (jnp.zeros((), jnp.int32), students, steps, obs, env_state, alive,
             jnp.zeros((pair, k), jnp.bool_), zeros, zeros, jnp.zeros((pair, k), jnp.int32),
             empty, no_order, no_count, metric_sums, jnp.zeros(pair, jnp.int32))
    (_, students, steps, _, _, _, success, returns, discounted, length, stored, order, count,
     metric_sums, updates) = jax.lax.while_loop(running, step, start)
    # The round's transitions join the buffers of the students that do not hold them.
    in_order = jax.tree_util.tree_map(lambda x: jax.vmap(lambda a, o: a[o])(x, order), stored)
    written = (jnp.arange(rows)[None, :] < count[:, None]) & ~holds[:, None]
    buffers = jax.vmap(replay.add)(buffers, in_order, written)
    alive = jnp.arange(horizon)[None, :, None] < length[:, None, :]
    learner = {name: jnp.where(updates > 0, total / jnp.maximum(updates, 1), jnp.nan)
               for name, total in metric_sums.items()}
    learner["updates"] = updates.astype(jnp.float32)
    per_step = jax.tree_util.tree_map(
        lambda x: x.reshape((pair, horizon, k) + x.shape[2:]), stored)
    return (students, buffers, steps,
            Episodes(transitions=per_step, alive=alive, success=success, returns=returns,
                     discounted=discounted, length=length), learner)


def split_grid(key: jax.Array, rows: int, columns: int) -> jax.Array:
    """rows x columns independent keys, shaped (rows, columns, ...) (either kind of key)."""
    keys = jax.random.split(key, rows * columns)
    return keys.reshape((rows, columns) + keys.shape[1:])


class OffPolicyGoalCurriculum:
    """Binds a goal domain, the goal teacher and two SAC students into the round.

    Args:
        world: a domain of ``zone.envs.domains`` (``reset_to_level``, ``step``, ``max_steps``,
            ``goal_low``/``goal_high``; the goal is the observation's last d values and the rest
            is the state the teacher sees).
        teacher: ``zone.teachers.goal_sac.GoalTeacher``.
        sac: the students' ``SAC`` (both students share its settings).
        settings: ``OffPolicyGoalSettings``.
    """

    def __init__(self, world, teacher: GoalTeacher, sac: SAC,
                 settings: OffPolicyGoalSettings = OffPolicyGoalSettings(),
                 zone: zpd.ZoneSettings = zpd.ZoneSettings(criterion=zpd.positive_regret)):
        self.env, self.teacher, self.sac, self.settings = world, teacher, sac, settings
        self.zone = zone
        self.num_goals = settings.num_goals
        self.num_steps = world.max_steps
        self.goal_dim = len(world.goal_low)
        self.obs_dim = world.observation_space.shape[0]
        self.action_dim = world.action_space.shape[0]

    @property
    def steps_per_update(self) -> int:
        """The protagonist's most steps in a round (K x horizon); rounds that end early take
        fewer, and the logs count the steps taken."""
        return self.num_goals * self.num_steps

    # -- set-up -------------------------------------------------------------------------------

    def init(self, key: jax.Array) -> OffPolicyGoalState:
        """Fresh students (independent keys), empty buffers, a fresh teacher."""
        student_key, teacher_key, run_key = jax.random.split(key, 3)
        # One init per student, stacked (``SAC.init`` explains why not a vmap).
        students = [self.sac.init(k) for k in jax.random.split(student_key, NUM_STUDENTS)]
        buffer = replay.init(self.sac.config.replay_capacity, self.obs_dim, self.action_dim)
        return OffPolicyGoalState(
            students=jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *students),
            buffers=jax.tree_util.tree_map(lambda x: jnp.stack([x] * NUM_STUDENTS), buffer),
            student_steps=jnp.zeros(NUM_STUDENTS, jnp.int32),
            teacher=self.teacher.init(teacher_key),
            key=run_key, update=jnp.zeros((), jnp.int32))

    def initial_state(self, key: jax.Array) -> jax.Array:
        """The start's observation without the goal: what the teacher reads (state_dim,)."""
        obs, _ = self.env.reset_to_level(key, jnp.zeros(self.goal_dim, jnp.float32))
        return obs[:-self.goal_dim]

    # -- one round ----------------------------------------------------------------------------

    def update(self, state: OffPolicyGoalState):
        """One round. Returns the new state, scalar metrics and a ``RoundSnapshot``."""
        (key, start_key, propose_key, play_key, reject_key, grad_key,
         teacher_key) = jax.random.split(state.key, 7)
        s, k = self.settings, self.num_goals

        # Generate tasks.
        goals, proposal = self.teacher.propose(propose_key, state.teacher,
                                               self.initial_state(start_key), k)

        # The students play them, learning as they go; the protagonist's steps are held back
        # for REJECT's verdict.
        holds = jnp.array([self.zone.reject, False])
        students, buffers, steps, episodes, learner = play(
            self.env, self.sac, play_key, state.students, state.buffers, state.student_steps, goals, holds)
        mine = jax.tree_util.tree_map(lambda x: x[PROTAGONIST], episodes)
        theirs = jax.tree_util.tree_map(lambda x: x[ANTAGONIST], episodes)

        # Evaluate tasks: regret and REJECT's difficulty.
        regret = self._measure(theirs, s.utility) - self._measure(mine, s.utility)
        accept = self.zone.criterion(self._measure(theirs, s.difficulty)
                                     - self._measure(mine, s.difficulty))
        protagonist = jax.tree_util.tree_map(lambda x: x[PROTAGONIST], students)
        zone_metrics = {"zone/rejection_rate": zpd.rejection_rate(accept)}

        # REJECT: the protagonist learns only from the goals in the zone, refilled to K.
        if self.zone.reject:
            kept_buffer, kept = self._write_kept(self.zone.keep(reject_key, accept),
                                                 jax.tree_util.tree_map(
                                                     lambda x: x[PROTAGONIST], buffers), mine)
            buffers = jax.tree_util.tree_map(lambda all_, one: all_.at[PROTAGONIST].set(one),
                                             buffers, kept_buffer)
            zone_metrics["zone/kept_steps"] = kept

        # Train the teacher: regret, with GRAD the protagonist's gradient norms.
        norms = None
        if self.zone.needs_task_norms:
            norms = self.grad_norms(grad_key, protagonist, mine)
            zone_metrics["zone/grad_norm"] = norms.mean()
        reward = self.zone.teacher_reward(self.teacher.reward(regret), norms)
        teacher, teacher_metrics = self.teacher.update(teacher_key, state.teacher, proposal,
                                                       reward, self.zone.teacher_mask(accept, k))

        metrics = {
            "env_steps": steps[PROTAGONIST].astype(jnp.float32),
            **self._episode_metrics("student", mine),
            **self._episode_metrics("antagonist", theirs),
            **{f"learner/{name}": v[PROTAGONIST] for name, v in learner.items()},
            **zone_metrics,
            "teacher/regret": regret.mean(),
            "teacher/reward": reward.mean(),
            **{f"teacher/{name}": v for name, v in self.env.task_metrics(goals).items()},
            **{f"teacher/sac_{name}": v for name, v in teacher_metrics.items()},
        }
        state = OffPolicyGoalState(students=students, buffers=buffers, student_steps=steps,
                                      teacher=teacher, key=key, update=state.update + 1)
        return state, metrics, RoundSnapshot(goals=goals, regret=regret, accept=accept,
                                              protagonist_success=mine.success,
                                              antagonist_success=theirs.success)

    # -- the pieces ---------------------------------------------------------------------------

    @staticmethod
    def _measure(episodes: Episodes, measure: str) -> jax.Array:
        """Per goal (K,): the episode's success (0 or 1) or its discounted return."""
        if measure == "success":
            return episodes.success.astype(jnp.float32)
        return episodes.discounted

    @staticmethod
    def _write_kept(kept: zpd.Kept, buffer: replay.ReplayBuffer, episodes: Episodes):
        """REJECT: the protagonist's held episodes written to its buffer, the kept ones only,
        each rejected one's place taken by a kept one (with nothing kept: none, unless
        ``train_when_all_rejected``: all). Returns (buffer, the share of the round's steps
        written)."""
        chosen = zpd.select(episodes.transitions, kept.indices, axis=1)
        mask = jnp.take(episodes.alive, kept.indices, axis=1) & kept.trains
        flat = jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), chosen)
        buffer = replay.add(buffer, flat, mask=mask.reshape(-1))
        taken = jnp.maximum(episodes.alive.sum(), 1)
        return buffer, mask.sum() / taken

    def grad_norms(self, key, student: SACState, episodes: Episodes) -> jax.Array:
        """GRAD's per-goal norms (K,): the protagonist's actor and critic loss gradients on each
        goal's episode alone (``SAC.loss_gradient_norms`` on its steps)."""
        def one(episode_key, transitions, alive):
            task = jnp.where(alive, 0, 1)
            return self.sac.loss_gradient_norms(episode_key, student, transitions, task, 1)[0]

        per_goal = jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 0, 1), episodes.transitions)
        return jax.vmap(one)(jax.random.split(key, self.num_goals), per_goal,
                             episodes.alive.T)

    @staticmethod
    def _episode_metrics(prefix: str, episodes: Episodes) -> dict:
        return {f"{prefix}/return": episodes.returns.mean(),
                f"{prefix}/discounted_return": episodes.discounted.mean(),
                f"{prefix}/solve_rate": episodes.success.mean(),
                f"{prefix}/episode_length": episodes.length.mean()}

    def run(self, state: OffPolicyGoalState, num_updates: int):
        """``num_updates`` rounds in one program: the state, the metrics and the snapshots of
        every round, stacked (a round proposes few goals, and the pictures draw them all)."""
        if num_updates == 1:
            state, metrics, snapshot = self.update(state)
            return state, *jax.tree_util.tree_map(lambda x: x[None], (metrics, snapshot))

        def body(state, _):
            state, metrics, snapshot = self.update(state)
            return state, (metrics, snapshot)

        state, (metrics, snapshots) = jax.lax.scan(body, state, None, length=num_updates)
        return state, metrics, snapshots


# The names before the layout's move, kept for one release.
DomainCurriculum, DomainLoopSettings = OffPolicyGoalCurriculum, OffPolicyGoalSettings
DomainCurriculumState, DomainSnapshot = OffPolicyGoalState, RoundSnapshot
