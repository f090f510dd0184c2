"""The training driver: a student learns; same seed, same numbers; a killed run resumes to the
same metrics; bad checkpoints are refused with one line."""

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from zone.envs.maze.env import Maze
from zone.evaluate import run_episodes
from zone.run.config import TrainConfig, replace_nested
from zone.run.files import CHECKPOINT_NAME, CheckpointError, MetricsLog
from zone.run.train import TIMING_FIELDS, Trainer
from zone.teachers.dr import DomainRandomisation

from command_line import as_a_process, in_process
from variants import TINY_FLAGS, Variant, rows_of, tiny

TINY = TINY_FLAGS


def without_timing(rows):
    return [{k: v for k, v in row.items() if k not in TIMING_FIELDS} for row in rows]


def test_same_seed_same_metrics(reference_run, tmp_path, capsys):
    # In this process (the reference run was its own): a second process would only add its start.
    again = tmp_path / "again"
    assert in_process(capsys, "train", *TINY, "--run-dir", str(again)).returncode == 0
    first = MetricsLog(reference_run / "metrics.jsonl").read()
    second = MetricsLog(again / "metrics.jsonl").read()
    assert len(first) == 200
    assert without_timing(first) == without_timing(second)
    # A different seed must give different numbers (or the check above proves nothing).
    other = tmp_path / "other"
    assert in_process(capsys, "train", *TINY, "--seed", "1", "--run-dir", str(other)).returncode == 0
    assert without_timing(MetricsLog(other / "metrics.jsonl").read()) != without_timing(first)


def test_trainers_of_one_config_share_its_programs_and_not_its_numbers(tmp_path, capsys):
    config = tiny(Variant("dr", "maze", "reject"), 2)
    Trainer(config, tmp_path / "first", progress=False).run()
    compiled = []

    def listen(event, seconds, fun_name="", **_):
        if event.endswith("backend_compile_duration"):
            compiled.append(fun_name)

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        other_seed = Trainer(replace_nested(config, {"seed": 1}), tmp_path / "second",
                             progress=False)
        other_seed.run()
        # The first run resumed to go twice as far: its length is not part of its programs.
        longer = Trainer(replace_nested(config, {"rounds": 2 * config.rounds}),
                         tmp_path / "first", resume=True, progress=False)
        longer.run()
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert longer.curriculum is other_seed.curriculum
    assert len(rows_of(tmp_path / "first")) == 4
    # Neither the chunk of updates nor the held-out evaluation is compiled again (the eager
    # initialisation's LSTM scan is: each initialisation traces a scan of its own).
    assert "jit(chunk)" not in compiled and "jit(run_episodes)" not in compiled, compiled
    assert rows_of(tmp_path / "second") != rows_of(tmp_path / "first")
    # Another config is another loop.
    assert Trainer(replace_nested(config, {"num_levels": 2}), tmp_path / "third",
                   progress=False).curriculum is not other_seed.curriculum
    # A learning rate annealed over the run's updates reads the run's length: there a longer
    # run is another loop, and resuming one to go further says that its schedule moved.
    linear = replace_nested(config, {"ppo": {"lr_schedule": "linear"}})
    short = Trainer(linear, tmp_path / "linear", progress=False)
    assert short.curriculum.learner.config.anneal_updates == 2
    short.run()
    capsys.readouterr()
    for rounds, moved in ((2, False), (4, True)):
        resumed = Trainer(replace_nested(linear, {"rounds": rounds}), tmp_path / "linear",
                          resume=True, progress=False)
        assert resumed.curriculum.learner.config.anneal_updates == rounds
        resumed.close()
        warned = capsys.readouterr().err
        assert ("now anneals over 4 updates, where this run's first updates annealed over 2"
                in warned) == moved, warned


def test_run_directory_layout(reference_run):
    rows = MetricsLog(reference_run / "metrics.jsonl").read()
    for key in ("update", "env_steps", "sps", "student/episodes"):
        assert key in rows[0]
    # DR drawing a new level per episode plays no level twice: no criterion is evaluated, and
    # no teacher learns (nor is paid).
    for key in ("zone/rejection_rate", "zone/grad_norm_mean", "teacher/regret", "teacher/reward"):
        assert all(key not in r for r in rows), key
    # Without REJECT the student trains on every update.
    assert all(r["zone/student_trained"] == 1.0 and "ppo/loss" in r for r in rows)
    # A return is logged where an episode finished, and left out where none did.
    assert any("student/return" in r for r in rows)
    for r in rows:
        assert ("student/return" in r) == ("student/solve_rate" in r) == (r["student/episodes"] > 0)
    assert [r["update"] for r in rows] == list(range(1, 201))
    assert rows[-1]["env_steps"] == 200 * 4 * 16
    evals = [r for r in rows if "eval/TrivialMaze/solve_rate" in r]
    assert [r["update"] for r in evals] == [50, 100, 150, 200]
    assert all(0.0 <= r["eval/TrivialMaze2/solve_rate"] <= 1.0 for r in evals)
    assert json.loads((reference_run / "config.json").read_text())["num_levels"] == 4
    assert list((reference_run / "tb").glob("events.out.tfevents.*"))
    assert sorted(p.name for p in (reference_run / "images").glob("levels_*.png")) == [
        "levels_0000100.png", "levels_0000200.png"]


def test_killed_run_resumes_to_identical_metrics(reference_run, tmp_path):
    run_dir = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "zone.cli", "train", *TINY, "--run-dir", str(run_dir)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    checkpoint, log = run_dir / CHECKPOINT_NAME, MetricsLog(run_dir / "metrics.jsonl")
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if checkpoint.exists() and len(log.read()) >= 20:
            break
        time.sleep(0.005)
    assert proc.poll() is None, "the run ended before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    written = len(log.read())
    assert 20 <= written < 200

    result = as_a_process("train", "--resume", "--run-dir", str(run_dir), "--no-progress",
                          "--no-gifs")
    assert result.returncode == 0, result.stderr
    resumed = MetricsLog(run_dir / "metrics.jsonl").read()
    reference = MetricsLog(reference_run / "metrics.jsonl").read()
    assert without_timing(resumed) == without_timing(reference)


def test_corrupt_and_mismatched_checkpoints_are_refused(reference_run, tmp_path, capsys):
    config = json.loads((reference_run / "config.json").read_text())
    from zone.run.config import from_dict
    config = from_dict(config)
    data = (reference_run / CHECKPOINT_NAME).read_bytes()

    def copy_run(name, payload, cfg=config):
        run_dir = tmp_path / name
        run_dir.mkdir()
        for f in ("config.json", "metrics.jsonl"):
            (run_dir / f).write_bytes((reference_run / f).read_bytes())
        (run_dir / CHECKPOINT_NAME).write_bytes(payload)
        return run_dir

    truncated = copy_run("truncated", data[:-100])
    with pytest.raises(CheckpointError, match="corrupt"):
        Trainer(config, truncated, resume=True, progress=False)

    flipped = bytearray(data)
    flipped[-10] ^= 0xFF
    with pytest.raises(CheckpointError, match="checksum"):
        Trainer(config, copy_run("flipped", bytes(flipped)), resume=True, progress=False)

    with pytest.raises(CheckpointError, match="not a zone checkpoint"):
        Trainer(config, copy_run("garbage", b"hello"), resume=True, progress=False)

    bigger = replace_nested(config, {"student": {"lstm_size": 32}})
    with pytest.raises(CheckpointError, match="student.lstm_size"):
        Trainer(bigger, copy_run("mismatch", data), resume=True, progress=False)

    # Through the command line: one line on stderr, exit status 2.
    result = in_process(capsys, "train", "--resume", "--run-dir", str(truncated), "--no-progress")
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "corrupt" in result.stderr


def test_a_checkpoint_whose_arrays_differ_in_shape_is_refused_naming_the_array(reference_run):
    # The same config, but a state built with a wider LSTM: what a zone whose network changed
    # under an unchanged config would try to load. flax alone would restore the old arrays.
    from zone.run.config import from_dict, to_dict
    from zone.run.files import load_checkpoint
    from zone.run.train import build_curriculum

    config = from_dict(json.loads((reference_run / "config.json").read_text()))
    wider = replace_nested(config, {"student": {"lstm_size": 32}})
    target = jax.eval_shape(build_curriculum(wider).init, jax.random.PRNGKey(0))
    with pytest.raises(CheckpointError, match=r"does not match this run's state: \.students\.params"
                                              r".* is float32\[.*\] there, float32\[.*\] here"):
        load_checkpoint(reference_run / CHECKPOINT_NAME, target, to_dict(config))


def test_a_checkpoint_from_before_a_config_field_existed_still_resumes(reference_run, tmp_path):
    """Fields added to the config later (here the goal worlds' sections) take their defaults in
    an older checkpoint's config, so its run resumes; a field that really differs still stops it."""
    from zone.run.config import from_dict
    from zone.run.files import CHECKPOINT_MAGIC, read_checkpoint_header

    config = from_dict(json.loads((reference_run / "config.json").read_text()))
    header, payload = read_checkpoint_header(reference_run / CHECKPOINT_NAME)
    for added in ("world", "goals", "gan", "trpo"):
        del header["config"][added]
    run_dir = tmp_path / "older"
    run_dir.mkdir()
    for name in ("config.json", "metrics.jsonl"):
        (run_dir / name).write_bytes((reference_run / name).read_bytes())
    older = CHECKPOINT_MAGIC + json.dumps(header, sort_keys=True).encode() + b"\n" + payload
    (run_dir / CHECKPOINT_NAME).write_bytes(older)
    assert Trainer(config, run_dir, resume=True, progress=False).start_update == 200

    header["config"]["num_levels"] = 8
    (run_dir / CHECKPOINT_NAME).write_bytes(
        CHECKPOINT_MAGIC + json.dumps(header, sort_keys=True).encode() + b"\n" + payload)
    with pytest.raises(CheckpointError, match="num_levels"):
        Trainer(config, run_dir, resume=True, progress=False)


def test_existing_run_is_not_overwritten(reference_run, capsys):
    result = in_process(capsys, "train", *TINY, "--run-dir", str(reference_run))
    assert result.returncode == 2 and "--resume" in result.stderr


def test_student_learns_small_mazes():
    """On 5x5 mazes with 3 random walls the student reaches >= 0.9 solve rate on fresh levels
    in 300 updates of two PPO epochs (0.97-0.98 with seeds 0-2; 0.18 before). Two epochs, not
    the default five: the epochs are unrolled, and five took twice as long to compile as 150
    more updates take to run."""
    config = replace_nested(TrainConfig(), {
        "total_steps": 16 * 64 * 300,
        "num_levels": 16,
        "maze": {"height": 5, "width": 5, "max_steps": 40},
        "dr": {"num_walls": 3},
        "student": {"lstm_size": 32},
        "ppo": {"num_steps": 64, "learning_rate": 1e-3, "entropy_coef": 0.01, "epochs": 2},
        "eval": {"mazes": ("TrivialMaze",), "episodes": 8, "every": 1000},
        "updates_per_chunk": 50, "checkpoint_every": 1000, "images_every": 1000,
        "tensorboard": False,
    })
    import tempfile
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = Trainer(config, Path(run_dir), progress=False)
        params, apply_fn = trainer.state.protagonist.params, trainer.state.protagonist.apply_fn
        teacher = DomainRandomisation(5, 5, config.dr)
        levels, _ = teacher.propose(jax.random.PRNGKey(123), (), 256)

        def solve_rate(params):
            _, solved, _ = run_episodes(jax.random.PRNGKey(7), params, levels,
                                     trainer.curriculum.net.initial_carry(256), apply_fn=apply_fn,
                                     world=Maze(max_steps=40, view_size=5), greedy=False)
            return float(np.mean(np.asarray(solved)))

        before = solve_rate(params)
        trainer.run()
        after = solve_rate(trainer.state.protagonist.params)
    assert before < 0.7
    assert after >= 0.9, f"solve rate {before:.2f} -> {after:.2f}"


def test_eval_command_reads_the_checkpoint(reference_run, capsys):
    result = in_process(capsys, "eval", str(reference_run), "--mazes", "TrivialMaze", "SixteenRooms", "--episodes", "6")
    assert result.returncode == 0, result.stderr
    saved = json.loads((reference_run / "eval.json").read_text())
    assert saved["update"] == 200 and saved["episodes"] == 6
    assert 0.0 <= saved["eval/SixteenRooms/solve_rate"] <= 1.0
    assert "SixteenRooms" in result.stdout


def test_a_torn_metrics_log_is_cut_back_to_the_checkpoint_at_any_byte(tmp_path):
    """Rows 1..10 written, the checkpoint at update 6; the file torn at random byte offsets (what
    a crash mid-write leaves): a tear past row 6 is recovered to exactly rows 1..6, a tear inside
    rows 1..6 is refused in one line (those rows cannot be recomputed)."""
    rows = [{"update": u, "env_steps": 10 * u, "loss": 0.5 / u} for u in range(1, 11)]
    text = "".join(json.dumps(row) + "\n" for row in rows).encode()
    needed = len("".join(json.dumps(row) + "\n" for row in rows[:6]).encode())
    offsets = random.Random(0).sample(range(len(text)), 60) + [needed - 1, needed, len(text)]
    for offset in offsets:
        path = tmp_path / f"metrics_{offset}.jsonl"
        path.write_bytes(text[:offset])
        log = MetricsLog(path)
        if offset >= needed - 1:   # row 6 whole (its newline may be the torn byte)
            log.truncate_after(6)
            assert log.read() == rows[:6], offset
        else:
            with pytest.raises(CheckpointError, match=r"ends at update \d+, but the checkpoint "
                                                      r"is at update 6: rows \d+-6 are lost"):
                log.truncate_after(6)


def test_a_damaged_line_before_the_end_is_refused_naming_file_and_line(tmp_path):
    path = tmp_path / "metrics.jsonl"
    rows = [json.dumps({"update": u}) for u in range(1, 6)]
    rows[2] = rows[2][:7] + "\x00garbage"
    path.write_text("\n".join(rows) + "\n")
    with pytest.raises(CheckpointError, match=r"metrics.jsonl:3: not a metrics row"):
        MetricsLog(path).truncate_after(5)


def test_resume_recovers_a_torn_last_metrics_line(reference_run, tmp_path, capsys):
    """A crash mid-write leaves half a row after the last checkpoint: --resume drops it and the
    run's metrics equal the uninterrupted run's."""
    run_dir = tmp_path / "torn"
    shutil.copytree(reference_run, run_dir)
    with open(run_dir / "metrics.jsonl", "ab") as f:
        f.write(b'{"update": 99999, "env_st')
    result = in_process(capsys, "train", "--resume", "--run-dir", str(run_dir), "--no-progress", "--no-gifs")
    assert result.returncode == 0, result.stderr
    assert (without_timing(MetricsLog(run_dir / "metrics.jsonl").read())
            == without_timing(MetricsLog(reference_run / "metrics.jsonl").read()))
    lost = tmp_path / "lost"
    shutil.copytree(reference_run, lost)
    lines = (lost / "metrics.jsonl").read_bytes().splitlines(keepends=True)
    (lost / "metrics.jsonl").write_bytes(b"".join(lines[:-3]) + lines[-3][:10])
    result = in_process(capsys, "train", "--resume", "--run-dir", str(lost), "--no-progress", "--no-gifs")
    assert result.returncode != 0
    assert "are lost" in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_the_same_command_with_resume_continues_and_a_changed_flag_is_refused(reference_run,
                                                                              tmp_path, capsys):
    """Resuming as people do it: the training command again, plus --resume, continues the run
    (growing it with --total-steps); a flag that changes the run is refused naming the field
    and both values."""
    run_dir = tmp_path / "again"
    shutil.copytree(reference_run, run_dir)
    longer = [a if a != str(4 * 16 * 200) else str(4 * 16 * 204) for a in TINY]
    result = in_process(capsys, "train", *longer, "--run-dir", str(run_dir), "--resume")
    assert result.returncode == 0, result.stderr
    rows = MetricsLog(run_dir / "metrics.jsonl").read()
    assert [row["update"] for row in rows] == list(range(1, 205))
    assert (without_timing(rows[:200])
            == without_timing(MetricsLog(reference_run / "metrics.jsonl").read()))
    result = in_process(capsys, "train", *TINY, "--seed", "5", "--run-dir", str(run_dir), "--resume")
    assert result.returncode != 0
    message = result.stderr.strip().splitlines()
    assert len(message) == 1 and "seed is 0 there, 5 here" in message[0], result.stderr
