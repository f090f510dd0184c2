"""Seeds trained in one program (``--seeds``) do not leak into each other, on every loop: seed 1
logs bitwise the same metrics beside seed 0 as beside seed 5.

That is the property that matters for a study: a seed's numbers do not depend on which seeds
share its program. The batched program does not round exactly as the single-seed one, so a seed
trained alongside others is not bitwise the seed trained alone (``benchmarks/seeds_alongside.py``
measures by how much, per loop; docs/guides/seeds-sweeps-report.md states it).

The default tier checks one variant of each kind of loop, the exhaustive tier (``-m slow``)
every entry of the teacher table on every world (``variants.PAIRS``)."""

import pytest

from variants import PAIRS, rows_of, tiny
from zone.run.train import Trainer, seed_dir

UPDATES = 4
DEFAULT_TIER = {"paired-maze-reject+grad", "goalgan-point-umaze-reject",
                "paired-point-mass-reject+grad", "goalgan-point-mass-reject"}


@pytest.mark.parametrize("variant", [
    pytest.param(v, id=v.id, marks=() if v.id in DEFAULT_TIER else pytest.mark.slow)
    for v in PAIRS])
def test_a_seed_logs_the_same_bits_whichever_seed_shares_its_program(variant, tmp_path):
    config = tiny(variant, UPDATES)
    for seeds in ((0, 1), (5, 1)):
        Trainer(config, tmp_path / str(seeds[0]), progress=False, seeds=seeds).run()
    beside_0, beside_5 = rows_of(seed_dir(tmp_path / "0", 1)), rows_of(seed_dir(tmp_path / "5", 1))
    assert len(beside_0) == UPDATES
    assert beside_0 == beside_5
    # The neighbours really are other runs (or the check above proves nothing).
    assert rows_of(seed_dir(tmp_path / "0", 0)) != rows_of(seed_dir(tmp_path / "5", 5))
