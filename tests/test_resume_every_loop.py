"""Every variant the command line offers resumes after a kill: started with ``zone train``,
stopped dead after an update's metrics row and before its checkpoint (so the log runs past the
last checkpoint) and continued with the same command plus ``--resume``, it ends with the
metrics of the run never interrupted, line for line, timing aside.

Real signals, in fresh processes, on the maze: PAIRED+REJECT+GRAD (the default tier) and GRAD-only
(``-m slow``), stopped by SIGTERM, continued with the command zone prints, then killed by SIGKILL
and resumed again (that last resume in the test's process, beside the uninterrupted run). Every variant that spans the teacher table (``variants.SPANNING``: each
algorithm's every ZONE variant on the first world of each kind of loop, its richest on every other
world; ``-m slow``) runs the same command line in the test's own process, and its run directory
is copied the moment SIGKILL would land: the files a killed process leaves (what is on disk;
the lock's ``flock`` is not copied, as a dead process's is dropped), while the run goes on to
be the uninterrupted reference. The copy is then resumed. What happens to the process itself is
the signal tests' subject; here each variant's programs are built by two trainers in one
process, not by three processes: the second loads them from the compilation cache, except a
goal domain's MuJoCo programs, whose host callbacks JAX's persistent cache never keeps."""

import shutil
import signal

import jax
import pytest

from variants import SPANNING, Variant, cli_flags, printed_resume_command, rows_of, tiny, \
    train_until
from zone import cli
from zone.run import files
from zone.run.files import CHECKPOINT_NAME, read_checkpoint_header
from zone.run.train import Trainer, forget_programs

UPDATES = 6   # a checkpoint every 2 updates, one update per chunk (variants.EVERY_RUN)
QUIET = ("--no-progress", "--no-gifs")
# Through both real faults, one after the other: the paper's main experiment (the default tier),
# and GRAD-only, whose teacher is PAIRED's.
THROUGH_BOTH_FAULTS = (Variant("paired", "maze", "reject+grad"), Variant("grad-only", "maze", "none"))


def uninterrupted(variant: Variant, run_dir) -> list[dict]:
    Trainer(tiny(variant, UPDATES), run_dir, progress=False).run()
    return rows_of(run_dir)


def checkpoint_update(run_dir) -> int:
    return read_checkpoint_header(run_dir / CHECKPOINT_NAME)[0]["update"]


def assert_killed_past_its_checkpoint(run_dir, rows: int) -> None:
    """The run died with ``rows`` rows in its log, past its last checkpoint: resume must cut
    the log back."""
    assert len(rows_of(run_dir)) == rows
    assert 1 <= checkpoint_update(run_dir) < rows


def kill_then_resume(args: list[str], run_dir, rows: int) -> None:
    """Kills ``zone train ARGS`` the moment its log holds ``rows`` rows, then resumes it with
    the same command plus ``--resume`` (where not already there) to the end: in this process,
    where the uninterrupted run compiled the programs (what a killed process leaves is on disk;
    a dead process's lock is dropped)."""
    killed = train_until("SIGKILL", rows, *args)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    assert_killed_past_its_checkpoint(run_dir, rows)
    again = args if "--resume" in args else [*args, "--resume"]
    assert cli.main(["train", *again]) == 0


def run_copying_the_killed_files(monkeypatch, args: list[str], run_dir, killed_dir,
                                 rows: int) -> None:
    """``zone train ARGS`` in this process, to the end, its run directory copied to
    ``killed_dir`` the moment its log holds ``rows`` rows (after that update's row, before its
    checkpoint: the moment ``kill_at.py`` sends SIGKILL)."""
    append = files.MetricsLog.append

    def append_then_copy(log, new_rows):
        append(log, new_rows)
        if (log.path == run_dir / files.METRICS_NAME and len(log.read()) == rows
                and not killed_dir.exists()):
            shutil.copytree(run_dir, killed_dir)

    with monkeypatch.context() as patched:
        patched.setattr(files.MetricsLog, "append", append_then_copy)
        assert cli.main(["train", *args, "--run-dir", str(run_dir)]) == 0


@pytest.fixture
def fresh_programs():
    """Each variant's programs let go after its test: one file holds every variant's, more
    than a process can keep mapped (conftest.py)."""
    yield
    forget_programs()
    jax.clear_caches()


@pytest.mark.parametrize("variant", [pytest.param(v, id=v.id) for v in SPANNING])
def test_a_killed_run_resumes_to_the_uninterrupted_metrics(variant, tmp_path, monkeypatch,
                                                           fresh_programs):
    args = [*cli_flags(tiny(variant, UPDATES)), *QUIET]
    run_dir, killed = tmp_path / "uninterrupted", tmp_path / "killed"
    run_copying_the_killed_files(monkeypatch, args, run_dir, killed, rows=3)
    reference = rows_of(run_dir)
    assert len(reference) == UPDATES
    assert_killed_past_its_checkpoint(killed, rows=3)
    assert cli.main(["train", *args, "--run-dir", str(killed), "--resume"]) == 0
    assert rows_of(killed) == reference


@pytest.mark.parametrize("variant", THROUGH_BOTH_FAULTS, ids=lambda v: v.id)
def test_sigterm_then_sigkill_and_the_printed_command_resumes(variant, tmp_path):
    reference = uninterrupted(variant, tmp_path / "uninterrupted")
    run_dir = tmp_path / "run"
    args = [*cli_flags(tiny(variant, UPDATES)), "--run-dir", str(run_dir), *QUIET]
    stopped = train_until("SIGTERM", 3, *args)
    assert stopped.returncode == 128 + signal.SIGTERM, stopped.stderr
    assert f"stopped by SIGTERM after update 3 of {UPDATES}" in stopped.stderr
    assert checkpoint_update(run_dir) == 3
    # The command zone printed, killed in its turn past its first checkpoint, then resumed.
    kill_then_resume(printed_resume_command(stopped.stderr), run_dir, rows=5)
    assert rows_of(run_dir) == reference
