"""The same numbers: a tiny run of each variant logs exactly the metrics in its golden file
(``tests/golden/``, recorded by ``tests/golden.py`` on the code before the package's layout
changed), every value equal, timing fields aside. A maze variant and a goal-list variant run in
the default tier, every golden variant in the exhaustive tier (``-m slow``). The default tier
compiles with the test flags, so there each number is compared within ``conftest.py``'s
``TEST_FLAGS_TOLERANCE``; every other selection compares bit for bit."""

import pytest

from golden import GOLDEN_VARIANTS, differences, golden_path, read_golden, run_rows

DEFAULT_TIER = {"paired-maze-reject+grad", "goalgan-point-umaze-reject"}


def test_every_golden_variant_has_its_file():
    missing = [v.id for v in GOLDEN_VARIANTS if not golden_path(v).exists()]
    assert not missing, f"no golden file for {missing}: python tests/golden.py record ..."


@pytest.mark.parametrize("variant", [
    pytest.param(v, id=v.id, marks=() if v.id in DEFAULT_TIER else pytest.mark.slow)
    for v in GOLDEN_VARIANTS])
def test_the_metrics_equal_the_golden_file(variant, recorded_numbers):
    found = differences(run_rows(variant), read_golden(variant), **recorded_numbers)
    assert not found, "\n".join(found[:20])


def test_a_tolerance_forgives_only_the_last_bits_of_numbers():
    want = [{"update": 1, "loss": 0.5, "solved": True, "eval": None}]
    assert not differences([{"update": 1, "loss": 0.50001, "solved": True, "eval": None}], want,
                           rtol=1e-4, atol=1e-5)
    assert differences([{"update": 1, "loss": 0.50001, "solved": True, "eval": None}], want)
    for changed in ({"loss": 0.5002}, {"solved": False}, {"eval": 0.0}):
        assert differences([{**want[0], **changed}], want, rtol=1e-4, atol=1e-5), changed
