"""Sweeps: a spec expands to the cells it names, every cell trains its seeds under one folder
with an index, a sweep started again finishes only what is missing, and bad specs are refused."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from command_line import in_process

from zone.run.files import MetricsLog
from zone.run.sweep import INDEX_NAME, cell_finished, load_spec, run_local
from zone.run.train import seed_dir

TINY = """
preset = "cpu"
seeds = "0:2"
cells = [{algo = "dr", zone = ["none", "reject"]}]
[overrides]
total_steps = 256
num_levels = 4
"ppo.num_steps" = 16
"ppo.epochs" = 1
"maze.height" = 5
"maze.width" = 5
"maze.max_steps" = 12
"dr.num_walls" = 3
"dr.new_level_per_episode" = false
"student.lstm_size" = 8
"eval.mazes" = ["TrivialMaze", "TrivialMaze2"]
"eval.episodes" = 2
"eval.every" = 2
checkpoint_every = 2
images_every = 2
tensorboard = false
"""


def write(tmp_path, text, name="spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_spec_expands_to_cells(tmp_path):
    spec = write(tmp_path, """
preset = "cpu"
seeds = [1, 4]
cells = [{algo = "paired", zone = ["none", "reject+grad"]}, {algo = "grad-only"}]
[overrides]
total_steps = 1000
[grid]
"ppo.learning_rate" = [0.001, 0.0003]
""")
    cells = load_spec(spec)
    assert [c.name for c in cells] == [
        "paired__ppo.learning_rate=0.001", "paired__ppo.learning_rate=0.0003",
        "paired+reject+grad__ppo.learning_rate=0.001", "paired+reject+grad__ppo.learning_rate=0.0003",
        "grad-only__ppo.learning_rate=0.001", "grad-only__ppo.learning_rate=0.0003"]
    for cell in cells:
        assert cell.seeds == (1, 4)
        assert cell.config.total_steps == 1000
        assert cell.config.num_levels == 16          # from the cpu preset
    assert cells[1].config.ppo.learning_rate == 0.0003 and cells[1].config.ppo.entropy_coef == 0.01
    assert cells[3].config.zone == "reject+grad" and cells[4].config.algo == "grad-only"


def test_a_cells_set_switches_only_its_own_cells_and_names_them(tmp_path):
    spec = write(tmp_path, """
preset = "cpu"
cells = [
  {algo = "paired", zone = ["reject", "grad"]},
  {algo = "paired", zone = "reject", set = {"reject.filter_teacher" = false}},
  {algo = "paired", set = {"ppo.bootstrap_time_limits" = true, "ppo.bootstrap_rollout_end" = true}},
]
[overrides]
total_steps = 1000
""")
    cells = {c.name: c for c in load_spec(spec)}
    assert list(cells) == [
        "paired+reject", "paired+grad", "paired+reject__reject.filter_teacher=False",
        "paired__ppo.bootstrap_time_limits=True__ppo.bootstrap_rollout_end=True"]
    assert cells["paired+reject"].config.reject.filter_teacher
    assert not cells["paired+reject__reject.filter_teacher=False"].config.reject.filter_teacher
    boot = cells["paired__ppo.bootstrap_time_limits=True__ppo.bootstrap_rollout_end=True"].config
    assert boot.ppo.bootstrap_time_limits and boot.ppo.bootstrap_rollout_end
    assert not cells["paired+grad"].config.ppo.bootstrap_time_limits
    assert all(c.config.total_steps == 1000 for c in cells.values())
    assert cells["paired+reject__reject.filter_teacher=False"].overrides == {"reject.filter_teacher": False}


@pytest.mark.parametrize("text,message", [
    ("preset = 'gpu'", "unknown preset"),
    ("sead = 3", "unknown key"),
    ("cells = [{algo = 'dr', zone = 'grad'}]", "does not apply"),
    ("cells = [{algo = 'dr', lr = 1}]", "only algo, zone and set"),
    ("cells = [{algo = 'dr', set = 3}]", "set must be a table"),
    ("cells = [{algo = 'dr', set = {ppo = {epochs = 2}}}]", "set must be a table"),
    ("cells = [{algo = 'dr', set = {'ppo.epochs' = 2}}]\n[grid]\n'ppo.epochs' = [1]", "both give"),
    ("cells = [{algo = 'dr', set = {'ppo.epoch' = 2}}]", "no field"),
    ("[overrides]\nppo.learning_rat = 1", "no field"),
    ("[grid]\nseed = 3", "non-empty list"),
    ("seeds = 'x'", "seeds"),
    ("cells = [{algo = 'dr'}, {algo = 'dr'}]", "repeat"),
    ("preset = ", "cannot read"),
])
def test_bad_specs_stop_with_one_line(tmp_path, text, message):
    with pytest.raises(ValueError, match=message) as err:
        load_spec(write(tmp_path, text))
    assert "\n" not in str(err.value)


def test_sweep_runs_every_cell_and_resumes_only_what_is_missing(tmp_path):
    cells = load_spec(write(tmp_path, TINY))
    out = tmp_path / "out"
    # Interrupted: the first cell finished, the second only half-way (its checkpoints are kept).
    from zone.run.config import replace_nested
    from zone.run.train import Trainer
    first, second = cells
    states = run_local(out, [first], progress=False)
    assert states == {"dr": "done"}
    half = replace_nested(second.config, {"total_steps": 128})
    Trainer(half, out / second.name, progress=False, seeds=second.seeds).run()
    assert not cell_finished(out, second)
    finished_rows = {s: MetricsLog(seed_dir(out / first.name, s) / "metrics.jsonl").read() for s in first.seeds}
    half_rows = {s: MetricsLog(seed_dir(out / second.name, s) / "metrics.jsonl").read() for s in second.seeds}
    assert all(len(rows) == 2 for rows in half_rows.values())

    result = subprocess.run([sys.executable, "-m", "zone.cli", "sweep", str(tmp_path / "spec.toml"),
                             "--out", str(out), "--no-progress"], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "2 of 2 cells done" in result.stdout
    index = json.loads((out / INDEX_NAME).read_text())
    assert [(c["name"], c["state"], c["seeds"]) for c in index["cells"]] == [
        ("dr", "done", [0, 1]), ("dr+reject", "done", [0, 1])]
    for cell in cells:
        for seed in cell.seeds:
            rows = MetricsLog(seed_dir(out / cell.name, seed) / "metrics.jsonl").read()
            assert [r["update"] for r in rows] == [1, 2, 3, 4]
            assert (seed_dir(out / cell.name, seed) / "images" / "final_TrivialMaze.gif").exists()
    # The finished cell was not run again: its metrics are byte for byte what they were.
    for s in first.seeds:
        assert MetricsLog(seed_dir(out / first.name, s) / "metrics.jsonl").read() == finished_rows[s]
    # The half-done cell resumed: its first two updates are those it had before.
    for s in second.seeds:
        assert MetricsLog(seed_dir(out / second.name, s) / "metrics.jsonl").read()[:2] == half_rows[s]
    dry = subprocess.run([sys.executable, "-m", "zone.cli", "sweep", str(tmp_path / "spec.toml"),
                          "--out", str(out), "--dry-run"], capture_output=True, text=True)
    assert dry.returncode == 0 and dry.stdout.count("done") == 2


def test_a_failing_cell_is_reported_and_the_others_run(tmp_path):
    cells = load_spec(write(tmp_path, TINY))
    out = tmp_path / "out"
    # Block the first cell's run directory with a file: it cannot start.
    out.mkdir()
    (out / cells[0].name).write_text("not a directory")
    states = run_local(out, cells, progress=False)
    assert states == {"dr": "failed", "dr+reject": "done"}
    index = json.loads((out / INDEX_NAME).read_text())
    assert index["cells"][0]["state"] == "failed" and index["cells"][0]["error"]


def test_only_the_named_cells_run_and_the_rest_are_listed_untouched(tmp_path, capsys):
    spec = write(tmp_path, TINY)
    out = tmp_path / "out"
    result = in_process(capsys, "sweep", str(spec), "--out", str(out), "--no-progress", "--cells",
                        "dr+reject")
    assert result.returncode == 0, result.stderr
    assert "1 of 1 cells done" in result.stdout
    index = json.loads((out / INDEX_NAME).read_text())
    assert [(c["name"], c["state"]) for c in index["cells"]] == [
        ("dr", "not selected"), ("dr+reject", "done")]
    assert not (out / "dr").exists()
    cells = load_spec(spec)
    assert [cell_finished(out, c) for c in cells] == [False, True]


def test_an_unknown_cell_name_stops_with_one_line_naming_the_specs_cells(tmp_path, capsys):
    spec = write(tmp_path, TINY)
    result = in_process(capsys, "sweep", str(spec), "--out", str(tmp_path / "out"), "--cells", "dr",
                        "plr")
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        "zone: --cells: no cell named plr in the spec; its cells: dr, dr+reject"]
    assert not (tmp_path / "out").exists()


def test_experiment_specs_name_the_papers_five_variants():
    root = Path(__file__).resolve().parents[1] / "experiments"
    expected = ["paired", "paired+reject", "paired+grad", "paired+reject+grad", "grad-only"]
    paper, cpu = load_spec(root / "paper" / "maze.toml"), load_spec(root / "cpu.toml")
    assert [c.name for c in paper][:5] == expected == [c.name for c in cpu]
    assert all(c.seeds == tuple(range(10)) and c.config.total_steps == 250_000_000
               and c.config.num_levels == 32 and c.config.student.lstm_size == 256 for c in paper)
    assert all(c.config.num_levels == 16 and c.config.paired.net.lstm_size == 64 for c in cpu)


def test_the_replay_specs_cross_every_replay_teacher_with_every_zone_variant():
    root = Path(__file__).resolve().parents[1] / "experiments"
    crossed = [f"{algo}{'' if zone == 'none' else '+' + zone}"
               for algo in ("plr", "robust-plr", "accel", "sfl")
               for zone in ("none", "reject", "grad", "reject+grad")]
    cpu, paper = load_spec(root / "replay-cpu.toml"), load_spec(root / "paper" / "replay.toml")
    assert [c.name for c in cpu] == ["dr"] + crossed and [c.name for c in paper] == crossed
    assert all(c.seeds == (0, 1, 2) and c.config.num_levels == 16 for c in cpu)
    assert all(c.config.plr.capacity == 4000 and c.seeds == tuple(range(10)) for c in paper)
    sfl = next(c for c in paper if c.name == "sfl")
    assert sfl.config.num_levels == 256 and sfl.config.sfl.candidates == 25_000


@pytest.fixture
def ray_cluster(tmp_path, monkeypatch):
    """A local Ray instance, started as a researcher starts a cluster's head (with a token:
    Ray refuses clusters without authentication), its address and token for the driver."""
    import secrets
    import tempfile

    # Ray's socket paths must stay under 107 bytes: a short temp folder, not pytest's.
    temp = Path(tempfile.mkdtemp(prefix="zray"))
    monkeypatch.setenv("RAY_AUTH_TOKEN", secrets.token_hex(32))
    ray_cli = Path(sys.executable).with_name("ray")
    command = [str(ray_cli)] if ray_cli.exists() else [sys.executable, "-m", "ray.scripts.scripts"]
    port = "6391"
    started = subprocess.run([*command, "start", "--head", f"--port={port}", "--num-cpus=2",
                              "--include-dashboard=false", "--disable-usage-stats",
                              f"--temp-dir={temp}"], capture_output=True, text=True,
                             timeout=120)
    assert started.returncode == 0, started.stderr[-2000:]
    yield f"127.0.0.1:{port}"
    subprocess.run([*command, "stop", "--force"], capture_output=True, timeout=120)
    shutil.rmtree(temp, ignore_errors=True)


def test_ray_backend_runs_cells_reports_failures_and_finishes_only_what_is_missing(tmp_path, ray_cluster):
    spec = write(tmp_path, TINY)
    out = tmp_path / "out"
    out.mkdir()
    (out / "dr").write_text("blocks the first cell")          # this cell fails on every try
    sweep = [sys.executable, "-m", "zone.cli", "sweep", str(spec), "--out", str(out),
             "--backend", "ray", "--address", ray_cluster, "--retries", "1"]
    first = subprocess.run(sweep, capture_output=True, text=True, timeout=900)
    assert first.returncode == 1, first.stderr[-2000:]
    assert "1 of 2 cells done" in first.stdout and "failed: dr" in first.stdout
    index = json.loads((out / INDEX_NAME).read_text())
    assert [(c["name"], c["state"]) for c in index["cells"]] == [("dr", "failed"), ("dr+reject", "done")]
    assert index["cells"][0]["error"]
    for seed in (0, 1):
        rows = MetricsLog(seed_dir(out / "dr+reject", seed) / "metrics.jsonl").read()
        assert [r["update"] for r in rows] == [1, 2, 3, 4]
    done_rows = MetricsLog(seed_dir(out / "dr+reject", 0) / "metrics.jsonl").read()

    # Mend the failure and run again: only the failed cell runs.
    (out / "dr").unlink()
    second = subprocess.run(sweep, capture_output=True, text=True, timeout=900)
    assert second.returncode == 0, second.stderr[-2000:]
    assert "2 of 2 cells done" in second.stdout
    assert MetricsLog(seed_dir(out / "dr+reject", 0) / "metrics.jsonl").read() == done_rows
    assert len(MetricsLog(seed_dir(out / "dr", 1) / "metrics.jsonl").read()) == 4


def test_ray_backend_needs_an_address(tmp_path, capsys):
    done = in_process(capsys, "sweep", str(write(tmp_path, TINY)), "--backend", "ray")
    assert done.returncode == 2 and "--address" in done.stderr
