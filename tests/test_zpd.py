"""ZONE's pure pieces: REJECT's refill, the criteria, per-task gradient norms, GRAD's rewards."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from zone import scores, zpd
from zone.learners import ppo, rollout
from zone.run.config import TrainConfig, replace_nested
from zone.run.train import build_curriculum

from variants import Variant, tiny


@pytest.mark.parametrize("seed", range(20))
def test_refill_keeps_accepted_and_only_uses_accepted(seed):
    key = jax.random.PRNGKey(seed)
    accept = jax.random.bernoulli(key, 0.4, (16,)).at[seed % 16].set(True)
    indices = np.asarray(zpd.refill_indices(jax.random.fold_in(key, 1), accept))
    accepted = set(np.flatnonzero(np.asarray(accept)))
    assert indices.shape == (16,)
    assert set(indices) <= accepted                      # only accepted tasks appear
    assert accepted <= set(indices)                      # every accepted task appears
    for slot in accepted:                                # and keeps its own slot
        assert indices[slot] == slot


def test_refill_when_nothing_or_everything_is_accepted():
    key = jax.random.PRNGKey(0)
    np.testing.assert_array_equal(zpd.refill_indices(key, jnp.zeros(8, bool)), np.arange(8))
    np.testing.assert_array_equal(zpd.refill_indices(key, jnp.ones(8, bool)), np.arange(8))


def test_reject_moves_whole_tasks_along_any_axis():
    tasks = {"a": jnp.arange(5.0), "b": jnp.arange(15.0).reshape(3, 5)}
    accept = jnp.array([False, True, False, False, True])
    out, idx = zpd.reject(jax.random.PRNGKey(3), {"a": tasks["a"]}, accept)
    out_b, idx_b = zpd.reject(jax.random.PRNGKey(3), {"b": tasks["b"]}, accept, axis=1)
    np.testing.assert_array_equal(idx, idx_b)
    np.testing.assert_array_equal(out["a"], np.asarray(tasks["a"])[np.asarray(idx)])
    np.testing.assert_array_equal(out_b["b"], np.asarray(tasks["b"])[:, np.asarray(idx)])
    assert float(zpd.rejection_rate(accept)) == pytest.approx(0.6)


def test_criteria():
    np.testing.assert_array_equal(zpd.positive_regret(jnp.array([0.0, 0.2, -0.1])), [False, True, False])
    np.testing.assert_array_equal(zpd.in_range(jnp.array([0.05, 0.1, 0.5, 0.9, 0.95]), 0.1, 0.9),
                                  [False, True, True, True, False])


def test_goal_gans_band_excludes_its_ends_and_each_loop_has_its_criterion():
    rates = jnp.array([0.1, 0.2, 0.9, 0.5])
    np.testing.assert_array_equal(zpd.strictly_inside(rates, 0.1, 0.9), [False, True, False, True])
    band = zpd.RejectConfig(success_min=0.2, success_max=0.6)
    for loop in ("goal_lists", "goal_rounds"):
        np.testing.assert_array_equal(zpd.criterion(band, loop)(rates), [False, False, False, True])
    np.testing.assert_array_equal(zpd.criterion(band, "off_policy_goals")(jnp.array([0.0, 0.3])),
                                  [False, True])


def test_the_rejection_rate_counts_the_judged_tasks_only():
    accept = jnp.array([True, False, False, True])
    judged = jnp.array([True, True, False, False])
    assert float(zpd.rejection_rate(accept, judged)) == pytest.approx(0.5)
    assert np.isnan(float(zpd.rejection_rate(accept, jnp.zeros(4, bool))))


@pytest.mark.parametrize("train_anyway", [False, True])
@pytest.mark.parametrize("filter_teacher", [False, True])
def test_keep_is_rejects_verdict_with_each_setting_acting(train_anyway, filter_teacher):
    zone = zpd.ZoneSettings(criterion=zpd.positive_regret, reject=True,
                            train_when_all_rejected=train_anyway, filter_teacher=filter_teacher)
    accept = jnp.array([False, True, False, True])
    kept = zone.keep(jax.random.PRNGKey(0), accept)
    assert bool(kept.trains)
    assert set(np.asarray(kept.indices)[[0, 2]]) <= {1, 3}
    np.testing.assert_array_equal(kept.indices[jnp.array([1, 3])], [1, 3])
    np.testing.assert_array_equal(kept.teacher_mask, accept if filter_teacher else [True] * 4)
    assert float(kept.rejection_rate) == pytest.approx(0.5)
    nothing = zone.keep(jax.random.PRNGKey(0), jnp.zeros(4, bool))
    assert bool(nothing.trains) == train_anyway
    np.testing.assert_array_equal(nothing.indices, np.arange(4))


def test_grad_combines_the_teachers_reward_only_where_it_is_on():
    reward, norms = jnp.array([0.5, -1.0]), jnp.array([2.0, 3.0])
    np.testing.assert_array_equal(zpd.ZoneSettings().teacher_reward(reward, None), reward)
    np.testing.assert_allclose(zpd.ZoneSettings(grad_mode="multiply").teacher_reward(reward, norms),
                               [1.0, -3.0])
    with pytest.raises(ValueError, match="REJECT needs a difficulty criterion"):
        zpd.ZoneSettings(reject=True)


def test_teacher_reward_combinations():
    regret, g = jnp.array([0.0, 0.5]), jnp.array([2.0, 3.0])
    np.testing.assert_allclose(zpd.teacher_reward(regret, g, "add"), [2.0, 3.5])
    np.testing.assert_allclose(zpd.teacher_reward(regret, g, "add", weight=0.5), [1.0, 2.0])
    np.testing.assert_allclose(zpd.teacher_reward(regret, g, "multiply"), [0.0, 1.5])
    np.testing.assert_allclose(zpd.teacher_reward(regret, g, "grad_only"), [2.0, 3.0])
    with pytest.raises(ValueError, match="unknown GRAD mode"):
        zpd.teacher_reward(regret, g, "sum")


def test_grad_scores_equal_separate_gradients():
    config = replace_nested(TrainConfig(), {"num_levels": 4, "maze": {"height": 5, "width": 5, "max_steps": 12},
                                            "dr": {"num_walls": 3}, "student": {"lstm_size": 16},
                                            "ppo": {"num_steps": 24}})
    curriculum = build_curriculum(config)
    state = curriculum.init(jax.random.PRNGKey(0))
    levels, _ = curriculum.teacher.propose(jax.random.PRNGKey(1), (), 4)
    apply_fn, params = state.protagonist.apply_fn, state.protagonist.params
    trajectory, end = jax.jit(lambda key, p, tasks: rollout.collect_on_tasks(
        key, curriculum.env, apply_fn, p, curriculum.net.initial_carry(4), tasks, 24))(
        jax.random.PRNGKey(2), params, levels)
    batch = ppo.make_batch(trajectory, end, config.ppo)
    loss_fn = lambda p, b: ppo.loss(p, apply_fn, b, config.ppo)[0]
    # The oracle: each task's gradient taken on its own, by plain autodiff of the loss.
    gradient_norm = jax.jit(lambda p, b: optax.tree.norm(jax.grad(loss_fn)(p, b)))

    norms, batch_norm = jax.jit(lambda p, b: scores.gradient_norms(loss_fn, p, b))(params, batch)
    separate = []
    for k in range(4):
        single = jax.tree_util.tree_map(lambda x: x[:, k:k + 1], batch)
        separate.append(float(gradient_norm(params, single)))
    np.testing.assert_allclose(norms, separate, rtol=1e-4)
    whole = float(gradient_norm(params, batch))
    np.testing.assert_allclose(batch_norm, whole, rtol=1e-4)
    assert np.all(np.asarray(norms) > 0) and len(set(np.round(separate, 6))) == 4


def _small_curriculum(**kwargs):
    from zone.curricula.on_policy import Curriculum, ZoneSettings
    config = replace_nested(TrainConfig(), {"maze": {"height": 5, "width": 5, "max_steps": 12},
                                            "dr": {"num_walls": 3}, "student": {"lstm_size": 16},
                                            # One PPO epoch: a program a fifth the size to
                                            # compile, and the skip is the same for any count.
                                            "ppo": {"num_steps": 16, "epochs": 1}})
    base = build_curriculum(config)
    return Curriculum(base.env, base.teacher, base.net, config.ppo, 4, zone=ZoneSettings(**kwargs))


@pytest.mark.parametrize("train_anyway", [False, True])
def test_all_rejected_skips_the_student_update_unless_asked(train_anyway):
    curriculum = _small_curriculum(criterion=lambda scores: jnp.zeros_like(scores.protagonist.mean_return, bool),
                                   reject=True, train_when_all_rejected=train_anyway)
    state = curriculum.init(jax.random.PRNGKey(0))
    new, metrics, _ = jax.jit(curriculum.update)(state)
    before, after = jax.tree_util.tree_leaves(state.protagonist.params), jax.tree_util.tree_leaves(new.protagonist.params)
    unchanged = all(np.array_equal(a, b) for a, b in zip(before, after))
    assert float(metrics["zone/rejection_rate"]) == 1.0
    assert float(metrics["zone/student_trained"]) == float(train_anyway)
    assert unchanged != train_anyway
    # A skipped learner reports no PPO statistics (NaN, left out of the logs).
    ppo_values = [float(v) for name, v in metrics.items() if name.startswith("ppo/")]
    assert ppo_values and all(np.isnan(ppo_values)) != train_anyway


def test_dr_reject_run_logs_diagnostics_in_range(tmp_path):
    from zone.run.train import Trainer
    # The suite's tiny DR+REJECT run (``variants.tiny``), whose programs other files share.
    config = tiny(Variant("dr", "maze", "reject"), 6)
    Trainer(config, tmp_path / "run", progress=False).run()
    rows = [__import__("json").loads(l) for l in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == 6
    for row in rows:
        assert 0.0 <= row["zone/rejection_rate"] <= 1.0
        assert row["zone/student_trained"] in (0.0, 1.0)
        assert ("ppo/loss" in row) == (row["zone/student_trained"] == 1.0)
        assert 0.0 <= row["teacher/wall_fraction"] <= 1.0
    assert '"zone": "reject"' in (tmp_path / "run" / "config.json").read_text()
