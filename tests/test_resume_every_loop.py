"""Every variant the command line offers resumes after a kill: started with ``zone train``,
killed (SIGKILL after an update's metrics row and before its checkpoint, so the log runs past
the last checkpoint) and continued with the same command plus ``--resume``, it ends with the
metrics of the run never interrupted, line for line, timing aside.

The default tier runs one variant of each kind of loop: on the maze, PAIRED's and GRAD-only's
runs through a stop by SIGTERM (continued with the command zone prints) and then a SIGKILL of
the resumed run; the exhaustive tier (``-m slow``) runs every variant (``variants.VARIANTS``: each
algorithm, world and ZONE variant of the teacher table)."""

import signal

import pytest

from variants import VARIANTS, Variant, cli_flags, printed_resume_command, rows_of, tiny, \
    train_until, zone_train
from zone.run.files import CHECKPOINT_NAME, read_checkpoint_header
from zone.run.train import Trainer

UPDATES = 6   # a checkpoint every 2 updates, one update per chunk (variants.EVERY_RUN)
QUIET = ("--no-progress", "--no-gifs")
# The maze's PPO loop is in the default tier through THROUGH_BOTH_FAULTS below.
DEFAULT_TIER = {"goalgan-point-umaze-none", "paired-point-mass-reject+grad",
                "goalgan-point-mass-reject"}
# Through both faults, one after the other, in the default tier: the paper's main experiment,
# and GRAD-only, whose teacher is PAIRED's.
THROUGH_BOTH_FAULTS = (Variant("paired", "maze", "reject+grad"), Variant("grad-only", "maze", "none"))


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


@pytest.mark.parametrize("variant", [
    pytest.param(v, id=v.id, marks=() if v.id in DEFAULT_TIER else pytest.mark.slow)
    for v in VARIANTS])
def test_a_killed_run_resumes_to_the_uninterrupted_metrics(variant, tmp_path):
    reference = uninterrupted(variant, tmp_path / "uninterrupted")
    assert len(reference) == UPDATES
    run_dir = tmp_path / "killed"
    kill_then_resume([*cli_flags(tiny(variant, UPDATES)), "--run-dir", str(run_dir), *QUIET],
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
