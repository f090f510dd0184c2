"""The replay teachers (PLR, Robust PLR, ACCEL, SFL) in the curriculum: Robust PLR's students
never learn from a new level, ACCEL's mutants stay within their edit count of the replayed
levels, GRAD enters the level scores, every teacher runs with every ZONE variant, and a run with
a full buffer resumes to the same metrics."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zone import scores as scores_lib, zpd
from zone.learners import ppo, rollout
from zone.curricula.on_policy import TaskScores
from zone.envs.maze.level import index
from zone.run.config import TrainConfig, replace_nested
from zone.run.files import MetricsLog
from zone.run.train import TIMING_FIELDS, RunInterrupted, Trainer, build_curriculum
from zone.teachers import level_buffer, registry
from zone.teachers.plr import MUTATE, NEW, REPLAY

REPLAY_TEACHERS = ("plr", "robust-plr", "accel", "sfl")
K = 4
# 5x5 mazes, 4 levels x 16 steps, LSTM 16; a buffer of 8 that replays once half full; SFL
# scoring 16 candidates of 16 steps every 2 updates and keeping 4. One PPO epoch: the unrolled
# epochs are most of an update's tracing time, and these checks are about the teachers.
SMALL = {"maze": {"height": 5, "width": 5, "max_steps": 12},
         "dr": {"num_walls": 3, "new_level_per_episode": False},
         "num_levels": K, "ppo": {"num_steps": 16, "epochs": 1}, "student": {"lstm_size": 16},
         "plr": {"capacity": 8, "min_fill": 0.5},
         "sfl": {"candidates": 16, "batch_size": 8, "rollout_steps": 16, "buffer_size": 4,
                 "refresh_every": 2},
         "eval": {"mazes": ("TrivialMaze",), "episodes": 4, "every": 4},
         "checkpoint_every": 2, "images_every": 100, "tensorboard": False}


def small(algo: str, zone: str = "none", **changes) -> TrainConfig:
    return replace_nested(TrainConfig(), {**SMALL, "algo": algo, "zone": zone, **changes})


def params_equal(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(jax.tree_util.tree_leaves(a),
                                                    jax.tree_util.tree_leaves(b)))


class RecordingLearner(ppo.PPOLearner):
    """PPO that notes every update it runs (a host callback inside the compiled update)."""

    def __init__(self, learner: ppo.PPOLearner, calls: list):
        super().__init__(learner.apply_fn, learner.config)
        self.calls = calls

    def update(self, key, state, trajectory, end, mask=None):
        jax.debug.callback(lambda: self.calls.append(1))
        return super().update(key, state, trajectory, end, mask)


@pytest.mark.parametrize("algo, robust", [("robust-plr", True), ("plr", False)])
def test_robust_plr_never_updates_on_a_new_level(algo, robust):
    curriculum = build_curriculum(small(algo))
    calls: list = []
    if robust:
        # A batch Robust PLR's students skip must cost no PPO pass: the learner's runs are
        # counted. (A program with a host callback is never cached, so PLR, whose students
        # train on every batch, reads that from its parameters alone.)
        curriculum.learner = RecordingLearner(curriculum.learner, calls)
    update = jax.jit(curriculum.update)
    state = curriculum.init(jax.random.PRNGKey(0))
    kinds = []
    for _ in range(10):
        before = len(calls)
        new_state, metrics, _ = update(state)
        jax.block_until_ready(new_state)
        replayed = bool(metrics["teacher/replayed"])
        moved = not params_equal(state.students.params, new_state.students.params)
        learned = len(calls) > before if robust else moved
        kinds.append(replayed)
        # Robust PLR: the learner runs, and the parameters move, exactly on replayed batches.
        assert learned == moved == (replayed or not robust)
        assert float(metrics["zone/student_trained"]) == float(replayed or not robust)
        state = new_state
    assert any(kinds) and not all(kinds), "both kinds of update should occur"


def test_accel_mutants_differ_from_their_parents_by_at_most_the_edit_count():
    edits = 2
    curriculum = build_curriculum(small("accel", plr={"capacity": 8, "min_fill": 0.5,
                                                      "num_edits": edits}))
    teacher, update = curriculum.teacher, jax.jit(curriculum.update)
    propose = jax.jit(teacher.propose, static_argnums=2)
    state = curriculum.init(jax.random.PRNGKey(1))
    previous_replayed, mutations_seen = False, 0
    for step in range(10):
        if previous_replayed:
            levels, proposal = propose(jax.random.PRNGKey(step), state.teacher, K)
            assert int(proposal.kind) == MUTATE
            parents = state.teacher.parents
            for i in range(K):
                child, parent = index(levels, i), index(parents, i)
                child.validate()
                walls = int((np.asarray(child.wall_map) != np.asarray(parent.wall_map)).sum())
                goal_moved = int(not np.array_equal(child.goal_pos, parent.goal_pos))
                assert walls + goal_moved <= edits
                np.testing.assert_array_equal(child.agent_pos, parent.agent_pos)
                assert int(child.agent_dir) == int(parent.agent_dir)
            mutations_seen += 1
        state, metrics, levels = update(state)
        # The update after a replay always plays mutants, and its students do not learn.
        assert bool(metrics["teacher/mutated"]) == previous_replayed
        if previous_replayed:
            assert float(metrics["zone/student_trained"]) == 0.0
        previous_replayed = bool(metrics["teacher/replayed"])
    assert mutations_seen >= 1


def hand_scores(grad_norms) -> TaskScores:
    stats = rollout.EpisodeStats(num_episodes=jnp.array([2, 1, 3, 1]),
                                 mean_return=jnp.array([0.5, 0.0, 0.9, 0.2]),
                                 max_return=jnp.array([0.8, 0.0, 0.95, 0.2]),
                                 solve_rate=jnp.array([0.5, 0.0, 1.0, 1.0]))
    return TaskScores(protagonist=stats, antagonist=None, regret=jnp.zeros(K),
                      positive_value_loss=jnp.array([0.1, 0.0, 0.3, 0.05]),
                      mean_value=jnp.array([0.4, 0.1, 0.7, 0.1]),
                      grad_norms=jnp.asarray(grad_norms))


@pytest.mark.parametrize("mode", ["add", "multiply"])
def test_grad_enters_the_level_score(mode):
    weight, g = 0.5, jnp.array([2.0, 1.0, 4.0, 3.0])
    curriculum = build_curriculum(small("robust-plr", "grad", grad={"mode": mode, "weight": weight}))
    teacher = curriculum.teacher
    state = teacher.init(jax.random.PRNGKey(0))
    levels, proposal = teacher.propose(jax.random.PRNGKey(1), state, K)
    assert int(proposal.kind) == NEW  # an empty buffer replays nothing
    scores = hand_scores(g)
    # MaxMC from this rollout's best returns (a new level has no history), then GRAD.
    maxmc = np.array([0.8 - 0.4, 0.0 - 0.1, 0.95 - 0.7, 0.2 - 0.1])
    expected = maxmc + weight * np.asarray(g) if mode == "add" else maxmc * np.asarray(g)
    reward = curriculum._teacher_reward(scores, proposal)
    np.testing.assert_allclose(reward, expected, rtol=1e-6)
    # The buffer ranks the levels by that combined score.
    scores = scores.replace(teacher_reward=reward, teacher_mask=jnp.ones(K, bool))
    state, _ = teacher.update(jax.random.PRNGKey(2), state, proposal, scores)
    assert int(state.buffer.size) == K
    np.testing.assert_allclose(state.buffer.scores[:K], expected, rtol=1e-6)
    # A level replayed later keeps its best return: MaxMC reads the buffer's, not the rollout's.
    replay = proposal.replace(kind=jnp.int32(REPLAY), best_return=jnp.array([1.0, 0.5, 0.0, 0.0]))
    replayed = np.asarray(teacher.reward(scores, replay))
    np.testing.assert_allclose(replayed, [1.0 - 0.4, 0.5 - 0.1, 0.95 - 0.7, 0.2 - 0.1], rtol=1e-6)


def test_reject_keeps_levels_outside_the_zone_out_of_the_buffer():
    teacher = build_curriculum(small("robust-plr", "reject")).teacher
    state = teacher.init(jax.random.PRNGKey(0))
    _, proposal = teacher.propose(jax.random.PRNGKey(1), state, K)
    scores = hand_scores(jnp.zeros(K))
    accept = zpd.in_range(scores.protagonist.solve_rate, 0.1, 0.9)
    scores = scores.replace(teacher_reward=jnp.array([0.3, 0.2, 0.1, 0.4]), teacher_mask=accept)
    state, _ = teacher.update(jax.random.PRNGKey(2), state, proposal, scores)
    # Only the first level's success rate (0.5) lies in the band.
    assert int(state.buffer.size) == 1
    assert float(state.buffer.scores[0]) == pytest.approx(0.3)
    assert int(level_buffer.find(state.buffer, index(proposal.levels, 0))) == 0


def test_sfl_keeps_the_most_learnable_candidates():
    curriculum = build_curriculum(small("sfl"))
    teacher = curriculum.teacher
    state = curriculum.init(jax.random.PRNGKey(0))
    evaluated = {}

    def evaluate(key, levels, num_steps, batch_size):
        # Hand-built success rates: candidate i solves i / 16 of its episodes.
        n = jax.tree_util.tree_leaves(levels)[0].shape[0]
        rate = jnp.arange(n) / n
        stats = rollout.EpisodeStats(num_episodes=jnp.ones(n, jnp.int32), mean_return=rate,
                                     max_return=rate, solve_rate=rate)
        scores = TaskScores(protagonist=stats, antagonist=None, regret=jnp.zeros(n))
        evaluated.update(n=n, steps=num_steps, batch=batch_size)
        return scores.replace(teacher_reward=teacher.reward(scores), teacher_mask=jnp.ones(n, bool))

    # Compiled, as the trainer runs a refresh (``evaluate`` records the sizes it is traced with).
    teacher_state, metrics = jax.jit(lambda key, teacher_state: teacher.refresh(
        key, teacher_state, evaluate))(jax.random.PRNGKey(1), state.teacher)
    assert evaluated == {"n": 16, "steps": 16, "batch": 8}
    # p(1 - p) is highest nearest p = 1/2: candidates 6..9 of 16 (p = 0.375 ... 0.5625).
    np.testing.assert_allclose(np.sort(np.asarray(teacher_state.scores)),
                               np.sort([p * (1 - p) for p in np.arange(6, 10) / 16]), rtol=1e-6)
    assert float(metrics["learnable_share"]) == pytest.approx(15 / 16)
    # Half of each update's levels come from the kept set.
    levels, _ = jax.jit(teacher.propose, static_argnums=2)(jax.random.PRNGKey(2), teacher_state, K)
    kept = [level_buffer_index(teacher_state.levels, index(levels, i)) for i in range(K)]
    assert all(j >= 0 for j in kept[:K // 2])


def level_buffer_index(levels, level) -> int:
    """Where ``level`` is among the stacked ``levels``, -1 if absent."""
    same = jax.tree_util.tree_map(lambda xs, x: (xs == x).reshape(xs.shape[0], -1).all(1),
                                  levels, level)
    found = np.asarray(jnp.stack(jax.tree_util.tree_leaves(same)).all(0))
    return int(np.argmax(found)) if found.any() else -1


def test_the_scores_library_on_hand_worked_values():
    np.testing.assert_allclose(scores_lib.learnability(jnp.array([0.0, 0.1, 0.5, 0.9, 1.0])),
                               [0.0, 0.09, 0.25, 0.09, 0.0], rtol=1e-6)
    # Learnability >= 0.09 exactly on REJECT's default success band [0.1, 0.9].
    p = np.linspace(0, 1, 101)
    np.testing.assert_array_equal(scores_lib.learnability(p) >= 0.09 - 1e-12, zpd.in_range(p, 0.1, 0.9))
    # Two tasks over 5 steps: the first finishes episodes at steps 2 and 5, the second none.
    values = jnp.array([[1.0, 2.0], [3.0, 2.0], [2.0, 2.0], [4.0, 2.0], [6.0, 8.0]])
    done = jnp.array([[0, 0], [1, 0], [0, 0], [0, 0], [1, 0]], bool)
    # Task 0: episodes (1, 3) and (2, 4, 6): time averages 2 and 4, mean 3. Task 1: all steps.
    np.testing.assert_allclose(scores_lib.episode_time_average(values, done), [3.0, 3.2])
    advantages = jnp.array([[0.5, -1.0], [-0.5, 1.0], [1.0, 1.0], [-2.0, 1.0], [0.5, 2.0]])
    # Task 0: episodes (0.5, 0) -> 0.25 and (1, 0, 0.5) -> 0.5: mean 0.375; task 1: 5 / 5.
    np.testing.assert_allclose(scores_lib.positive_value_loss(advantages, done), [0.375, 1.0])
    np.testing.assert_allclose(scores_lib.max_mc(jnp.array([1.0, 0.5]), jnp.array([0.25, 0.75])),
                               [0.75, -0.25])


def in_default_run(algo: str, zone: str) -> bool:
    """Every teacher with REJECT+GRAD (both halves' code), and SFL alone; the rest of the cross
    waits for `-m slow` (the suite's budget), its code run by default elsewhere: PLR, Robust PLR
    and ACCEL alone by ``test_robust_plr_never_updates_on_a_new_level`` and
    ``test_accel_mutants_differ_from_their_parents_by_at_most_the_edit_count`` (ten updates
    each), REJECT alone and GRAD alone by ``test_reject_keeps_levels_outside_the_zone_out_of_the_
    buffer`` and ``test_grad_enters_the_level_score`` on the teacher, and in the loop they share
    (``zone.curricula.on_policy``) by the maze's DR+REJECT run and PAIRED's GRAD wiring tests."""
    return zone == "reject+grad" or (algo, zone) == ("sfl", "none")


@pytest.mark.parametrize("algo, zone", [
    pytest.param(algo, zone, marks=[] if in_default_run(algo, zone) else [pytest.mark.slow])
    for algo, zone in itertools.product(REPLAY_TEACHERS, registry.ZONES)])
def test_every_replay_teacher_runs_with_every_zone_variant(algo, zone):
    curriculum = build_curriculum(small(algo, zone))
    state = curriculum.init(jax.random.PRNGKey(0))
    if curriculum.refresh_every:
        state, refreshed = jax.jit(curriculum.refresh)(state)
        assert float(refreshed["teacher/kept_valid"]) >= 0.0
    state, metrics, levels = curriculum.run(state, 3)
    assert int(state.update) == 3
    assert np.isfinite(np.asarray(metrics["student/episodes"])).all()
    assert ("zone/rejection_rate" in metrics) and (("zone/grad_norm_mean" in metrics) == ("grad" in zone))
    if algo != "sfl":
        assert 0 < int(state.teacher.buffer.size) <= 8 or "reject" in zone
    for leaf in jax.tree_util.tree_leaves(state):
        if jnp.issubdtype(leaf.dtype, jnp.floating):
            assert np.isfinite(np.asarray(leaf)).all()
    if (algo, zone) == ("accel", "reject+grad"):
        # Seeds in one program: the buffer is one more leaf of the vmapped state.
        states = jax.vmap(curriculum.init)(jax.random.split(jax.random.PRNGKey(1), 2))
        update = jax.jit(jax.vmap(curriculum.update))
        for _ in range(2):
            states, metrics, _ = update(states)
        buffers = states.teacher.buffer
        assert buffers.scores.shape == (2, 8) and np.isfinite(np.asarray(buffers.scores)).all()
        assert not np.array_equal(buffers.levels.wall_map[0], buffers.levels.wall_map[1])


class StopAfter:
    """Stands in for the signal handler: asks the trainer to stop once it has trained ``at``
    updates, as SIGTERM would."""

    signal_number = 15

    def __init__(self, trainer: Trainer, at: int):
        self.trainer, self.at = trainer, at

    @property
    def signal_name(self):
        return "SIGTERM" if int(self.trainer.state.update) >= self.at else None


def rows_without_timing(run_dir):
    return [{k: v for k, v in row.items() if k not in TIMING_FIELDS}
            for row in MetricsLog(run_dir / "metrics.jsonl").read()]


# SFL's case holds a refreshed set and a buffer; ACCEL's full buffer is the same checkpointed
# leaf, so it waits for `-m slow` (the suite's budget).
@pytest.mark.parametrize("algo", [pytest.param("accel", marks=pytest.mark.slow), "sfl"])
def test_a_run_with_a_full_buffer_resumes_to_identical_metrics(algo, tmp_path):
    """ACCEL's full buffer and SFL's refreshed set (a refresh is due at the update the run
    stops at) come back from a checkpoint exactly."""
    config = small(algo, "reject+grad", total_steps=K * 16 * 10, reject={"success_min": 0.0,
                                                                       "success_max": 1.0})
    whole = Trainer(config, tmp_path / "whole", progress=False)
    whole.run()
    if algo == "accel":
        assert int(whole.state.teacher.buffer.size) == 8  # full
    stopped = Trainer(config, tmp_path / "stopped", progress=False)
    with pytest.raises(RunInterrupted):
        stopped._train(StopAfter(stopped, 6))
    stopped.close()
    resumed = Trainer(config, tmp_path / "stopped", resume=True, progress=False)
    assert resumed.start_update == 6
    resumed.run()
    assert rows_without_timing(tmp_path / "stopped") == rows_without_timing(tmp_path / "whole")
