"""Every variant the command line offers resumes after a kill: started with ``zone train``,
stopped dead after an update's metrics row and before its checkpoint (so the log runs past the
last checkpoint) and continued with the same command plus ``--resume``, it ends with the
metrics of the run never interrupted, line for line, timing aside.

Real signals, in fresh processes, on the maze: PAIRED+REJECT+GRAD (the default tier) and GRAD-only
(``-m slow``), stopped by SIGTERM, continued with the command zone prints, then killed by SIGKILL
and resumed again. Every variant that spans the teacher table (``variants.SPANNING``: each
algorithm's every ZONE variant on the first world of each kind of loop, its richest on every other
world; ``-m slow``) runs the same command line in the test's own process and
dies at the same moment: an exception that nothing in zone handles, raised where SIGKILL lands,
so the run's files are left as a killed process leaves them (what happens to the process itself
is the signal tests' subject), and each variant's programs compile once, not in three
processes."""

import signal

import jax
import pytest

from variants import SPANNING, Variant, cli_flags, printed_resume_command, rows_of, tiny, \
    train_until, zone_train
from zone import cli
from zone.run import files
from zone.run.files import CHECKPOINT_NAME, read_checkpoint_header
from zone.run.train import Trainer

UPDATES = 6   # a checkpoint every 2 updates, one update per chunk (variants.EVERY_RUN)
QUIET = ("--no-progress", "--no-gifs")
# Through both real faults, one after the other: the paper's main experiment (the default tier),
# and GRAD-only, whose teacher is PAIRED's.
THROUGH_BOTH_FAULTS = (Variant("paired", "maze", "reject+grad"), Variant("grad-only", "maze", "none"))


class Died(BaseException):
    """SIGKILL in the test's own process: the run stops where it is and nothing in zone
    handles it (a ``BaseException``, as the signal would be if it could be caught)."""


def uninterrupted(variant: Variant, run_dir) -> list[dict]:
    Trainer(tiny(variant, UPDATES), run_dir, progress=False).run()
    return rows_of(run_dir)


def checkpoint_update(run_dir) -> int:
    return read_checkpoint_header(run_dir / CHECKPOINT_NAME)[0]["update"]


def kill_then_resume(args: list[str], run_dir, rows: int) -> None:
    """Kills ``zone train ARGS`` the moment its log holds ``rows`` rows, then resumes it with
    the same command plus ``--resume`` (where not already there) to the end."""
    killed = train_until("SIGKILL", rows, *args)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    # It died with its log past its last checkpoint: resume must cut the log back.
    assert len(rows_of(run_dir)) == rows
    assert 1 <= checkpoint_update(run_dir) < rows
    again = args if "--resume" in args else [*args, "--resume"]
    resumed = zone_train(*again)
    assert resumed.returncode == 0, resumed.stderr


def die_in_process_then_resume(monkeypatch, args: list[str], run_dir, rows: int) -> None:
    """``zone train ARGS`` in this process, dead the moment its log holds ``rows`` rows (after
    that update's row, before its checkpoint: the moment ``kill_at.py`` sends SIGKILL), then the
    same command plus ``--resume`` to the end."""
    append = files.MetricsLog.append

    def append_then_die(log, new_rows):
        append(log, new_rows)
        if log.path.name == files.METRICS_NAME and len(log.read()) >= rows:
            raise Died

    with monkeypatch.context() as patched:
        patched.setattr(files.MetricsLog, "append", append_then_die)
        with pytest.raises(Died):
            cli.main(["train", *args])
    assert len(rows_of(run_dir)) == rows
    assert 1 <= checkpoint_update(run_dir) < rows
    assert cli.main(["train", *args, "--resume"]) == 0


@pytest.fixture
def fresh_programs():
    """Each variant's programs let go after its test: one file holds every variant's, more
    than a process can keep mapped (conftest.py)."""
    yield
    jax.clear_caches()


@pytest.mark.parametrize("variant", [pytest.param(v, id=v.id) for v in SPANNING])
def test_a_killed_run_resumes_to_the_uninterrupted_metrics(variant, tmp_path, monkeypatch,
                                                           fresh_programs):
    reference = uninterrupted(variant, tmp_path / "uninterrupted")
    assert len(reference) == UPDATES
    run_dir = tmp_path / "killed"
    die_in_process_then_resume(
        monkeypatch, [*cli_flags(tiny(variant, UPDATES)), "--run-dir", str(run_dir), *QUIET],
        run_dir, rows=3)
    assert rows_of(run_dir) == reference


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
