"""PAIRED with SAC students on the goal domains (zone.curricula.off_policy_goals): what REJECT
keeps out of the protagonist's replay buffer, the students' episodes and returns recomputed from their
transitions, GRAD's product, both difficulty measures, the teacher's box and buffer, every
variant end to end at a tiny size, determinism and resume."""

import dataclasses
import functools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zone.curricula.off_policy_goals import (ANTAGONIST, PROTAGONIST, OffPolicyGoalCurriculum,
                                             OffPolicyGoalSettings, Episodes, play)
from zone.envs.domains.point_mass import PointMassDomain
from zone.learners import replay
from zone.learners.sac import SAC, SACConfig
from zone.run.config import preset, replace_nested
from zone.run.files import CHECKPOINT_NAME, MetricsLog
from zone.run.train import TIMING_FIELDS, Trainer, build_curriculum, updates_for
from zone.teachers.goal_sac import GoalTeacher, GoalTeacherConfig
from zone.zpd import ZoneSettings, positive_regret

import variants

ZONE_FIELDS = [f.name for f in dataclasses.fields(ZoneSettings)]

HORIZON, GOALS = 12, 3
TINY_SAC = SACConfig(hidden=(16, 16), batch_size=8, replay_capacity=500, num_seed_steps=10)
TINY_TEACHER = GoalTeacherConfig(sac=SACConfig(hidden=(16, 16), batch_size=4),
                                 buffer_capacity=50, updates_per_round=3)


@functools.lru_cache(maxsize=None)
def jitted(cur, name: str):
    """``jax.jit`` of a curriculum's method, once per curriculum (the tests share them)."""
    return jax.jit(getattr(cur, name))



def curriculum(**settings) -> OffPolicyGoalCurriculum:
    return _curriculum(tuple(sorted(settings.items())))


@functools.lru_cache(maxsize=None)
def _curriculum(settings: tuple) -> OffPolicyGoalCurriculum:
    """Built once per settings, so that the tests share its compiled functions."""
    settings = dict(settings)
    zone = {k: settings.pop(k) for k in ZONE_FIELDS if k in settings}
    world = PointMassDomain(horizon=HORIZON)
    teacher = GoalTeacher(TINY_TEACHER, 4, world.goal_low, world.goal_high)
    sac = SAC(6, 2, TINY_SAC)
    return OffPolicyGoalCurriculum(world, teacher, sac,
                                   OffPolicyGoalSettings(num_goals=GOALS, **settings),
                                   ZoneSettings(criterion=positive_regret, **zone))


def rounds(cur, n, seed=0):
    state = jitted(cur, "init")(jax.random.PRNGKey(seed))
    update = jitted(cur, "update")
    out = []
    for _ in range(n):
        state, metrics, snapshot = update(state)
        out.append((jax.device_get(metrics), jax.device_get(snapshot)))
    return state, out


def test_without_reject_every_step_enters_its_students_buffer_as_it_happens():
    # GRAD's one-goal curriculum (below): how the teacher is paid does not touch the buffers.
    cur = grad_curriculum("multiply")
    state, out = rounds(cur, 3)
    steps = np.asarray(state.student_steps)
    assert steps[PROTAGONIST] == out[-1][0]["env_steps"]
    np.testing.assert_array_equal(np.asarray(state.buffers.size), steps)
    # Past the seed steps each batch step of a live episode took one update.
    assert out[-1][0]["learner/updates"] > 0


def test_the_episodes_returns_and_success_follow_from_their_transitions():
    cur = curriculum()
    state = jitted(cur, "init")(jax.random.PRNGKey(3))
    goals = jnp.asarray([[0.01, 0.0], [0.2, -0.2], [0.0, 0.03]])
    _, _, steps, episodes, _ = jax.jit(play, static_argnums=(0, 1))(
        cur.env, cur.sac, jax.random.PRNGKey(4), state.students, state.buffers,
        state.student_steps, goals, jnp.array([False, False]))
    episodes = jax.device_get(episodes)
    gamma = TINY_SAC.gamma
    for student in (PROTAGONIST, ANTAGONIST):
        alive = episodes.alive[student]
        rewards = episodes.transitions.reward[student] * alive
        np.testing.assert_allclose(episodes.returns[student], rewards.sum(0), rtol=1e-5)
        discounts = gamma ** np.arange(HORIZON)[:, None]
        np.testing.assert_allclose(episodes.discounted[student], (discounts * rewards).sum(0),
                                   rtol=1e-5)
        np.testing.assert_array_equal(episodes.length[student], alive.sum(0))
        # An episode ends where its goal is reached: its last live step is the terminal one.
        not_done = episodes.transitions.not_done[student]
        for k in range(GOALS):
            length = episodes.length[student][k]
            solved = episodes.success[student][k]
            assert solved == (not_done[length - 1, k] == 0)
            assert solved or length == HORIZON
            assert np.all(not_done[:length - 1, k] == 1)
    assert int(steps.sum()) == int(episodes.length.sum())


def held_episodes(lengths):
    """A protagonist's K episodes whose transitions are numbered: reward = 100 k + t."""
    t = np.arange(HORIZON)[:, None]
    k = np.arange(len(lengths))[None, :]
    rewards = (100 * k + t).astype(np.float32)
    shape = rewards.shape
    transitions = replay.Transition(obs=jnp.zeros(shape + (6,)), action=jnp.zeros(shape + (2,)),
                                    reward=jnp.asarray(rewards), next_obs=jnp.zeros(shape + (6,)),
                                    not_done=jnp.ones(shape))
    alive = jnp.asarray(t < np.asarray(lengths)[None, :])
    zeros = jnp.zeros(len(lengths))
    return Episodes(transitions=transitions, alive=alive, success=zeros > 0, returns=zeros,
                    discounted=zeros, length=jnp.asarray(lengths))


@pytest.mark.parametrize("accept, expect", [
    ([True, False, False], {0: 3}),       # the kept episode fills every rejected place
    ([True, True, True], {0: 1, 1: 1, 2: 1}),
    ([False, False, False], {}),          # nothing kept: nothing written
])
def test_reject_writes_only_the_kept_episodes_upsampled(accept, expect):
    cur = curriculum(reject=True)
    lengths = [5, 7, 4]
    buffer, kept = cur._write_kept(cur.zone.keep(jax.random.PRNGKey(0), jnp.asarray(accept)),
                                   replay.init(100, 6, 2), held_episodes(lengths))
    episode = np.asarray(buffer.reward[:int(buffer.size)]).astype(int) // 100
    written = {int(k): int(np.sum(episode == k)) // lengths[k] for k in np.unique(episode)}
    assert written == expect
    assert float(kept) == pytest.approx(sum(lengths[k] * n for k, n in expect.items())
                                        / sum(lengths))


def test_with_nothing_kept_train_when_all_rejected_writes_the_round():
    cur = curriculum(reject=True, train_when_all_rejected=True)
    buffer, _ = cur._write_kept(cur.zone.keep(jax.random.PRNGKey(0), jnp.zeros(3, bool)),
                                replay.init(100, 6, 2), held_episodes([5, 7, 4]))
    assert int(buffer.size) == 16


def test_reject_holds_the_protagonists_steps_and_writes_the_kept_ones():
    cur = curriculum(reject=True)
    state = jitted(cur, "init")(jax.random.PRNGKey(0))
    update = jitted(cur, "update")
    written = 0
    for _ in range(4):
        before = int(state.buffers.size[PROTAGONIST])
        state, metrics, snapshot = update(state)
        # The antagonist writes every step; the protagonist only the kept episodes, upsampled.
        assert int(state.buffers.size[ANTAGONIST]) == int(state.student_steps[ANTAGONIST])
        added = int(state.buffers.size[PROTAGONIST]) - before
        if not snapshot.accept.any():
            assert added == 0
        written += added
        accept = np.asarray(snapshot.accept)
        expected = accept == (np.asarray(snapshot.antagonist_success, float)
                              > np.asarray(snapshot.protagonist_success, float))
        assert expected.all()
    assert written <= GOALS * HORIZON * 4


def test_the_return_difficulty_compares_discounted_returns():
    episodes = held_episodes([3, 3])
    better = dataclasses.replace(episodes, discounted=jnp.asarray([-1.0, -5.0]),
                                 success=jnp.asarray([True, False]))
    assert OffPolicyGoalCurriculum._measure(better, "return").tolist() == [-1.0, -5.0]
    assert OffPolicyGoalCurriculum._measure(better, "success").tolist() == [1.0, 0.0]


@functools.lru_cache(maxsize=None)
def grad_curriculum(mode: str) -> OffPolicyGoalCurriculum:
    """One goal a round (its teacher reward is then the product itself, not a mean of them)."""
    return OffPolicyGoalCurriculum(*[getattr(curriculum(), n) for n in ("env", "teacher", "sac")],
                                   OffPolicyGoalSettings(num_goals=1),
                                   ZoneSettings(criterion=positive_regret, grad_mode=mode))


@pytest.mark.parametrize("mode", ["multiply", "grad_only"])
def test_grad_pays_the_teacher_regret_times_the_gradient_norm(mode):
    cur = grad_curriculum(mode)
    _, out = rounds(cur, 2)
    for metrics, _ in out:
        expected = (metrics["teacher/regret"] * metrics["zone/grad_norm"] if mode == "multiply"
                    else metrics["zone/grad_norm"])
        assert metrics["teacher/reward"] == pytest.approx(expected, rel=1e-5)
        assert metrics["zone/grad_norm"] > 0


def test_the_gradient_norms_ignore_steps_after_an_episode_ended():
    cur = curriculum()
    state = jitted(cur, "init")(jax.random.PRNGKey(0))
    student = jax.tree_util.tree_map(lambda x: x[PROTAGONIST], state.students)
    episodes = held_episodes([5, 12, 1])
    episodes = dataclasses.replace(episodes, transitions=dataclasses.replace(
        episodes.transitions, obs=jax.random.normal(jax.random.PRNGKey(1), (HORIZON, 3, 6))))
    garbage = jnp.where(episodes.alive[..., None], episodes.transitions.obs, 1e3)
    changed = dataclasses.replace(episodes, transitions=dataclasses.replace(
        episodes.transitions, obs=garbage))
    # Jitted: run eagerly, the per-goal gradients' every operation compiles on its own.
    grad_norms = jax.jit(cur.grad_norms)
    norms = grad_norms(jax.random.PRNGKey(2), student, episodes)
    np.testing.assert_allclose(norms, grad_norms(jax.random.PRNGKey(2), student, changed),
                               rtol=1e-5)
    assert np.all(np.asarray(norms) > 0)


def test_the_teacher_proposes_inside_its_box_and_keeps_only_the_kept_goals():
    world = PointMassDomain()
    low, high = (-1.0, 0.5), (10.0, 1.3)   # an asymmetric box, as the walker's
    settings = dataclasses.replace(TINY_TEACHER, buffer_capacity=300)
    teacher = GoalTeacher(settings, 4, low, high)
    state = teacher.init(jax.random.PRNGKey(0))
    goals, proposal = teacher.propose(jax.random.PRNGKey(1), state, jnp.zeros(4), 256)
    goals = np.asarray(goals)
    assert np.all(goals >= np.asarray(low)) and np.all(goals <= np.asarray(high))
    assert goals[:, 0].max() - goals[:, 0].min() > 1.0    # spread over the box, not squeezed
    assert proposal.obs.shape == (256, 4 + settings.noise_dim)
    keep = jnp.arange(256) % 4 == 0
    new_state, metrics = teacher.update(jax.random.PRNGKey(2), state, proposal,
                                        jnp.ones(256), keep)
    assert int(new_state.buffer.size) == 64
    assert np.all(np.asarray(new_state.buffer.not_done[:64]) == 0)   # one-step episodes
    assert int(new_state.sac.step) == TINY_TEACHER.updates_per_round
    bootstrapping = GoalTeacher(dataclasses.replace(settings, bootstrap=True), 4, low, high)
    boot_state, _ = bootstrapping.update(jax.random.PRNGKey(2), state, proposal, jnp.ones(256),
                                         keep)
    assert np.all(np.asarray(boot_state.buffer.not_done[:64]) == 1)
    assert world.goal_low == (-0.25, -0.25)


def test_the_teacher_clips_regret_only_when_asked():
    regret = jnp.asarray([-1.0, 0.5])
    plain = GoalTeacher(TINY_TEACHER, 4, (-1.0, -1.0), (1.0, 1.0))
    clipped = GoalTeacher(dataclasses.replace(TINY_TEACHER, clip_regret=True), 4, (-1.0, -1.0),
                          (1.0, 1.0))
    assert plain.reward(regret).tolist() == [-1.0, 0.5]
    assert clipped.reward(regret).tolist() == [0.0, 0.5]


# -- end to end through the trainer --------------------------------------------------------------


def tiny(algo="paired", zone="none", **domains):
    """The suite's tiny run of ``algo`` on the point mass, 4 rounds (``variants.tiny``: the
    programs the other files' runs of the variant compile), with ``domains`` settings."""
    config = variants.tiny(variants.Variant(algo, "point-mass", zone), 4)
    return replace_nested(config, {"domains": domains}) if domains else config


def rows_of(path):
    return [{k: v for k, v in row.items() if k not in TIMING_FIELDS}
            for row in MetricsLog(path / "metrics.jsonl").read()]


def test_the_paper_preset_is_the_references_round():
    config = preset("paper", "paired", "walker")
    assert (config.num_levels, config.rounds, config.eval.every, config.domains.eval_episodes,
            config.domains.difficulty, config.domains.utility) == (1, 10_000, 10, 10, "success",
                                                                   "return")
    assert config.sac == SACConfig()
    assert config.goal_teacher == GoalTeacherConfig()
    assert not config.goal_teacher.clip_regret
    assert updates_for(config) == 10_000
    assert build_curriculum(config).num_steps == 999


@pytest.mark.parametrize("name", ["paper", "cpu"])
def test_grad_multiplies_on_the_dense_domains_and_adds_on_the_maze(name):
    # The paper's Section 4: with dense rewards the teacher is paid regret x gradient norm.
    for world in ("point-mass", "walker", "reach", "toss"):
        config = replace_nested(preset(name, "paired", world), {"zone": "grad"})
        assert build_curriculum(config).zone.grad_mode == "multiply"
    assert preset(name, "paired").grad.mode == "add"


@pytest.mark.parametrize("algo, zone, domains", [
    ("paired", "none", {}),
    # REJECT reads the other difficulty and utility (the defaults run in REJECT+GRAD's run,
    # whose programs the resume tests share).
    ("paired", "reject", {"difficulty": "return", "utility": "success"}),
    # GRAD alone is in REJECT+GRAD's run (below), so it waits for `-m slow` (the suite's budget).
    pytest.param("paired", "grad", {}, marks=pytest.mark.slow),
    ("paired", "reject+grad", {}),
    ("grad-only", "none", {}),
])
def test_every_variant_trains_end_to_end(tmp_path, algo, zone, domains):
    result = Trainer(tiny(algo, zone, **domains), tmp_path, progress=False).run()
    check_whole_run(tmp_path, result, zone)


def check_whole_run(tmp_path, result, zone):
    """A tiny run's rows, evaluations, goals and pictures, as ``tiny`` sets them."""
    rows = rows_of(tmp_path)
    assert [row["update"] for row in rows] == [1, 2, 3, 4]
    assert all(0.0 <= result[f"eval/{group}/{m}"] <= 1.0 or m == "return"
               for group in ("ood", "in") for m in ("success", "return"))
    assert "eval/ood/success" in rows[1] and "eval/in/success" in rows[3]
    assert rows[-1]["env_steps"] >= rows[0]["env_steps"] > 0
    assert "zone/rejection_rate" in rows[0]
    assert ("zone/kept_steps" in rows[0]) == ("reject" in zone)
    goals = [json.loads(line) for line in (tmp_path / "goals.jsonl").read_text().splitlines()]
    assert [g["update"] for g in goals] == [1, 2, 3, 4] and len(goals[0]["goals"]) == 2
    assert (tmp_path / "images" / "goals_0000004.png").exists()


@pytest.fixture(scope="module")
def reject_grad_run(tmp_path_factory):
    """PAIRED+REJECT+GRAD's tiny run, whole (the programs the resume matrix's run compiles):
    (its folder, its final metrics). Tests read it, and write only eval.json beside it."""
    run_dir = tmp_path_factory.mktemp("reject-grad")
    return run_dir, Trainer(tiny("paired", "reject+grad"), run_dir, progress=False).run()


def test_a_whole_run_writes_its_rows_evaluations_goals_and_pictures(reject_grad_run):
    check_whole_run(*reject_grad_run, "reject+grad")


def test_the_eval_command_scores_the_last_checkpoint_of_a_domain_run(reject_grad_run):
    from zone import cli

    run_dir, _ = reject_grad_run
    assert cli.main(["eval", str(run_dir), "--episodes", "1"]) == 0
    scored = json.loads((run_dir / "eval.json").read_text())
    assert scored["update"] == 4
    assert all(0.0 <= scored[f"eval/{group}/success"] <= 1.0 for group in ("ood", "in"))


def test_a_run_is_deterministic_and_resumes_to_the_same_numbers(reject_grad_run, tmp_path):
    config = tiny("paired", "reject+grad")
    whole, _ = reject_grad_run
    Trainer(replace_nested(config, {"rounds": 2}), tmp_path / "cut", progress=False).run()
    assert (tmp_path / "cut" / CHECKPOINT_NAME).exists()
    Trainer(config, tmp_path / "cut", resume=True, progress=False).run()
    assert rows_of(whole) == rows_of(tmp_path / "cut")
    Trainer(config, tmp_path / "again", progress=False).run()
    assert rows_of(whole) == rows_of(tmp_path / "again")


def test_seeds_in_one_program_match_the_seeds_trained_alone(tmp_path):
    config = replace_nested(tiny("paired", "reject+grad"), {"rounds": 2})
    Trainer(config, tmp_path / "both", progress=False, seeds=(0, 1)).run()
    Trainer(replace_nested(config, {"seed": 1}), tmp_path / "one", progress=False).run()
    together, alone = rows_of(tmp_path / "both" / "seed_1"), rows_of(tmp_path / "one")
    assert [row["update"] for row in together] == [row["update"] for row in alone]
    for mine, theirs in zip(together, alone):
        assert mine.keys() == theirs.keys()
        for name in mine:
            assert mine[name] == pytest.approx(theirs[name], rel=1e-4, abs=1e-5), name
