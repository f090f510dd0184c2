"""Goal GAN's outer loop: the goal list's episode order, REJECT refilling only from accepted
goals, every variant end to end at a tiny size, and determinism, resume and the seed axis for
``goalgan`` as for the maze."""

import copy
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zone.envs.base import with_new_episodes
from zone.envs.goals import PointMaze
from zone.envs.task_list import TaskList
from zone.run.config import TrainConfig, preset, replace_nested
from zone.run.files import CHECKPOINT_NAME, MetricsLog
from zone.run.train import TIMING_FIELDS, Trainer, build_curriculum, seed_dir, updates_for

import variants

UPDATES = 3


def tiny(zone: str = "none", **goals) -> TrainConfig:
    """The suite's tiny Goal GAN run on the point U-maze, ``UPDATES`` long (``variants.tiny``:
    20-step episodes, 4 environments, 12 goals, a small GAN; the programs the other files' runs
    of the variant compile), with ``goals`` settings."""
    variant = variants.Variant("goalgan", "point-umaze", zone)
    return variants.tiny(variant, UPDATES, goals=goals) if goals else variants.tiny(variant, UPDATES)


def rows_of(path):
    return [{k: v for k, v in row.items() if k not in TIMING_FIELDS}
            for row in MetricsLog(path / "metrics.jsonl").read()]


def test_the_list_is_played_without_replacement_then_with_and_never_its_unusable_entries():
    world = PointMaze("u-maze", max_steps=1, wall_contacts=False)
    goals = jnp.stack([jnp.full(2, float(i)) for i in range(6)])
    usable = jnp.array([True, True, False, True, True, True])
    tasks = TaskList(world, goals, usable, num_envs=2, key=jax.random.PRNGKey(0))
    step = jax.jit(jax.vmap(with_new_episodes(tasks)))
    _, state = jax.vmap(tasks.reset_to_level)(jax.random.split(jax.random.PRNGKey(1), 2),
                                              jnp.arange(2))
    played = [np.asarray(state.task)]
    for t in range(20):                         # every step ends a one-step episode
        _, state, _, done, info = step(jax.random.split(jax.random.PRNGKey(t), 2), state,
                                       jnp.zeros((2, 2)))
        assert done.all()
        played.append(np.asarray(state.task))
    first_pass = np.concatenate(played[:3])      # 2 environments x 3 episodes: 6 > 5 usable
    assert sorted(first_pass[:5]) == [0, 1, 3, 4, 5]
    everything = np.concatenate(played)
    assert 2 not in everything
    assert set(everything) == {0, 1, 3, 4, 5}
    np.testing.assert_array_equal(np.asarray(state.inner.goal),
                                  np.asarray(goals)[np.asarray(state.task)])


@pytest.fixture(scope="module")
def judged():
    """REJECT's tiny curriculum with the goals' success rates given rather than measured:
    (its first state, the number of goals, update(state, rates)), one program for any rates
    (float32, (goals,))."""
    curriculum = build_curriculum(tiny("reject"))
    state = jax.jit(curriculum.init)(jax.random.PRNGKey(0))

    def update(state, rates):
        given = copy.copy(curriculum)
        given.success_rates = lambda key, params, goals, episodes: rates
        return given.update(state)
    return state, curriculum.num_goals, jax.jit(update)


def test_reject_trains_only_on_accepted_goals_and_labels_them_by_its_criterion(judged):
    state, n, update = judged
    rates = np.where(np.arange(n) < 3, 0.5, 1.0).astype(np.float32)  # the first three in the zone
    _, metrics, snapshot = update(state, rates)
    accepted = np.asarray(snapshot.labels)
    usable = np.asarray(snapshot.valid)
    assert accepted.sum() >= 1 and not accepted[3:].any()
    episodes = np.asarray(snapshot.episodes)
    assert episodes[accepted].sum() > 0 and episodes[~accepted].sum() == 0
    assert float(metrics["zone/rejection_rate"]) == pytest.approx(
        1 - accepted.sum() / usable.sum())


def test_with_nothing_accepted_the_student_does_not_train(judged):
    state, n, update = judged
    new, metrics, _ = update(state, np.ones(n, np.float32))
    assert float(metrics["zone/student_trained"]) == 0.0
    assert np.isnan(float(metrics["learner/loss_before"]))
    for a, b in zip(jax.tree_util.tree_leaves(new.student), jax.tree_util.tree_leaves(state.student)):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("zone,goals", [("none", {}), ("reject", {}),
                                        ("none", {"labels": "rollouts"}),
                                        ("none", {"learner": "ppo", "learn_std": True})])
def test_every_variant_runs_end_to_end(tmp_path, zone, goals):
    config = tiny(zone, **goals)
    trainer = Trainer(config, tmp_path / "run", progress=False)
    results = trainer.run()
    assert 0.0 <= results["eval/coverage"] <= 1.0
    rows = rows_of(tmp_path / "run")
    assert [r["update"] for r in rows] == list(range(1, UPDATES + 1))
    per_update = trainer.curriculum.steps_per_update
    assert rows[-1]["env_steps"] == UPDATES * per_update
    assert all("zone/rejection_rate" in r or "teacher/labelled_share" in r for r in rows)
    images = tmp_path / "run" / "images"
    assert (images / "goals_0000002.png").exists()
    record = json.loads((images / "coverage_0000002.json").read_text())
    assert len(record["goals"]) == len(record["success"]) == 112
    assert trainer.save_gifs()[0].exists()


def test_steps_per_update_counts_every_kind_of_episode():
    base, reject = build_curriculum(tiny()), build_curriculum(tiny("reject"))
    training = 2 * 4 * 20                  # 2 iterations x 4 environments x 20 steps
    on_policy = 2 * 20                     # 40 states: two episodes of 20 steps
    assert base.steps_per_update == training + on_policy
    assert reject.steps_per_update == training + on_policy + 12 * 3 * 20
    assert updates_for(tiny()) == UPDATES


def test_goalgan_with_grad_is_refused_in_one_line():
    with pytest.raises(ValueError, match="GRAD has nothing to reward"):
        replace_nested(preset("paper", "goalgan"), {"zone": "grad"})
    with pytest.raises(ValueError, match="runs on --world point-umaze, point-spiral, ant, "
                                         "ant-maze, point-mass, walker, reach or toss, not maze"):
        replace_nested(TrainConfig(), {"algo": "goalgan"})


@pytest.fixture(scope="module")
def whole_run(tmp_path_factory):
    """``tiny()``'s run, whole; tests read it, and write only eval.json beside it."""
    run_dir = tmp_path_factory.mktemp("goalgan")
    Trainer(tiny(), run_dir, progress=False).run()
    return run_dir


def test_same_seed_same_metrics_and_a_resumed_run_matches(whole_run, tmp_path):
    config = tiny()
    Trainer(config, tmp_path / "b", progress=False).run()
    first = rows_of(whole_run)
    assert first == rows_of(tmp_path / "b")
    other = replace_nested(config, {"seed": 1})
    Trainer(other, tmp_path / "c", progress=False).run()
    assert rows_of(tmp_path / "c") != first

    # Stop after one update (a run's last update is checkpointed), then resume to the end.
    # The short run ends with an evaluation of its own at update 1; nothing else may differ.
    short = replace_nested(config, {"rounds": 1})
    Trainer(short, tmp_path / "resumed", progress=False).run()
    assert (tmp_path / "resumed" / CHECKPOINT_NAME).exists()
    Trainer(config, tmp_path / "resumed", resume=True, progress=False).run()
    resumed = rows_of(tmp_path / "resumed")
    assert "eval/coverage" in resumed[0] and "eval/coverage" not in first[0]
    del resumed[0]["eval/coverage"]
    assert resumed == first


def test_the_eval_command_scores_the_last_checkpoint_of_a_goal_run(whole_run):
    from zone import cli

    assert cli.main(["eval", str(whole_run), "--episodes", "1"]) == 0
    scored = json.loads((whole_run / "eval.json").read_text())
    assert scored["update"] == UPDATES and 0.0 <= scored["eval/coverage"] <= 1.0


def test_each_seed_matches_the_seed_run_alone(tmp_path):
    """The first update agrees to float rounding (nothing in an update mixes seeds); after it
    TRPO's conjugate gradient amplifies the rounding of the batched program (a Fisher matrix of
    rank at most 160 here, damping 1e-5), so later updates are compared by their keys only."""
    config = tiny()
    Trainer(config, tmp_path / "together", progress=False, seeds=(2, 4)).run()
    Trainer(replace_nested(config, {"seed": 4}), tmp_path / "alone", progress=False).run()
    together, alone = rows_of(seed_dir(tmp_path / "together", 4)), rows_of(tmp_path / "alone")
    assert len(together) == len(alone) == UPDATES
    assert all(x.keys() == y.keys() for x, y in zip(together, alone))
    for k in together[0]:
        np.testing.assert_allclose(together[0][k], alone[0][k], rtol=1e-5, atol=1e-6, err_msg=k)
    other = rows_of(seed_dir(tmp_path / "together", 2))[0]
    assert any(abs(other[k] - alone[0][k]) > 1e-4 for k in other if k not in ("update", "env_steps"))


def test_a_sweep_of_both_goalgan_variants_runs_and_indexes_its_cells(tmp_path):
    from zone.run.sweep import load_spec, run_local

    spec = tmp_path / "spec.toml"
    spec.write_text('''preset = "paper"
seeds = "0:2"
cells = [{algo = "goalgan", zone = ["none", "reject"]}]
[overrides]
"goals.batch_steps" = 80
"goals.horizon" = 20
"goals.student_iterations" = 1
"goals.pretrain_states" = 40
"goals.on_policy_states" = 0
"goals.wall_contacts" = false
"goals.eval_horizon" = 20
"goals.eval_episodes" = 1
"gan.gan_iterations" = 3
"gan.num_new_goals" = 8
"gan.num_old_goals" = 4
total_steps = 160
"eval.every" = 2
tensorboard = false
''')
    cells = load_spec(spec)
    states = run_local(tmp_path / "out", cells, progress=False)
    assert states == {"goalgan": "done", "goalgan+reject": "done"}
    for cell in cells:
        per_update = build_curriculum(cell.config).steps_per_update
        for seed in (0, 1):
            rows = rows_of(seed_dir(tmp_path / "out" / cell.name, seed))
            assert len(rows) == -(-160 // per_update) and "eval/coverage" in rows[-1]
