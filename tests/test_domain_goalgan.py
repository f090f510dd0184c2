"""Goal GAN on the goal domains as CuSP runs it (zone.teachers.domain_gan,
zone.curricula.goal_rounds): the GAN's box, FIFO and proposals, its full-batch training, the rounds (evaluation rounds cycle
through the list, training rounds label and retrain), REJECT's training list, and the variants
end to end with resume."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zone.curricula.goal_rounds import GoalRoundCurriculum, GoalRoundSettings, first_copies
from zone.envs.domains.point_mass import PointMassDomain
from zone.learners.sac import SAC, SACConfig
from zone.run.config import preset, replace_nested
from zone.run.files import MetricsLog
from zone.run.train import TIMING_FIELDS, Trainer, build_curriculum
from zone.teachers.domain_gan import DomainGAN, DomainGANConfig
from zone.zpd import ZoneSettings, strictly_inside

import variants

LOW, HIGH = (-1.0, 0.5), (10.0, 1.3)
SMALL = DomainGANConfig(gan_iterations=30, first_goals=10, new_goals=4, old_goals=3, fifo_size=12)


@functools.lru_cache(maxsize=None)
def jitted(cur, name: str):
    """``jax.jit`` of a curriculum's method, once per curriculum (the tests share them)."""
    return jax.jit(getattr(cur, name))



def test_the_generator_spans_the_box_by_its_half_width():
    gan = DomainGAN(SMALL, LOW, HIGH)
    state = gan.init(jax.random.PRNGKey(0))
    corners = jnp.asarray([LOW, HIGH, [4.5, 0.9]])
    np.testing.assert_allclose(gan.normalise(state, corners), [[-1, -1], [1, 1], [0, 0]],
                               atol=1e-6)
    np.testing.assert_allclose(gan.to_goals(state, gan.normalise(state, corners)), corners,
                               rtol=1e-6)
    goals = gan.generated(jax.random.PRNGKey(1), state, 500)
    assert np.all(goals >= np.asarray(LOW)) and np.all(goals <= np.asarray(HIGH))


def test_proposals_and_the_fifo_of_past_goals():
    gan = DomainGAN(SMALL, LOW, HIGH)
    state = gan.init(jax.random.PRNGKey(0))
    state, first, valid = gan.propose(jax.random.PRNGKey(1), state, jnp.bool_(True))
    assert int(valid.sum()) == 10 and int(state.fifo_count) == 10
    np.testing.assert_array_equal(state.fifo[:10], first)
    state, later, valid = gan.propose(jax.random.PRNGKey(2), state, jnp.bool_(False))
    assert valid.tolist() == [True] * 7 + [False] * 3
    # The old goals come from the FIFO; the new proposal enters at its front, the rest shifts.
    for goal in np.asarray(later[4:7]):
        assert any(np.array_equal(goal, past) for past in np.asarray(first))
    np.testing.assert_array_equal(state.fifo[:7], later[:7])
    np.testing.assert_array_equal(state.fifo[7:12], first[:5])
    assert int(state.fifo_count) == 12


def test_full_batch_training_separates_good_from_bad_goals():
    config = DomainGANConfig(gan_iterations=300)
    gan = DomainGAN(config, (-1.0, -1.0), (1.0, 1.0))
    state = gan.init(jax.random.PRNGKey(0))
    goals = jax.random.uniform(jax.random.PRNGKey(1), (200, 2), minval=-1, maxval=1)
    labels = goals[:, 0] > 0
    valid = jnp.arange(200) < 150
    trained, metrics = jax.jit(gan.train)(jax.random.PRNGKey(2), state, goals, labels, valid)
    scores = gan.discriminator.apply(trained.discriminator_params, gan.normalise(trained, goals))
    assert float(scores[:150][labels[:150]].mean()) > float(scores[:150][~labels[:150]].mean()) + 0.5
    assert float(metrics["labelled_goals"]) == 150
    assert float(metrics["good_share"]) == pytest.approx(float(labels[:150].mean()))


def test_a_goal_drawn_twice_is_played_once():
    goals = jnp.asarray([[0.0, 1.0], [2.0, 3.0], [0.0, 1.0], [4.0, 5.0], [2.0, 3.0]])
    valid = jnp.asarray([True, True, True, True, False])
    assert first_copies(goals, valid).tolist() == [True, True, False, True, False]


@functools.lru_cache(maxsize=None)
def loop(reject=False, evaluations=2, every=4):
    """A tiny loop, built once per settings so that its compiled functions are shared."""
    world = PointMassDomain(horizon=10)
    sac = SAC(6, 2, SACConfig(hidden=(16, 16), batch_size=8, replay_capacity=2000,
                              num_seed_steps=5))
    gan = DomainGAN(SMALL, world.goal_low, world.goal_high)
    zone = ZoneSettings(criterion=lambda rates: strictly_inside(rates, 0.1, 0.9), reject=reject)
    return GoalRoundCurriculum(world, gan, sac, GoalRoundSettings(
        evaluations=evaluations, retrain_every=every, pretrain_states=40), zone)


def test_evaluation_rounds_cycle_through_the_list_and_training_rounds_relabel():
    cur = loop()
    state = jitted(cur, "init")(jax.random.PRNGKey(0))
    update = jitted(cur, "update")
    state, metrics, snapshot = update(state)          # round 0: trains on the whole list
    assert int(state.evaluated.sum()) == 0 and float(metrics["learner/updates"]) > 0
    playable = np.asarray(state.playable)
    order = np.argsort(~playable, kind="stable")
    for round_number in (1, 2, 3):
        before, sums = np.asarray(state.evaluated), np.asarray(state.success_sum)
        state, metrics, snapshot = update(state)
        index = order[round_number % playable.sum()]
        np.testing.assert_array_equal(snapshot.goals[0], state.goals[index])
        assert (np.asarray(state.evaluated) - before).tolist() == [
            int(i == index) for i in range(len(before))]
        assert float(state.success_sum[index] - sums[index]) == pytest.approx(
            float(snapshot.protagonist_success[0]))
        assert np.isnan(float(metrics["learner/updates"]))   # evaluation rounds do not learn
    goals_before = np.asarray(state.goals)
    state, metrics, _ = update(state)                 # round 4: label, retrain, new list
    assert int(state.evaluated.sum()) == 0
    assert not np.array_equal(np.asarray(state.goals), goals_before)
    assert float(metrics["teacher/gan_labelled_goals"]) == 3


def test_reject_trains_only_on_the_goals_in_the_zone():
    cur = loop(reject=True, evaluations=3, every=3)
    state = jitted(cur, "init")(jax.random.PRNGKey(1))
    update = jitted(cur, "update")
    for _ in range(3):
        state, _, _ = update(state)
    # Mark one goal in the zone by hand, the others outside it.
    rates = np.zeros(cur.num_goals)
    index = int(np.argmax(np.asarray(state.playable)))
    rates[index] = 0.5
    state = state.replace(success_sum=jnp.asarray(rates, jnp.float32),
                          evaluated=jnp.asarray(np.asarray(state.playable), jnp.int32))
    chosen = np.asarray(state.goals[index])
    labelled = int(np.asarray(state.playable).sum())
    size_before = int(state.buffers.size[0])
    state, metrics, _ = update(state)
    added = np.asarray(state.buffers.obs[0, size_before:int(state.buffers.size[0]), -2:])
    # Every episode of the round played the one goal in the zone.
    assert len(added) > 0
    np.testing.assert_allclose(added, np.broadcast_to(chosen, added.shape))
    assert float(metrics["zone/rejection_rate"]) == pytest.approx(1 - 1 / labelled)
    assert float(metrics["zone/student_trained"]) == 1.0


def tiny(zone="none"):
    """The suite's tiny Goal GAN run on the point mass, 5 rounds (``variants.tiny``: the
    programs the other files' runs of the variant compile)."""
    return variants.tiny(variants.Variant("goalgan", "point-mass", zone), 5)


def rows_of(path):
    return [{k: v for k, v in row.items() if k not in TIMING_FIELDS}
            for row in MetricsLog(path / "metrics.jsonl").read()]


def test_the_paper_preset_is_the_references_goal_gan():
    config = preset("paper", "goalgan", "toss")
    cur = build_curriculum(config)
    assert isinstance(cur, GoalRoundCurriculum)
    assert (cur.settings.evaluations, cur.settings.retrain_every,
            cur.settings.pretrain_states) == (3, 500, 100_000)
    assert cur.teacher.config == DomainGANConfig()
    assert (config.rounds, config.eval.every) == (10_000, 10)


@pytest.mark.parametrize("zone", ["none", "reject"])
def test_goal_gan_trains_end_to_end_and_resumes(tmp_path, zone):
    config = tiny(zone)
    Trainer(config, tmp_path / "whole", progress=False).run()
    rows = rows_of(tmp_path / "whole")
    assert [row["update"] for row in rows] == [1, 2, 3, 4, 5]
    assert "eval/ood/success" in rows[1] and "teacher/gan_generator_loss" in rows[3]
    Trainer(replace_nested(config, {"rounds": 2}), tmp_path / "cut", progress=False).run()
    Trainer(config, tmp_path / "cut", resume=True, progress=False).run()
    assert rows_of(tmp_path / "cut") == rows
