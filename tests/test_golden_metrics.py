"""The same numbers: a tiny run of each variant logs exactly the metrics in its golden file
(``tests/golden/``, recorded by ``tests/golden.py`` on the code before the package's layout
changed), every value equal, timing fields aside. A maze variant and a goal-list variant run in
the default tier, every golden variant in the exhaustive tier (``-m slow``). The default tier
compiles with the test flags, so there each number is compared within ``conftest.py``'s
``TEST_FLAGS_TOLERANCE``; every other selection compares bit for bit on the machine that
recorded the files (``golden.MACHINE_PATH``), within the same tolerance on any other.

Two runs cannot be compared off the recording machine: Goal GAN's TRPO on the point U-maze
without REJECT and on the ant. Its line search accepts or halves a step by comparing a KL and a
loss with their bounds, so a last bit can choose another number of backtracks, and the runs go
apart (on a machine with another CPU: 2.5 backtracks where the file has 2.0 at update 2, a
solve rate of 0.73 against 0.75 at update 4). They are compared bit for bit on the recording
machine, and skipped, saying why, on any other."""

import json

import pytest

from golden import GOLDEN_VARIANTS, MACHINE_PATH, differences, golden_path, read_golden, run_rows

RECORDING_MACHINE = MACHINE_PATH   # for conftest.recorded_numbers

DEFAULT_TIER = {"paired-maze-reject+grad", "goalgan-point-umaze-reject"}
ONLY_ON_THE_RECORDING_MACHINE = {"goalgan-point-umaze-none", "goalgan-ant-none"}


def test_every_golden_variant_has_its_file():
    missing = [v.id for v in GOLDEN_VARIANTS if not golden_path(v).exists()]
    assert not missing, f"no golden file for {missing}: python tests/golden.py record ..."


@pytest.mark.parametrize("variant", [
    pytest.param(v, id=v.id, marks=() if v.id in DEFAULT_TIER else pytest.mark.slow)
    for v in GOLDEN_VARIANTS])
def test_the_metrics_equal_the_golden_file(variant, recorded_numbers):
    if variant.id in ONLY_ON_THE_RECORDING_MACHINE and recorded_numbers:
        pytest.skip("TRPO's line search turns another machine's (or the test flags') last bits "
                    "into other steps: compared on the recording machine only "
                    "(tests/golden/MACHINE.json)")
    found = differences(run_rows(variant), read_golden(variant), **recorded_numbers)
    assert not found, "\n".join(found[:20])


def test_a_tolerance_forgives_only_the_last_bits_of_numbers():
    want = [{"update": 1, "loss": 0.5, "solved": True, "eval": None}]
    assert not differences([{"update": 1, "loss": 0.50001, "solved": True, "eval": None}], want,
                           rtol=1e-4, atol=1e-5)
    assert differences([{"update": 1, "loss": 0.50001, "solved": True, "eval": None}], want)
    for changed in ({"loss": 0.5002}, {"solved": False}, {"eval": 0.0}):
        assert differences([{**want[0], **changed}], want, rtol=1e-4, atol=1e-5), changed


def test_bit_for_bit_is_asked_only_on_the_machine_that_recorded(tmp_path):
    from golden import machine, recorded_on_this_machine
    here = tmp_path / "MACHINE.json"
    here.write_text(json.dumps(machine()))
    assert recorded_on_this_machine(here)
    other = {**machine(), "cpu": {**machine()["cpu"], "flags": "another instruction set"}}
    here.write_text(json.dumps(other))
    assert not recorded_on_this_machine(here)
    assert not recorded_on_this_machine(tmp_path / "none.json")
