"""The same numbers: a tiny run of each variant logs exactly the metrics in its golden file
(``tests/golden/``, recorded by ``tests/golden.py`` on the code before the package's layout
changed), every value equal, timing fields aside. A maze variant and a goal-list variant run in
the default tier, every golden variant in the exhaustive tier (``-m slow``)."""

import pytest

from golden import GOLDEN_VARIANTS, differences, golden_path, read_golden, run_rows

DEFAULT_TIER = {"paired-maze-reject+grad", "goalgan-point-umaze-reject"}


def test_every_golden_variant_has_its_file():
    missing = [v.id for v in GOLDEN_VARIANTS if not golden_path(v).exists()]
    assert not missing, f"no golden file for {missing}: python tests/golden.py record ..."


@pytest.mark.production_compile
@pytest.mark.parametrize("variant", [
    pytest.param(v, id=v.id, marks=() if v.id in DEFAULT_TIER else pytest.mark.slow)
    for v in GOLDEN_VARIANTS])
def test_the_metrics_equal_the_golden_file(variant):
    found = differences(run_rows(variant), read_golden(variant))
    assert not found, "\n".join(found[:20])
