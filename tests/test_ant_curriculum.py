"""Goal GAN on the ant worlds: the presets carry the reference's ant settings, both ants train end
to end through the same compiled loop as the point mazes (native MuJoCo behind
``jax.pure_callback``), deterministically, and a resumed run matches an uninterrupted one."""

import json

import pytest

from zone.learners.baselines import LinearBaseline
from zone.learners.mlp_baseline import GaussianMLPBaseline
from zone.run.config import preset, replace_nested
from zone.run.files import CHECKPOINT_NAME, MetricsLog
from zone.run.train import TIMING_FIELDS, Trainer, build_curriculum, updates_for

UPDATES = 2


def tiny(world: str, zone: str = "none", **goals):
    """An ant world with 20-step episodes, 4 environments, 12 goals and a small GAN."""
    config = replace_nested(preset("paper", "goalgan", world), {
        "zone": zone,
        "goals": {"batch_steps": 80, "horizon": 20, "student_iterations": 2,
                  "pretrain_states": 40, "eval_horizon": 10, "eval_episodes": 1, **goals},
        "gan": {"gan_iterations": 5, "num_new_goals": 8, "num_old_goals": 4},
        "eval": {"every": 2}, "checkpoint_every": 1, "images_every": 2, "tensorboard": False})
    per_update = build_curriculum(config).steps_per_update
    return replace_nested(config, {"total_steps": UPDATES * per_update})


def rows_of(path):
    return [{k: v for k, v in row.items() if k not in TIMING_FIELDS}
            for row in MetricsLog(path / "metrics.jsonl").read()]


def test_the_paper_preset_has_the_reference_ant_settings():
    free, maze = preset("paper", "goalgan", "ant"), preset("paper", "goalgan", "ant-maze")
    for config in (free, maze):
        goals = config.goals
        assert (goals.batch_steps, goals.learn_std, goals.labels, goals.label_episodes,
                goals.eval_episodes, goals.eval_horizon) == (100_000, True, "rollouts", 3, 3, 400)
        assert config.gan.gan_iterations == 250
    assert (free.gan.goal_noise, free.goals.on_policy_states, free.goals.baseline) == (0.3, 0, "mlp")
    assert (maze.gan.goal_noise, maze.goals.on_policy_states,
            maze.goals.baseline) == (0.5, 10_000, "linear")
    # ant_gan.py: range(1, 1000) outer iterations; maze_ant_gan.py: range(1, 500). Each: 5
    # learner steps of 100,000, 3 labelling rollouts of 500 steps on 300 goals (+ the maze's
    # 10,000 on-policy states).
    assert build_curriculum(free).steps_per_update == 5 * 100_000 + 300 * 3 * 500
    assert build_curriculum(maze).steps_per_update == 5 * 100_000 + 300 * 3 * 500 + 10_000
    assert (updates_for(free), updates_for(maze)) == (999, 499)
    assert isinstance(build_curriculum(free).learner.baseline, GaussianMLPBaseline)
    assert isinstance(build_curriculum(maze).learner.baseline, LinearBaseline)
    assert build_curriculum(free).num_envs == 200
    cpu = preset("cpu", "goalgan", "ant")
    assert cpu.goals.batch_steps == 20_000 and cpu.goals.baseline == "mlp"


def test_a_sweep_spec_naming_an_ant_world_gets_its_settings(tmp_path):
    from zone.run.sweep import load_spec

    spec = tmp_path / "spec.toml"
    spec.write_text('preset = "paper"\ncells = [{algo = "goalgan", zone = ["none", "reject"]}]\n'
                    '[overrides]\nworld = "ant"\n')
    for cell in load_spec(spec):
        assert cell.config.world == "ant" and cell.config.goals.baseline == "mlp"
        assert cell.config.gan.goal_noise == 0.3


def check_end_to_end(trainer, results, run_dir, grid):
    assert 0.0 <= results["eval/coverage"] <= 1.0
    rows = rows_of(run_dir)
    assert [r["update"] for r in rows] == list(range(1, UPDATES + 1))
    assert rows[-1]["env_steps"] == UPDATES * trainer.curriculum.steps_per_update
    assert all(0.0 <= r["zone/rejection_rate"] <= 1.0 for r in rows)
    images = run_dir / "images"
    assert (images / "goals_0000002.png").exists()
    record = json.loads((images / "coverage_0000002.json").read_text())
    assert len(record["goals"]) == len(record["success"]) == grid
    assert trainer.save_gifs()[0].exists()


def test_the_maze_ant_with_reject_trains_end_to_end(tmp_path):
    trainer = Trainer(tiny("ant-maze", "reject"), tmp_path / "run", progress=False)
    check_end_to_end(trainer, trainer.run(), tmp_path / "run", grid=112)
    assert all("zone/student_trained" in r for r in rows_of(tmp_path / "run"))


# About 100 s (three runs, the MLP baseline's L-BFGS compiled): behind the slow marker to keep the
# default suite near its budget. The default suite keeps the maze ant end to end (below), the
# native backend's bit-for-bit steps (test_ant.py) and the goal loop's resume (the point maze).
@pytest.mark.slow
def test_the_free_ant_trains_end_to_end_and_resumes_exactly(tmp_path):
    # Resuming recomputes update 2 from update 1's checkpoint, and the short run's update 1 is a
    # second computation of the first run's: equal rows show both determinism and resume.
    config = tiny("ant")
    trainer = Trainer(config, tmp_path / "a", progress=False)
    check_end_to_end(trainer, trainer.run(), tmp_path / "a", grid=100)
    first = rows_of(tmp_path / "a")

    short = replace_nested(config, {"total_steps": config.total_steps // UPDATES})
    Trainer(short, tmp_path / "resumed", progress=False).run()
    assert (tmp_path / "resumed" / CHECKPOINT_NAME).exists()
    Trainer(config, tmp_path / "resumed", resume=True, progress=False).run()
    resumed = rows_of(tmp_path / "resumed")
    # The short run ends with an evaluation of its own at update 1; nothing else may differ.
    del resumed[0]["eval/coverage"]
    assert resumed == first


@pytest.mark.slow
def test_the_mjx_backend_trains_end_to_end(tmp_path):
    # MJX on a CPU: minutes of compilation and about 600 steps/s, hence the slow marker.
    config = replace_nested(tiny("ant"), {"goals": {"backend": "mjx"}})
    results = Trainer(config, tmp_path / "run", progress=False).run()
    assert 0.0 <= results["eval/coverage"] <= 1.0
    assert len(rows_of(tmp_path / "run")) == UPDATES
