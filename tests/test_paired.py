"""PAIRED with ZONE: regret from hand-built returns, REJECT on regret, how REJECT and GRAD are
wired into the curriculum (who trains on what, what the teacher is paid), the teacher learning
from its reward alone, every variant end to end through the Trainer, and config validation."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zone import zpd
from zone.curricula.on_policy import Curriculum, TaskScores, ZoneSettings, student_at
from zone.scores import regret
from zone.nets.maze import TeacherNetConfig
from zone.learners.ppo import PPOConfig
from zone.learners.rollout import EpisodeStats, Trajectory, episode_stats
from zone.run.config import TrainConfig, replace_nested
from zone.run.train import Trainer, build_curriculum
from zone.teachers.paired import PAIREDConfig, PAIREDTeacher

import variants

K = 4


def leaves_equal(a, b) -> bool:
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    assert len(la) == len(lb) and la
    return all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb))


def leaves_close(a, b) -> bool:
    """Equal up to float noise: for states from two differently compiled programs, which may
    round differently (~1e-9 here), where one PPO step moves parameters by ~1e-4."""
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    assert len(la) == len(lb) and la
    return all(np.allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-7)
               for x, y in zip(la, lb))


# -- 1: regret from hand-built returns -------------------------------------------------------


def trajectory(rewards, done):
    """A (T, B) trajectory with only what ``episode_stats`` reads filled in (the rest zeros)."""
    rewards = jnp.asarray(rewards, jnp.float32).T
    done = jnp.asarray(done, bool).T
    zeros = jnp.zeros(rewards.shape, jnp.float32)
    return Trajectory(obs=zeros, resets=jnp.zeros(rewards.shape, bool),
                      actions=jnp.zeros(rewards.shape, jnp.int32), log_probs=zeros, values=zeros,
                      rewards=rewards, done=done, truncated=jnp.zeros(rewards.shape, bool),
                      solved=done & (rewards > 0))


# Four levels (rows) of six steps (columns). A trailing unfinished episode never counts.
PROTAGONIST_REWARDS = [[0.1, 0.4, 0.0, 0.0, 0.3, 0.2],   # episodes 0.5, 0.3 (0.2 unfinished)
                       [0.0, 0.0, 0.2, 0.0, 0.0, 0.0],   # no episode finished
                       [0.0, 0.0, 0.5, 0.0, 0.0, 0.0],   # one episode 0.5
                       [0.7, 0.0, 0.0, 0.1, 0.0, 0.0]]   # episodes 0.7, 0.1
PROTAGONIST_DONE = [[0, 1, 0, 0, 1, 0], [0, 0, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0], [1, 0, 0, 1, 0, 0]]
ANTAGONIST_REWARDS = [[0.0, 0.8, 0.0, 0.0, 0.0, 0.3],    # episodes 0.8, 0.3
                      [0.6, 0.0, 0.0, 0.9, 0.0, 0.0],    # episodes 0.6, 0.9
                      [0.0, 0.0, 0.0, 0.0, 0.0, 0.4],    # no episode finished
                      [0.0, 0.2, 0.0, 0.0, 0.0, 0.0]]    # one episode 0.2
ANTAGONIST_DONE = [[0, 1, 0, 0, 0, 1], [1, 0, 0, 1, 0, 0], [0, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0]]
# By hand: protagonist means (0.5 + 0.3) / 2, 0 (none), 0.5, (0.7 + 0.1) / 2;
# antagonist bests 0.8, 0.9, 0 (none), 0.2.
P_MEAN = [0.4, 0.0, 0.5, 0.4]
A_MAX = [0.8, 0.9, 0.0, 0.2]
REGRET = [0.8 - 0.4, 0.9 - 0.0, 0.0 - 0.5, 0.2 - 0.4]


def test_regret_from_hand_built_returns():
    p = episode_stats(trajectory(PROTAGONIST_REWARDS, PROTAGONIST_DONE))
    a = episode_stats(trajectory(ANTAGONIST_REWARDS, ANTAGONIST_DONE))
    np.testing.assert_array_equal(p.num_episodes, [2, 0, 1, 2])
    np.testing.assert_array_equal(a.num_episodes, [2, 2, 0, 1])
    np.testing.assert_allclose(p.mean_return, P_MEAN, atol=1e-6)
    np.testing.assert_allclose(a.max_return, A_MAX, atol=1e-6)
    unclipped = np.asarray(regret(p, a, clip=False))
    np.testing.assert_allclose(unclipped, REGRET, atol=1e-6)
    assert unclipped[2] < 0 and unclipped[3] < 0
    np.testing.assert_allclose(regret(p, a, clip=True), np.maximum(REGRET, 0.0), atol=1e-6)
    np.testing.assert_allclose(regret(p, a), [0.4, 0.9, 0.0, 0.0], atol=1e-6)


def test_regret_is_zero_when_both_finish_nothing_and_antagonist_takes_its_best():
    none = episode_stats(trajectory([[0.0, 0.3, 0.0]], [[0, 0, 0]]))
    a = episode_stats(trajectory([[0.2, 0.0, 0.6]], [[1, 0, 1]]))   # 0.2, then 0.6
    assert float(regret(none, none, clip=False)[0]) == 0.0
    np.testing.assert_allclose(regret(none, a), [0.6], atol=1e-6)     # the best, not the mean
    np.testing.assert_allclose(regret(a, none, clip=False), [-0.4], atol=1e-6)


# -- 2: REJECT on PAIRED's criterion ---------------------------------------------------------


def test_reject_on_positive_regret():
    regrets = jnp.array([0.0, 0.3, -0.2, 0.5, 0.0, 0.1, 0.0, -1.0])
    accept = zpd.positive_regret(regrets)
    accepted = {1, 3, 5}
    np.testing.assert_array_equal(np.flatnonzero(np.asarray(accept)), sorted(accepted))
    tasks = {"regret": regrets, "id": jnp.arange(8) * 10}
    drawn_into_rejected = set()
    for seed in range(30):
        out, idx = zpd.reject(jax.random.PRNGKey(seed), tasks, accept)
        idx = np.asarray(idx)
        assert idx.shape == (8,)
        assert set(idx.tolist()) <= accepted                     # only accepted tasks
        assert accepted <= set(idx.tolist())                     # each at least once
        for slot in accepted:
            assert idx[slot] == slot                             # in its own slot
        np.testing.assert_array_equal(out["id"], idx * 10)
        assert np.all(np.asarray(out["regret"]) > 0)             # the kept batch is in the zone
        drawn_into_rejected |= set(idx[[0, 2, 4, 6, 7]].tolist())
    assert drawn_into_rejected == accepted                       # refills draw every accepted task

    none = zpd.positive_regret(jnp.array([0.0, -0.1, 0.0, -0.3]))
    out, idx = zpd.reject(jax.random.PRNGKey(0), jnp.arange(4), none)
    np.testing.assert_array_equal(idx, np.arange(4))
    np.testing.assert_array_equal(out, np.arange(4))
    assert float(zpd.rejection_rate(none)) == 1.0
    assert float(zpd.rejection_rate(accept)) == pytest.approx(5 / 8)


# -- 3, 4: REJECT and GRAD wired into a PAIRED curriculum -----------------------------------------


class RecordingTeacher:
    """A PAIRED teacher that reports, as metrics, exactly what its update was given."""

    def __init__(self, inner):
        self.inner = inner

    def init(self, key):
        return self.inner.init(key)

    def propose(self, key, state, n):
        return self.inner.propose(key, state, n)

    def reward(self, scores, proposal):
        return self.inner.reward(scores, proposal)

    def update(self, key, state, proposal, scores):
        state, metrics = self.inner.update(key, state, proposal, scores)
        return state, {**metrics, "seen_reward": scores.teacher_reward,
                       "seen_regret": scores.regret, "seen_grad": scores.grad_norms,
                       "seen_indices": scores.teacher_indices, "seen_accept": scores.accept,
                       "seen_p_mean": scores.protagonist.mean_return,
                       "seen_a_max": scores.antagonist.max_return}


GRAD_WEIGHT = 0.5


@pytest.fixture(scope="module")
def paired_parts():
    config = replace_nested(TrainConfig(), {
        "algo": "paired", "maze": {"height": 5, "width": 5, "max_steps": 12},
        "paired": {"num_walls": 3}, "student": {"lstm_size": 16}, "ppo": {"num_steps": 16, "epochs": 1}})
    base = build_curriculum(config)
    teacher = RecordingTeacher(PAIREDTeacher(5, 5, PAIREDConfig(
        num_walls=3, noise_dim=4, net=TeacherNetConfig(conv_filters=4, lstm_size=8, head_size=8),
        ppo=PPOConfig(epochs=1))))

    def program(filter_antagonist: bool, filter_teacher: bool, grad_signal: str = "task"):
        """update(state, mask): one PAIRED update whose REJECT criterion accepts ``mask``, with
        GRAD adding GRAD_WEIGHT * g to the regret; one compilation serves every mask."""
        def update(state, mask):
            zone = ZoneSettings(criterion=lambda scores: mask, reject=True,
                                filter_antagonist=filter_antagonist,
                                filter_teacher=filter_teacher, grad_mode="add",
                                grad_weight=GRAD_WEIGHT, grad_signal=grad_signal)
            return Curriculum(base.env, teacher, base.net, config.ppo, K, antagonist=True,
                              zone=zone).update(state)
        return jax.jit(update)

    plain = Curriculum(base.env, teacher, base.net, config.ppo, K, antagonist=True)
    state = plain.init(jax.random.PRNGKey(0))      # eager, as the Trainer does: its ops are cached
    return state, program(False, False), program(True, True), program(False, False, "update")


MASKS = {"first_two": jnp.arange(K) < 2, "none": jnp.zeros(K, bool),
         "all": jnp.ones(K, bool), "only_0": jnp.arange(K) == 0}


def test_reject_trains_protagonist_on_accepted_and_antagonist_on_everything(paired_parts):
    state, full, *_ = paired_parts
    out = {name: full(state, mask) for name, mask in MASKS.items()}
    prot = lambda s: s.protagonist.params
    anta = lambda s: student_at(s.students, 1).params

    new, metrics, _ = out["first_two"]
    assert float(metrics["zone/rejection_rate"]) == 0.5
    assert float(metrics["zone/student_trained"]) == 1.0
    assert not leaves_close(prot(new), prot(state))
    assert not leaves_close(anta(new), anta(state))
    np.testing.assert_array_equal(metrics["teacher/seen_accept"], [True, True, False, False])

    new, metrics, _ = out["none"]
    assert float(metrics["zone/rejection_rate"]) == 1.0
    assert float(metrics["zone/student_trained"]) == 0.0
    assert leaves_equal(student_at(new.students, 0), student_at(state.students, 0))
    assert not leaves_close(anta(new), anta(state))

    # The antagonist and the teacher see the full batch: what REJECT keeps changes nothing for
    # them (the same update with everything accepted), while the protagonist's batch differs.
    only0, everything = out["only_0"][0], out["all"][0]
    assert leaves_equal(anta(only0), anta(everything))
    assert leaves_equal(only0.teacher.params, everything.teacher.params)
    assert not leaves_close(prot(only0), prot(everything))
    for name in MASKS:
        np.testing.assert_array_equal(out[name][1]["teacher/seen_indices"], np.arange(K))


def test_reject_filters_antagonist_and_teacher_when_asked(paired_parts):
    state, full, filtered, _ = paired_parts
    new, metrics, _ = filtered(state, MASKS["none"])
    assert float(metrics["zone/student_trained"]) == 0.0
    assert leaves_equal(new.students, state.students)            # neither student trains
    # Algorithm 1 gives the teacher the filtered batch: with nothing accepted it has none, and
    # its update is skipped too, with no statistics logged for it.
    assert float(metrics["zone/teacher_trained"]) == 0.0
    assert leaves_equal(new.teacher, state.teacher)
    assert all(np.isnan(np.asarray(v, float)).all() for name, v in metrics.items()
               if name.startswith("teacher/ppo/"))

    # Only task 0 accepted: the refill is [0, 0, 0, 0], for the antagonist and the teacher too.
    new, metrics, _ = filtered(state, MASKS["only_0"])
    unfiltered, _, _ = full(state, MASKS["only_0"])
    np.testing.assert_array_equal(metrics["teacher/seen_indices"], [0, 0, 0, 0])
    assert not leaves_close(student_at(new.students, 1).params, student_at(state.students, 1).params)
    # (``filtered`` and ``full`` are two programs: compare them up to float noise.)
    assert not leaves_close(student_at(new.students, 1).params,
                            student_at(unfiltered.students, 1).params)
    assert not leaves_close(new.teacher.params, unfiltered.teacher.params)
    assert leaves_close(new.protagonist.params, unfiltered.protagonist.params)

    # Everything accepted: filtering changes nothing.
    a, _, _ = filtered(state, MASKS["all"])
    b, _, _ = full(state, MASKS["all"])
    assert leaves_close(a.students, b.students) and leaves_close(a.teacher, b.teacher)


def test_grad_add_pays_the_teacher_regret_plus_weighted_grad_norms(paired_parts):
    state, full, *_ = paired_parts
    saw_positive_regret = False
    for _ in range(6):
        state, metrics, _ = full(state, MASKS["first_two"])
        reward = np.asarray(metrics["teacher/seen_reward"])
        seen_regret = np.asarray(metrics["teacher/seen_regret"])
        grad = np.asarray(metrics["teacher/seen_grad"])
        by_hand = np.maximum(np.asarray(metrics["teacher/seen_a_max"])
                             - np.asarray(metrics["teacher/seen_p_mean"]), 0.0)
        np.testing.assert_allclose(seen_regret, by_hand, atol=1e-6)
        assert reward.shape == grad.shape == (K,)
        assert np.all(np.isfinite(grad)) and np.all(grad > 0)
        np.testing.assert_allclose(reward, seen_regret + GRAD_WEIGHT * grad, rtol=1e-6, atol=1e-7)
        assert not np.allclose(reward, seen_regret + grad)          # the weight is applied
        np.testing.assert_allclose(grad.mean(), float(metrics["zone/grad_norm_mean"]), rtol=1e-5)
        # The PAIRED teacher's own metric is the mean reward it trained on.
        np.testing.assert_allclose(float(metrics["teacher/reward"]), reward.mean(), rtol=1e-5)
        saw_positive_regret |= bool((seen_regret > 0).any())
    assert saw_positive_regret, "regret was 0 throughout: the regret term went untested"


def test_grad_update_signal_pays_the_norm_of_the_protagonists_parameter_change(paired_parts):
    state, *_, by_update = paired_parts
    for name in ("first_two", "none"):
        new, metrics, _ = by_update(state, MASKS[name])
        change = np.sqrt(sum(np.sum((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2)
                             for a, b in zip(jax.tree_util.tree_leaves(new.protagonist.params),
                                             jax.tree_util.tree_leaves(state.protagonist.params))))
        grad = np.asarray(metrics["teacher/seen_grad"])
        np.testing.assert_allclose(grad, np.full(K, change), rtol=1e-5, atol=1e-9)
        np.testing.assert_allclose(float(metrics["zone/update_norm"]), change, rtol=1e-5, atol=1e-9)
        np.testing.assert_allclose(np.asarray(metrics["teacher/seen_reward"]),
                                   np.asarray(metrics["teacher/seen_regret"]) + GRAD_WEIGHT * change,
                                   rtol=1e-6, atol=1e-7)
        if name == "none":      # nothing accepted: the protagonist did not move
            assert change == 0.0
        else:
            assert change > 0.0
            # the per-task norms are still logged for the diagnostics, and they differ per task
            assert float(metrics["zone/grad_norm_max"]) > float(metrics["zone/grad_norm_mean"])


def test_grad_update_signal_is_refused_where_it_has_no_update_to_read():
    with pytest.raises(ValueError, match="--grad.signal update applies to GRAD"):
        replace_nested(TrainConfig(), {"algo": "paired", "grad": {"signal": "update"}})
    with pytest.raises(ValueError, match="--grad.signal update"):
        replace_nested(TrainConfig(), {"algo": "plr", "zone": "grad", "grad": {"signal": "update"}})
    config = replace_nested(TrainConfig(), {"algo": "paired", "zone": "grad",
                                            "grad": {"signal": "update"}})
    assert build_curriculum(config).zone.grad_signal == "update"


# -- 5: the PAIRED teacher learns from the reward it is paid --------------------------------------


def test_paired_teacher_learns_to_put_the_goal_top_left():
    n, updates, probe = 32, 100, 256
    teacher = PAIREDTeacher(4, 4, PAIREDConfig(
        num_walls=3, noise_dim=4, net=TeacherNetConfig(conv_filters=4, lstm_size=8, head_size=8),
        ppo=PPOConfig(learning_rate=1e-3)))

    def top_left(levels):          # the 2 x 2 quadrant of the 4 x 4 interior: 4 of 16 cells
        return (levels.goal_pos[:, 0] < 2) & (levels.goal_pos[:, 1] < 2)

    @jax.jit
    def train_step(state, key, want_top_left):
        propose_key, update_key = jax.random.split(key)
        levels, proposal = teacher.propose(propose_key, state, n)
        hit = top_left(levels)
        reward = jnp.where(want_top_left, hit, ~hit).astype(jnp.float32)
        zeros = jnp.zeros((n,), jnp.float32)
        stats = EpisodeStats(zeros, zeros, zeros, zeros)
        scores = TaskScores(protagonist=stats, antagonist=stats, regret=zeros,
                            teacher_reward=reward, teacher_indices=jnp.arange(n))
        state, _ = teacher.update(update_key, state, proposal, scores)
        return state

    share = jax.jit(lambda state, key: top_left(teacher.propose(key, state, probe)[0]).mean())
    initial = jax.jit(teacher.init)(jax.random.PRNGKey(0))
    probe_key = jax.random.PRNGKey(99)
    before = float(share(initial, probe_key))
    assert 0.1 < before < 0.45                                   # about 4/16 by chance

    results = {}
    for want in (True, False):
        state = initial
        for key in jax.random.split(jax.random.PRNGKey(1), updates):
            state = train_step(state, key, want)
        results[want] = float(share(state, probe_key))
    assert results[True] > max(0.7, before + 0.3), (before, results)
    assert results[False] < before / 2, (before, results)        # paid the opposite: it avoids it


# -- 6: every variant end to end ---------------------------------------------------------------


VARIANTS = [("dr", "none"), ("dr", "reject"), ("paired", "none"), ("paired", "reject"),
            ("paired", "grad"), ("paired", "reject+grad"), ("grad-only", "none"),
            ("grad-only", "reject")]
# Run by another default case, so they wait for `-m slow` (the suite's budget): PAIRED+REJECT+GRAD
# runs both halves' code, GRAD-only+REJECT runs GRAD-only's.
COVERED_ELSEWHERE = {("paired", "reject"), ("paired", "grad"), ("grad-only", "none")}
UPDATES = 2


@pytest.mark.parametrize("algo,zone", [
    pytest.param(a, z, id=f"{a}+{z}", marks=[pytest.mark.slow] if (a, z) in COVERED_ELSEWHERE else [])
    for a, z in VARIANTS])
def test_variant_end_to_end(algo, zone, tmp_path):
    # The suite's tiny run of the variant (``variants.tiny``), whose programs the other files'
    # runs of it share.
    config = variants.tiny(variants.Variant(algo, "maze", zone), UPDATES)
    run_dir = tmp_path / "run"
    Trainer(config, run_dir, progress=False).run()
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [row["update"] for row in rows] == list(range(1, UPDATES + 1))
    paired = algo != "dr"
    for row in rows:
        # The criterion's rejection rate, REJECT or not; DR with a new level per episode has none.
        if paired or zone != "none":
            assert 0.0 <= row["zone/rejection_rate"] <= 1.0
        else:
            assert "zone/rejection_rate" not in row
        if paired:   # computed by default for a learning teacher (DR: only with --grad.log-norms on)
            mean, top, batch = row["zone/grad_norm_mean"], row["zone/grad_norm_max"], row["zone/batch_grad_norm"]
            assert all(np.isfinite(v) and v > 0 for v in (mean, top, batch))
            assert top >= mean * (1 - 1e-6)
        else:
            assert "zone/grad_norm_mean" not in row
        assert 0.0 <= row["teacher/wall_fraction"] <= 1.0
        assert 0.0 <= row["teacher/solvable_fraction"] <= 1.0
        assert 0.0 <= row["student/return"] <= 1.0               # every level ends an episode
        if paired:
            assert row["teacher/regret"] >= 0.0
            assert 0.0 <= row["antagonist/return"] <= 1.0
            # What the teacher was paid (its own metric: the mean reward it trained on). With
            # REJECT it trains on the accepted tasks only (Algorithm 1), each paid more than 0,
            # and not at all when none is accepted.
            if "reject" in zone:
                assert ("teacher/reward" in row) == (row["zone/teacher_trained"] == 1.0)
                assert row.get("teacher/reward", 1.0) > 0.0
                continue
            if algo == "grad-only":
                expected = mean
            elif "grad" in zone:
                expected = row["teacher/regret"] + config.grad.weight * mean
            else:
                expected = row["teacher/regret"]
            assert row["teacher/reward"] == pytest.approx(expected, rel=1e-5, abs=1e-6)
        else:
            assert "teacher/regret" not in row and "antagonist/return" not in row
            assert "teacher/reward" not in row
    assert 0.0 <= rows[-1]["eval/TrivialMaze/solve_rate"] <= 1.0
    saved = json.loads((run_dir / "config.json").read_text())
    assert saved["algo"] == algo and saved["zone"] == zone


@pytest.mark.parametrize("algo,zone", VARIANTS, ids=[f"{a}+{z}" for a, z in VARIANTS])
def test_config_wires_students_teacher_and_zone(algo, zone):
    """What each variant's curriculum is made of (no compilation): the students, the teacher,
    GRAD's mode and REJECT's criterion, applied to hand-built scores."""
    from zone.teachers.dr import DomainRandomisation
    config = replace_nested(TrainConfig(), {"algo": algo, "zone": zone, "grad": {"weight": 0.25},
                                            "maze": {"height": 5, "width": 5},
                                            "paired": {"num_walls": 3},
                                            "dr": {"num_walls": 3, "new_level_per_episode": False}})
    curriculum = build_curriculum(config)
    paired = algo != "dr"
    assert curriculum.num_students == (2 if paired else 1)
    assert isinstance(curriculum.teacher, PAIREDTeacher if paired else DomainRandomisation)
    expected_mode = {"grad-only": "grad_only"}.get(algo, "add" if "grad" in zone else None)
    assert curriculum.zone.grad_mode == expected_mode
    assert curriculum.zone.grad_weight == 0.25
    assert curriculum.zone.reject == ("reject" in zone)
    # The criterion is there with or without REJECT (its rejection rate is logged).
    means = jnp.array([0.5, 0.05, 0.95, 0.1])
    success = jnp.array([0.5, 0.05, 1.0, 0.1])
    stats = EpisodeStats(jnp.ones(4), means, means, success)
    scores = TaskScores(protagonist=stats, antagonist=stats if paired else None,
                        regret=jnp.array([0.0, 0.2, -0.1, 0.3]))
    accept = np.asarray(curriculum.zone.criterion(scores))
    # PAIRED's criterion is regret > 0; DR's is the protagonist's success rate in [0.1, 0.9].
    expected = [False, True, False, True] if paired else [True, False, False, True]
    np.testing.assert_array_equal(accept, expected)


# -- 7: config validation ---------------------------------------------------------------------


@pytest.mark.parametrize("algo,zone", [("dr", "grad"), ("dr", "reject+grad"),
                                       ("grad-only", "grad"), ("grad-only", "reject+grad")])
def test_zone_choices_that_do_not_apply_are_refused(algo, zone):
    with pytest.raises(ValueError, match="choose one of none, reject$") as info:
        TrainConfig(algo=algo, zone=zone)
    assert f"--zone {zone}" in str(info.value) and f"--algo {algo}" in str(info.value)


def test_unknown_algo_is_refused():
    with pytest.raises(ValueError, match="--algo must be one of dr, paired, grad-only"):
        TrainConfig(algo="goal-gan")


@pytest.mark.parametrize("algo,zone,variant,reject,grad", [
    ("paired", "reject+grad", "paired+reject+grad", True, True),
    ("paired", "grad", "paired+grad", False, True),
    ("paired", "none", "paired", False, False),
    ("dr", "none", "dr", False, False),
    ("dr", "reject", "dr+reject", True, False),
    ("grad-only", "reject", "grad-only+reject", True, True),
    ("grad-only", "none", "grad-only", False, True),
])
def test_variant_names(algo, zone, variant, reject, grad):
    from zone.teachers.dr import DRConfig
    config = TrainConfig(algo=algo, zone=zone, dr=DRConfig(new_level_per_episode=False))
    assert config.variant == variant
    assert config.uses_reject == reject and config.uses_grad == grad
