"""A checkpoint written before the package was laid out by job still resumes after it: runs of
4 updates saved by the code at commit 0d17b60 (``tests/data/before_the_move``, one per kind of
loop: the maze's PAIRED+REJECT+GRAD, Goal GAN+REJECT on the point U-maze, PAIRED and Goal GAN on
the point mass), resumed to 6 updates, end with the metrics of a 6-update run of today's code.

Made with ``variants.tiny(variant, 4)`` and ``Trainer(...).run()`` in a checkout of 0d17b60; a
checkpoint is the state's arrays by their paths in the tree (flax's serialisation), so moving a
class to another module does not change it, and this test keeps it so. The default tier compares
within ``conftest.py``'s ``TEST_FLAGS_TOLERANCE`` (its programs compile with the test flags, the
saved updates were computed as users' are), every other selection bit for bit on the machine
that saved them (``RECORDING_MACHINE``), within the tolerance on any other: these were saved on
a machine the folder does not name, so within the tolerance everywhere (their resumed rows
moved by at most 2e-7 relative on a machine with another CPU)."""

import shutil
from pathlib import Path

import pytest

from golden import differences
from variants import Variant, rows_of, tiny
from zone.run.files import read_checkpoint_header
from zone.run.train import Trainer

SAVED = Path(__file__).with_name("data") / "before_the_move"
# The machine that saved them (``golden.machine()``), for conftest.recorded_numbers: none is
# named, so every machine compares within the tolerance.
RECORDING_MACHINE = SAVED / "MACHINE.json"
DEFAULT_TIER = {"paired-maze-reject+grad"}
VARIANTS = (Variant("paired", "maze", "reject+grad"), Variant("goalgan", "point-umaze", "reject"),
            Variant("paired", "point-mass", "none"), Variant("goalgan", "point-mass", "none"))


@pytest.mark.parametrize("variant", [
    pytest.param(v, id=v.id, marks=() if v.id in DEFAULT_TIER else pytest.mark.slow)
    for v in VARIANTS])
def test_a_checkpoint_from_before_the_move_resumes_to_the_same_end(variant, tmp_path,
                                                                   recorded_numbers):
    run_dir = tmp_path / "resumed"
    shutil.copytree(SAVED / variant.id, run_dir)
    assert read_checkpoint_header(run_dir / "checkpoint.zckpt")[0]["update"] == 4
    Trainer(tiny(variant, 6), run_dir, resume=True, progress=False).run()
    Trainer(tiny(variant, 6), tmp_path / "today", progress=False).run()
    assert len(rows_of(run_dir)) == 6
    found = differences(rows_of(run_dir), rows_of(tmp_path / "today"), **recorded_numbers)
    assert not found, "\n".join(found[:20])
