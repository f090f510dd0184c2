"""Nothing a user does loses a run: one writer per folder, two checkpoints, the non-finite guard,
graceful interruption, and failed writes (issue 11). Real processes, real signals and, where
this machine lets the test mount one, a real full or read-only filesystem."""

import errno
import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import tensorboardX

import command_line
from test_training import TINY, without_timing
from zone.run import files
from zone.run.config import from_dict
from zone.run.files import (CHECKPOINT_NAME, PREVIOUS_CHECKPOINT_NAME, MetricsLog,
                            read_checkpoint_header)
from zone.run.lock import LOCK_NAME, FolderLock, FolderInUseError, read_holder
from zone.run.guards import StopOnSignal
from zone.run.train import NonFiniteError, Trainer

TINY_UPDATES = 200


def start_training(run_dir: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "zone.cli", "train", *TINY, "--run-dir",
                             str(run_dir), *extra],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def wait_for_rows(proc: subprocess.Popen, run_dir: Path, rows: int, timeout: float = 180):
    """Waits until the run has logged ``rows`` rows and checkpointed, while it still runs."""
    log, deadline = MetricsLog(run_dir / "metrics.jsonl"), time.time() + timeout
    while time.time() < deadline and proc.poll() is None:
        if (run_dir / CHECKPOINT_NAME).exists() and log.path.exists() and \
                len(log.path.read_text().splitlines()) >= rows:
            return
        time.sleep(0.005)
    raise AssertionError(f"the run ended (or stalled) before {rows} rows: "
                         f"{proc.poll()} {proc.stderr.read() if proc.poll() is not None else ''}")


def in_process(capsys, *args: str) -> tuple[int, str]:
    """``zone ARGS`` run in this process (its JAX programs come from the compilation cache):
    (exit status, stderr)."""
    result = command_line.in_process(capsys, *args)
    return result.returncode, result.stderr


def one_line(stderr: str) -> str:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    return lines[0]


def tiny_config():
    import tyro

    import zone.cli as cli
    return tyro.cli(cli.Train, args=TINY).config


# -- one writer per folder --------------------------------------------------------------------

def test_a_second_writer_is_refused_and_a_dead_writers_lock_taken_over(reference_run, tmp_path,
                                                                       capsys):
    run_dir = tmp_path / "run"
    long_run = ["--total-steps", str(4 * 16 * 100_000)]  # outlives the second process's start
    first = start_training(run_dir, *long_run)
    wait_for_rows(first, run_dir, 10)
    holder = read_holder(run_dir / LOCK_NAME)
    assert holder["pid"] == first.pid and holder["what"] == "zone train"

    # The case: a second `zone train --resume` on the same directory while the first
    # runs. It used to interleave its rows with the first's; now it stops at once.
    # (This test's own process is the second writer.)
    status, stderr = in_process(capsys, "train", *TINY, *long_run, "--resume", "--run-dir",
                                str(run_dir))
    line = one_line(stderr)
    assert status == 2 and f"PID {first.pid}" in line and "in use" in line
    status, stderr = in_process(capsys, "eval", str(run_dir))
    assert status == 2 and f"PID {first.pid}" in one_line(stderr)
    assert first.poll() is None, "the first run must still be running for the checks above"

    first.kill()
    first.wait()
    assert read_holder(run_dir / LOCK_NAME)["pid"] == first.pid  # left behind by SIGKILL
    # A writer that finds the dead one's lock takes it over; here it resumes the run to the
    # reference's length.
    status, stderr = in_process(capsys, "train", "--resume", "--total-steps",
                                str(4 * 16 * TINY_UPDATES), "--run-dir", str(run_dir),
                                "--no-progress", "--no-gifs")
    assert status == 0, stderr
    assert "taking over" in stderr and f"PID {first.pid}" in stderr
    # One run's rows (a second writer would have interleaved its own), recomputed past the
    # checkpoint to exactly the reference's.
    rows = MetricsLog(run_dir / "metrics.jsonl").read()
    assert without_timing(rows[:TINY_UPDATES]) == \
        without_timing(MetricsLog(reference_run / "metrics.jsonl").read())
    assert read_holder(run_dir / LOCK_NAME) == {}  # released cleanly at the end


def test_a_sweep_folder_has_one_driver(tmp_path, capsys):
    out = tmp_path / "sweep"
    holder = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(f"""
            import sys, time
            from zone.run.lock import FolderLock
            lock = FolderLock({str(out)!r}, "zone sweep").acquire()
            print("held", flush=True)
            time.sleep(120)
        """)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        spec = tmp_path / "spec.toml"
        spec.write_text('preset = "cpu"\nseeds = "0:1"\ncells = [{algo = "dr"}]\n')
        status, stderr = in_process(capsys, "sweep", str(spec), "--out", str(out), "--no-progress")
        line = one_line(stderr)
        assert status == 2 and f"PID {holder.pid}" in line and "zone sweep" in line
    finally:
        holder.kill()
        holder.wait()


def test_the_lock_within_one_process(tmp_path):
    with FolderLock(tmp_path, "zone train"):
        with pytest.raises(FolderInUseError, match=f"PID {os.getpid()}"):
            FolderLock(tmp_path, "zone eval").acquire()
    with FolderLock(tmp_path, "zone eval") as again:  # released: free again
        assert again.held


def test_a_lock_that_cannot_be_written_stops_in_one_line_naming_it(tmp_path, monkeypatch):
    # A full disk met while the lock records its holder (at a run's very start) once stopped
    # with "a file: No space left on device" (benchmarks/faults.py found it).
    from zone.run import lock as lock_module

    def full(fd, data, offset):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(lock_module.os, "pwrite", full)
    with pytest.raises(files.RunFileError, match=rf"{tmp_path / LOCK_NAME}: .*\(ENOSPC\)"):
        FolderLock(tmp_path, "zone train").acquire()


# -- two checkpoints --------------------------------------------------------------------------

def test_a_damaged_latest_checkpoint_falls_back_to_the_previous(reference_run, tmp_path, capsys):
    run_dir = tmp_path / "run"
    # 10 updates, then resumed to 20: the reference run's first 20 rows (--total-steps changes
    # no number of the tiny run), but for the evaluation a run makes at its end.
    status, stderr = in_process(capsys, "train", *TINY, "--total-steps", str(4 * 16 * 10),
                                "--run-dir", str(run_dir))
    assert status == 0, stderr
    latest, previous = run_dir / CHECKPOINT_NAME, run_dir / PREVIOUS_CHECKPOINT_NAME
    assert read_checkpoint_header(latest)[0]["update"] == 10
    assert read_checkpoint_header(previous)[0]["update"] == 8
    damaged = bytearray(latest.read_bytes())
    damaged[-7] ^= 0x10
    latest.write_bytes(bytes(damaged))

    status, stderr = in_process(capsys, "train", "--resume", "--total-steps", str(4 * 16 * 20),
                                "--run-dir", str(run_dir), "--no-progress", "--no-gifs")
    assert status == 0, stderr
    warning = one_line(stderr)
    assert "checksum" in warning and PREVIOUS_CHECKPOINT_NAME in warning
    assert (run_dir / files.DAMAGED_CHECKPOINT_NAME).exists()
    rows = without_timing(MetricsLog(run_dir / "metrics.jsonl").read())
    assert [row["update"] for row in rows] == list(range(1, 21))
    rows[-1] = {k: v for k, v in rows[-1].items() if not k.startswith("eval/")}
    assert rows == without_timing(MetricsLog(reference_run / "metrics.jsonl").read())[:20]


def test_a_save_that_died_between_its_renames_resumes_from_the_previous(reference_run, tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    for name in ("config.json", "metrics.jsonl"):
        (run_dir / name).write_bytes((reference_run / name).read_bytes())
    (run_dir / PREVIOUS_CHECKPOINT_NAME).write_bytes((reference_run / CHECKPOINT_NAME).read_bytes())
    config = from_dict(json.loads((reference_run / "config.json").read_text()))
    trainer = Trainer(config, run_dir, resume=True, progress=False)
    assert trainer.start_update == TINY_UPDATES
    trainer.close()


def test_a_writer_killed_mid_write_leaves_no_file_behind_once_resumed(reference_run, tmp_path):
    # What a SIGKILL inside write_atomic leaves: the new file half written under a temporary
    # name (each process its own). Left there, every kill during a checkpoint would cost a copy
    # of the state's bytes until the disk filled (benchmarks/faults.py found it).
    run_dir = tmp_path / "run"
    shutil.copytree(reference_run, run_dir)
    stale = [run_dir / f".{CHECKPOINT_NAME}.4242.tmp", run_dir / "images" / ".levels.png.7.tmp"]
    for path in stale:
        path.write_bytes(b"half a file")
    kept = run_dir / "images" / "notes.tmp"   # not one of write_atomic's: left alone
    kept.write_bytes(b"mine")
    config = from_dict(json.loads((reference_run / "config.json").read_text()))
    Trainer(config, run_dir, resume=True, progress=False).close()
    assert not any(path.exists() for path in stale)
    assert kept.exists()


# -- the non-finite guard ---------------------------------------------------------------------

class NaNFrom:
    """A curriculum whose protagonist's parameters turn NaN from update ``at`` on (the
    injected fault)."""

    def __init__(self, curriculum, at: int):
        self.curriculum, self.at = curriculum, at

    def __getattr__(self, name):
        return getattr(self.curriculum, name)

    def run(self, state, num_updates):
        state, metrics, tasks = self.curriculum.run(state, num_updates)
        poison = state.update >= self.at
        params = jax.tree_util.tree_map(lambda x: jnp.where(poison, jnp.nan, x),
                                        state.students.params)
        return state.replace(students=state.students.replace(params=params)), metrics, tasks


@pytest.mark.parametrize("allow", [False, True])
def test_a_nan_stops_the_run_keeping_the_last_good_checkpoint(tmp_path, allow):
    config = tiny_config()
    trainer = Trainer(config, tmp_path, progress=False, allow_nonfinite=allow)
    trainer.curriculum = NaNFrom(trainer.curriculum, at=7)
    if allow:
        trainer.run()
        assert MetricsLog(tmp_path / "metrics.jsonl").read()[-1]["update"] == TINY_UPDATES
        return
    with pytest.raises(NonFiniteError) as stopped:
        trainer.run()
    message = str(stopped.value)
    # Chunks of 2 updates: the NaN appears in update 7, which the chunk of updates 7-8 holds.
    assert message.startswith("updates 7-8: students.params") and "not finite" in message
    assert "\n" not in message
    rows = MetricsLog(tmp_path / "metrics.jsonl").read()
    assert rows[-1]["update"] == 6
    header, _ = read_checkpoint_header(tmp_path / CHECKPOINT_NAME)
    assert header["update"] == 6
    restored = Trainer(config, tmp_path, resume=True, progress=False)
    assert restored.start_update == 6
    assert all(np.isfinite(x).all() for x in jax.tree_util.tree_leaves(restored.state.students))
    restored.close()


def test_a_real_divergence_is_caught_through_the_command_line(tmp_path, capsys):
    # No injection: Adam's steps of about the learning rate, 1e38, overflow float32 within a
    # few updates.
    status, stderr = in_process(capsys, "train", *TINY, "--ppo.learning-rate", "1e38",
                                "--run-dir", str(tmp_path / "r"))
    line = one_line(stderr)
    assert status == 2 and re.match(r"zone: updates? \d+", line) and "not finite" in line


# -- graceful interruption --------------------------------------------------------------------

def test_sigterm_checkpoints_and_the_printed_command_resumes(reference_run, tmp_path, capsys):
    run_dir = tmp_path / "run"
    proc = start_training(run_dir, "--seed", "0")
    wait_for_rows(proc, run_dir, 15)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    stopped = re.search(r"stopped by SIGTERM after update (\d+) of 200.*Continue with: (.*)$",
                        stderr, re.M)
    assert stopped, stderr
    update = int(stopped.group(1))
    assert update < TINY_UPDATES
    assert read_checkpoint_header(run_dir / CHECKPOINT_NAME)[0]["update"] == update
    assert MetricsLog(run_dir / "metrics.jsonl").read()[-1]["update"] == update

    command = shlex.split(stopped.group(2))
    assert command[:2] == ["zone", "train"] and command[-1] == "--resume"
    status, stderr = in_process(capsys, *command[1:])
    assert status == 0, stderr
    assert without_timing(MetricsLog(run_dir / "metrics.jsonl").read()) == \
        without_timing(MetricsLog(reference_run / "metrics.jsonl").read())


def test_a_second_signal_stops_at_once():
    program = textwrap.dedent("""
        import os, signal, sys, time
        from zone.run.guards import StopOnSignal
        with StopOnSignal(True) as stop:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.2)
            print(stop.signal_name, flush=True)
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)
            print("still running", flush=True)
    """)
    done = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True,
                          timeout=60)
    assert done.stdout.splitlines() == ["SIGINT"]
    assert done.returncode == -signal.SIGTERM
    assert "a second signal stops at once" in done.stderr


def test_signal_handlers_are_restored():
    before = signal.getsignal(signal.SIGTERM)
    with StopOnSignal(True):
        assert signal.getsignal(signal.SIGTERM) != before
    assert signal.getsignal(signal.SIGTERM) == before


# -- failed writes ----------------------------------------------------------------------------

def failing_fsync(code: int, word: str):
    """An os.fsync that fails with ``code`` for the files whose names hold ``word``, as a full,
    forbidden or read-only disk makes a write fail."""
    real = os.fsync

    def fsync(fd):
        if word in Path(os.readlink(f"/proc/self/fd/{fd}")).name:
            raise OSError(code, os.strerror(code))
        return real(fd)
    return fsync


def test_a_failed_checkpoint_write_stops_in_one_line_keeping_the_previous(tmp_path, monkeypatch,
                                                                          capsys):
    trained = tmp_path / "trained"
    status, stderr = in_process(capsys, "train", *TINY, "--total-steps", str(4 * 16 * 10),
                                "--run-dir", str(trained))
    assert status == 0, stderr
    for code in (errno.ENOSPC, errno.EACCES, errno.EROFS):
        run_dir = tmp_path / errno.errorcode[code]
        shutil.copytree(trained, run_dir)
        before = (run_dir / CHECKPOINT_NAME).read_bytes()
        with monkeypatch.context() as patched:
            patched.setattr(files.os, "fsync", failing_fsync(code, "checkpoint"))
            status, stderr = in_process(capsys, "train", *TINY, "--total-steps",
                                        str(4 * 16 * 20), "--resume", "--run-dir", str(run_dir))
        line = one_line(stderr)
        assert status == 2 and str(run_dir / CHECKPOINT_NAME) in line
        assert os.strerror(code) in line and errno.errorcode[code] in line
        assert (run_dir / CHECKPOINT_NAME).read_bytes() == before  # the last good one, intact
        assert read_checkpoint_header(run_dir / CHECKPOINT_NAME)[0]["update"] == 10
        assert not list(run_dir.glob(".*.tmp"))


def test_a_failed_picture_write_stops_in_one_line_naming_the_picture(tmp_path, monkeypatch,
                                                                     capsys):
    # The levels' picture was written outside write_atomic once, and a full disk there stopped
    # the run with "a file: No space left on device" (benchmarks/faults.py found it).
    monkeypatch.setattr(files.os, "fsync", failing_fsync(errno.ENOSPC, "levels_"))
    run_dir = tmp_path / "run"
    status, stderr = in_process(capsys, "train", *TINY, "--total-steps", str(4 * 16 * 100),
                                "--run-dir", str(run_dir))
    line = one_line(stderr)
    assert status == 2 and str(run_dir / "images" / "levels_0000100.png") in line
    assert "ENOSPC" in line
    assert not list((run_dir / "images").glob(".*.tmp"))


def test_a_failed_metrics_write_stops_in_one_line(tmp_path, monkeypatch, capsys):
    real_open = open

    def open_(path, mode="r", *args, **kwargs):
        if Path(path).name == "metrics.jsonl" and "a" in mode:
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), str(path))
        return real_open(path, mode, *args, **kwargs)

    def failing_close(writer):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(files, "open", open_, raising=False)
    # On a full disk closing the loggers fails too (tensorboard's last flush), with no file
    # named: the first failure is the one the line reports. (It once read "a file: No space
    # left on device", when the real full disk's first failure was the metrics' or the
    # checkpoint's.)
    monkeypatch.setattr(tensorboardX.SummaryWriter, "close", failing_close)
    status, stderr = in_process(capsys, "train", *TINY, "--run-dir", str(tmp_path / "run"))
    line = one_line(stderr)
    assert status == 2 and "metrics.jsonl" in line and "EACCES" in line


@pytest.fixture
def small_filesystem(tmp_path):
    """A 16 MB tmpfs at tmp_path/fs, where this machine lets the test mount one."""
    where = tmp_path / "fs"
    where.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(where)],
                             capture_output=True)
    if mounted.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (the injected-error tests cover the same paths)")
    yield where
    subprocess.run(["umount", "-l", str(where)], capture_output=True)


def test_a_real_full_disk_stops_cleanly_and_the_run_resumes(reference_run, small_filesystem,
                                                            capsys):
    # (A read-only remount is refused while the run holds files open, so EROFS is injected
    # above instead.)
    run_dir = small_filesystem / "run"
    proc = start_training(run_dir)
    wait_for_rows(proc, run_dir, 10)
    filler = small_filesystem / "filler"
    with open(filler, "wb") as f:
        try:
            while True:
                f.write(b"\0" * (1 << 16))
                f.flush()
        except OSError:
            pass
    _, stderr = proc.communicate(timeout=120)
    line = one_line(stderr)
    assert proc.returncode == 2, stderr
    assert "ENOSPC" in line and str(run_dir) in line
    # The checkpoint left behind checks out, and the run resumes once there is room again.
    filler.unlink()
    assert read_checkpoint_header(run_dir / CHECKPOINT_NAME)[0]["update"] >= 2
    status, stderr = in_process(capsys, "train", "--resume", "--run-dir", str(run_dir),
                                "--no-progress", "--no-gifs")
    assert status == 0, stderr
    assert without_timing(MetricsLog(run_dir / "metrics.jsonl").read()) == \
        without_timing(MetricsLog(reference_run / "metrics.jsonl").read())
