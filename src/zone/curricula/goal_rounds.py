"""Algorithm 1 for Goal GAN on the continuous goal domains with a SAC student, as CuSP (Du et al.
2022, yuqingd/cusp: ``baselines.py`` ``play_goalgan``) runs it, and Goal GAN + REJECT. One update
is one of the reference's rounds, of two kinds:

- a **training round** every ``retrain_every`` rounds (the first included): the student plays one
  training episode on every goal of the current list, one after the other, learning as it goes
  (``zone.curricula.off_policy_goals.play``: an update before each step past the seed
  steps); then, from the second on, the goals evaluated since the last one are labelled (1
  where their mean success lies strictly inside (0.1, 0.9)), the GAN is trained on them, and
  a new list is proposed (``zone.teachers.domain_gan``: 200 generated goals and 100 of the
  last 500 proposed);
- an **evaluation round** otherwise: the list's goal number ``round % list length`` is played
  ``evaluations`` times (3, the paper's) with the student's sampled actions and no learning, and
  the mean success is recorded for its label.

The GAN is pretrained once, in ``init``, on the goal coordinates the first policy reaches over
``pretrain_states`` steps of episodes towards the reference's default goal (the origin),
as ``generate_initial_goals`` does; the first list is 500 generated goals. A goal proposed twice
in one list (an old goal drawn twice) is played once, as the reference's dictionary of goals
keeps one entry per goal.

**REJECT** (Goal GAN + REJECT): a training round plays only the goals labelled in the zone, each
other goal's place taken by one of them drawn with replacement, so the round plays as many
episodes as the list has goals; with none in the zone the round trains nothing
(``train_when_all_rejected``: all). The first training round, before any goal was evaluated,
plays the whole list in every variant. The GAN learns from the same labels in both variants.

Every step counts in ``env_steps``: training and evaluation episodes alike. A run of several
seeds (``vmap``) evaluates both kinds of round at every round (a ``lax.cond`` under ``vmap``
becomes a select): correct, but slow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
from flax import struct

from zone import zpd
from zone.curricula.off_policy_goals import RoundSnapshot, play
from zone.evaluate import run_episodes
from zone.learners import replay
from zone.learners.sac import SAC, SACState
from zone.teachers.domain_gan import DomainGAN, DomainGANState as GANState
from zone.teachers.goalgan import labels_from_rates


@dataclass(frozen=True)
class GoalRoundSettings:
    """evaluations: episodes per evaluation round (the paper's 3; the reference's default 1).
    retrain_every: rounds between training rounds. pretrain_states: the first policy's states
    the GAN is pretrained on. (REJECT's settings are the loop's ``zone``: its criterion on the
    goals' mean success, ``--reject.success-min/max``; the GAN's own labels keep 0.1 and 0.9.)"""

    evaluations: int = 3
    retrain_every: int = 500
    pretrain_states: int = 100_000


@struct.dataclass
class GoalRoundState:
    """The student (SAC state and buffer with a leading axis of 1, its learning steps (1,)),
    every step played (), the GAN, the goal list (N, d) with its playable slots (N,) and each
    goal's evaluations (their summed success rates and count, (N,))."""

    students: SACState
    buffers: replay.ReplayBuffer
    student_steps: jax.Array
    env_steps: jax.Array
    teacher: GANState
    goals: jax.Array
    playable: jax.Array
    success_sum: jax.Array
    evaluated: jax.Array
    key: jax.Array
    update: jax.Array

    @property
    def protagonist(self) -> SACState:
        return jax.tree_util.tree_map(lambda x: x[0], self.students)

    @property
    def steps_played(self) -> jax.Array:
        """Every step played so far (what ``env_steps`` counts)."""
        return self.env_steps


def first_copies(goals: jax.Array, valid: jax.Array) -> jax.Array:
    """(N,) bool: the valid goals (N, d) not equal to a valid goal in an earlier slot."""
    same = jnp.all(goals[:, None, :] == goals[None, :, :], axis=-1) & valid[None, :]
    earlier = jnp.tril(same, k=-1).any(axis=1)
    return valid & ~earlier


class GoalRoundCurriculum:
    """Binds a goal domain, CuSP's Goal GAN and a SAC student into the rounds; ``zone``
    (``zone.zpd.ZoneSettings``) is REJECT, with a criterion on the goals' mean success (the
    GAN learns from labels, so GRAD does not apply)."""

    def __init__(self, world, teacher: DomainGAN, sac: SAC,
                 settings: GoalRoundSettings = GoalRoundSettings(),
                 zone: zpd.ZoneSettings = zpd.ZoneSettings()):
        self.env, self.teacher, self.sac, self.settings = world, teacher, sac, settings
        self.zone = zone
        self.num_steps = world.max_steps
        self.num_goals = teacher.config.first_goals
        self.obs_dim = world.observation_space.shape[0]
        self.action_dim = world.action_space.shape[0]

    @property
    def steps_per_update(self) -> int:
        """An evaluation round's most steps (most rounds are evaluation rounds)."""
        return self.settings.evaluations * self.num_steps

    # -- set-up -------------------------------------------------------------------------------

    def init(self, key: jax.Array) -> GoalRoundState:
        """A fresh student, the GAN pretrained on the first policy's states, the first list."""
        student_key, teacher_key, states_key, pretrain_key, propose_key, run_key = \
            jax.random.split(key, 6)
        student = self.sac.init(student_key)
        teacher = self.teacher.init(teacher_key)
        visited = self.visited_states(states_key, student, self.settings.pretrain_states)
        teacher, _ = self.teacher.pretrain(pretrain_key, teacher, visited)
        teacher, goals, valid = self.teacher.propose(propose_key, teacher, jnp.bool_(True))
        buffer = replay.init(self.sac.config.replay_capacity, self.obs_dim, self.action_dim)
        zeros = jnp.zeros(self.num_goals)
        return GoalRoundState(
            students=jax.tree_util.tree_map(lambda x: x[None], student),
            buffers=jax.tree_util.tree_map(lambda x: x[None], buffer),
            student_steps=jnp.zeros(1, jnp.int32), env_steps=jnp.zeros((), jnp.int32),
            teacher=teacher, goals=goals, playable=first_copies(goals, valid),
            success_sum=zeros, evaluated=jnp.zeros(self.num_goals, jnp.int32),
            key=run_key, update=jnp.zeros((), jnp.int32))

    def visited_states(self, key: jax.Array, student: SACState, count: int) -> jax.Array:
        """(count, d): the goal coordinates the student's states reach over episodes of the
        horizon towards the origin, episode by episode (``generate_initial_goals``)."""
        episodes = max(1, math.ceil(count / self.num_steps))
        reset_key, loop_key = jax.random.split(key)
        goals = jnp.zeros((episodes, len(self.env.goal_low)), jnp.float32)
        obs, state = jax.vmap(self.env.reset_to_level)(jax.random.split(reset_key, episodes),
                                                       goals)

        def step(carry, step_key):
            obs, state = carry
            act_key, env_key = jax.random.split(step_key)
            action = self.sac.act(act_key, student, obs)
            obs, state, _, _, _ = jax.vmap(self.env.step)(jax.random.split(env_key, episodes),
                                                          state, action)
            return (obs, state), self.env.achieved(obs)

        _, reached = jax.lax.scan(step, (obs, state), jax.random.split(loop_key, self.num_steps))
        reached = reached.swapaxes(0, 1).reshape(-1, goals.shape[-1])
        return reached[:count]

    # -- one round ----------------------------------------------------------------------------

    def update(self, state: GoalRoundState):
        """One round (a training round every ``retrain_every``, else an evaluation round).
        Returns the new state, scalar metrics and a ``RoundSnapshot`` of the round's goal."""
        retrain = state.update % self.settings.retrain_every == 0
        return jax.lax.cond(retrain, self._training_round, self._evaluation_round, state)

    def _evaluation_round(self, state: GoalRoundState):
        key, play_key = jax.random.split(state.key)
        count = state.playable.sum()
        order = jnp.argsort(~state.playable, stable=True)
        index = order[state.update % jnp.maximum(count, 1)]
        goal = state.goals[index]
        episodes = self.settings.evaluations
        returns, solved, lengths = run_episodes(
            play_key, state.protagonist.actor_params, jnp.broadcast_to(goal, (episodes,) +
                                                                       goal.shape),
            None, apply_fn=self.sac.evaluation_apply, world=self.env, greedy=False)
        rate = solved.mean()
        state = state.replace(
            success_sum=state.success_sum.at[index].add(rate),
            evaluated=state.evaluated.at[index].add(1),
            env_steps=state.env_steps + lengths.sum(), key=key, update=state.update + 1)
        metrics = self._metrics(state, {"student/solve_rate": rate,
                                        "student/return": returns.mean(),
                                        "student/episode_length": lengths.mean()})
        in_zone = self._in_zone(rate)
        return state, metrics, self._snapshot(goal, in_zone, rate)

    def _training_round(self, state: GoalRoundState):
        key, reject_key, play_key, gan_key, propose_key = jax.random.split(state.key, 5)
        rates = state.success_sum / jnp.maximum(state.evaluated, 1)
        labelled = state.playable & (state.evaluated > 0)
        labels, _ = labels_from_rates(rates, valid=labelled)

        # REJECT: the list's goals in the zone, refilled to its length.
        indices = jnp.arange(self.num_goals)
        active = state.playable
        metrics = {}
        in_zone = labels
        if self.zone.reject:
            in_zone = self.zone.criterion(rates) & labelled
            kept = self.zone.keep(reject_key, in_zone, judged=labelled)
            indices = jnp.where(state.playable, kept.indices, indices)
            trains = ~labelled.any() | kept.trains   # nothing judged yet: the whole list
            active = state.playable & trains
            metrics["zone/student_trained"] = trains.astype(jnp.float32)

        # Train the student: one episode per goal, in the list's order.
        def episode(carry, inputs):
            students, buffers, steps, played = carry
            episode_key, goal, playing = inputs
            students, buffers, steps, episodes, learner = play(
                self.env, self.sac, episode_key, students, buffers, steps, goal[None],
                jnp.zeros(1, jnp.bool_), playing[None, None])
            stats = {"success": episodes.success[0, 0], "return": episodes.returns[0, 0],
                     "length": episodes.length[0, 0], "updates": learner["updates"][0]}
            return (students, buffers, steps, played + episodes.length.sum()), stats

        (students, buffers, steps, played), stats = jax.lax.scan(
            episode, (state.students, state.buffers, state.student_steps, state.env_steps),
            (jax.random.split(play_key, self.num_goals), state.goals[indices], active))
        episodes = active.sum()

        def mean(values):  # over the episodes played; NaN (not measured) when none was
            return jnp.where(episodes > 0, jnp.where(active, values, 0).sum()
                             / jnp.maximum(episodes, 1), jnp.nan)

        metrics.update({
            "student/solve_rate": mean(stats["success"].astype(jnp.float32)),
            "student/return": mean(stats["return"]),
            "student/episode_length": mean(stats["length"].astype(jnp.float32)),
            "learner/updates": stats["updates"].sum().astype(jnp.float32)})

        # Label, train the GAN and propose a new list (not after the first round).
        first = state.update == 0
        trained, gan_metrics = self.teacher.train(gan_key, state.teacher, state.goals, labels,
                                                  labelled)
        proposed, goals, valid = self.teacher.propose(propose_key, trained, jnp.bool_(False))
        keep = lambda new, old: jax.tree_util.tree_map(  # noqa: E731
            lambda a, b: jnp.where(first, b, a), new, old)
        teacher = keep(proposed, state.teacher)
        goals = jnp.where(first, state.goals, goals)
        playable = jnp.where(first, state.playable, first_copies(goals, valid))
        metrics["zone/rejection_rate"] = jnp.where(
            first, jnp.nan, zpd.rejection_rate(in_zone, judged=labelled))
        metrics.update({f"teacher/gan_{name}": jnp.where(first, jnp.nan, v)
                        for name, v in gan_metrics.items()})
        zeros = jnp.zeros(self.num_goals)
        state = state.replace(
            students=students, buffers=buffers, student_steps=steps, env_steps=played,
            teacher=teacher, goals=goals, playable=playable, success_sum=zeros,
            evaluated=jnp.zeros(self.num_goals, jnp.int32), key=key, update=state.update + 1)
        goal = state.goals[0]
        return state, self._metrics(state, metrics), self._snapshot(goal, jnp.bool_(False),
                                                                    jnp.nan)

    # -- the pieces ---------------------------------------------------------------------------

    METRICS = ("student/solve_rate", "student/return", "student/episode_length",
               "learner/updates", "zone/rejection_rate", "teacher/gan_discriminator_loss",
               "teacher/gan_generator_loss", "teacher/gan_labelled_goals",
               "teacher/gan_good_share")

    def _metrics(self, state: GoalRoundState, given: dict) -> dict:
        """Both kinds of round report the same metrics (NaN where a round has none)."""
        names = self.METRICS + (("zone/student_trained",) if self.zone.reject else ())
        metrics = {name: jnp.asarray(given.get(name, jnp.nan), jnp.float32) for name in names}
        metrics["env_steps"] = state.env_steps.astype(jnp.float32)
        metrics["teacher/goals"] = state.playable.sum().astype(jnp.float32)
        return metrics

    def _in_zone(self, rate: jax.Array) -> jax.Array:
        """Whether an evaluated goal's success is in the zone: REJECT's criterion where it is
        on, else the GAN's label rule (the pictures colour goals by it)."""
        if self.zone.reject:
            return self.zone.criterion(rate)
        return labels_from_rates(rate)[0]

    @staticmethod
    def _snapshot(goal: jax.Array, in_zone: jax.Array, rate: jax.Array) -> RoundSnapshot:
        return RoundSnapshot(goals=goal[None], regret=jnp.zeros(1), accept=in_zone[None],
                              protagonist_success=jnp.asarray(rate, jnp.float32)[None],
                              antagonist_success=jnp.full(1, jnp.nan))

    def run(self, state: GoalRoundState, num_updates: int):
        """``num_updates`` rounds in one program, every round's snapshot kept."""
        def body(state, _):
            state, metrics, snapshot = self.update(state)
            return state, (metrics, snapshot)

        state, (metrics, snapshots) = jax.lax.scan(body, state, None, length=num_updates)
        return state, metrics, snapshots


# The names before the layout's move, kept for one release.
DomainGoalGAN, DomainGANLoopSettings = GoalRoundCurriculum, GoalRoundSettings
DomainGoalGANState = GoalRoundState
