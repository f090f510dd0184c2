"""Several seeds in one program: over a few updates each seed's numbers are those of the seed
trained alone to float tolerance (over longer runs training amplifies the batched program's
different rounding: ``benchmarks/seeds_alongside.py``; that a seed is bitwise independent of its
neighbours is ``test_seed_independence.py``), each seed gets a run directory laid out like a
single-seed run, and a killed run resumes."""

import json

import jax
import numpy as np
import pytest

import variants
from variants import Variant
from zone.run.config import TrainConfig, parse_seeds, replace_nested
from zone.run.files import CHECKPOINT_NAME, CheckpointError, MetricsLog
from zone.run.train import TIMING_FIELDS, Trainer, build_curriculum, seed_dir

UPDATES = 4


def tiny(algo: str, zone: str = "none", updates: int = UPDATES) -> TrainConfig:
    """The suite's tiny maze run of ``algo`` and ``zone`` (``variants.tiny``: the programs every
    other file's tiny run of that variant compiles, so a cold suite compiles them once)."""
    return variants.tiny(Variant(algo, "maze", zone), updates)


def rows_of(path):
    return [{k: v for k, v in row.items() if k not in TIMING_FIELDS}
            for row in MetricsLog(path / "metrics.jsonl").read()]


def assert_rows_close(a, b):
    assert len(a) == len(b) == UPDATES
    for x, y in zip(a, b):
        assert x.keys() == y.keys()
        for k in x:
            if x[k] is None or y[k] is None:
                assert x[k] is y[k], k
            else:
                np.testing.assert_allclose(x[k], y[k], rtol=1e-4, atol=1e-5, err_msg=k)


# DR+REJECT holds a vmapped REJECT refill, the case most likely to break under vmap, and its
# two-seed program is the one the tests below share (VMAPPED); PAIRED+REJECT+GRAD's two-seed
# program is a large compile of its own, so it waits for `-m slow` (the suite's budget).
VMAPPED = ("dr", "reject")


@pytest.mark.parametrize("algo,zone", [VMAPPED,
                                       pytest.param("paired", "reject+grad", marks=pytest.mark.slow)])
def test_each_seed_matches_the_seed_run_alone(tmp_path, algo, zone):
    config = tiny(algo, zone)
    Trainer(config, tmp_path / "together", progress=False, seeds=(3, 5)).run()
    alone = replace_nested(config, {"seed": 5})
    Trainer(alone, tmp_path / "alone", progress=False).run()
    together = rows_of(seed_dir(tmp_path / "together", 5))
    assert_rows_close(together, rows_of(tmp_path / "alone"))
    # The other seed really is another run (or the check above proves nothing).
    other = rows_of(seed_dir(tmp_path / "together", 3))
    assert any(abs(a[k] - b[k]) > 1e-4 for a, b in zip(other, together)
               for k in a.keys() & b.keys() if k not in ("update", "env_steps"))


def test_each_seed_directory_is_a_single_seed_run(tmp_path):
    Trainer(tiny("dr"), tmp_path / "run", progress=False, seeds=(0, 1)).run()
    for seed in (0, 1):
        run = seed_dir(tmp_path / "run", seed)
        assert json.loads((run / "config.json").read_text())["seed"] == seed
        assert json.loads((run / "run.json").read_text())["variant"] == "dr"
        assert (run / CHECKPOINT_NAME).exists()
        assert sorted(p.name for p in (run / "images").glob("levels_*.png")) == [
            "levels_0000002.png", "levels_0000004.png"]
        rows = MetricsLog(run / "metrics.jsonl").read()
        assert [r["update"] for r in rows] == list(range(1, UPDATES + 1))
        assert "eval/TrivialMaze/solve_rate" in rows[1] and "eval/TrivialMaze/solve_rate" in rows[3]
    # A seed directory resumes on its own, as a single-seed run would.
    longer = replace_nested(tiny("dr", updates=UPDATES + 2), {"seed": 1})
    Trainer(longer, seed_dir(tmp_path / "run", 1), resume=True, progress=False).run()
    assert len(MetricsLog(seed_dir(tmp_path / "run", 1) / "metrics.jsonl").read()) == UPDATES + 2


def test_the_eager_initialisation_is_the_jitted_one_bit_for_bit(tmp_path):
    # The trainer initialises eagerly (a jitted init holds host callbacks, never cached); each
    # seed's stacked state must still be exactly what the compiled init gives.
    config = tiny("dr")
    trainer = Trainer(config, tmp_path / "run", progress=False, seeds=(0, 1))
    try:
        jitted = jax.jit(build_curriculum(config).init)
        for i, seed in enumerate((0, 1)):
            expected = jax.tree_util.tree_leaves(jitted(jax.random.PRNGKey(seed)))
            got = jax.tree_util.tree_leaves(trainer.seed_state(i))
            assert len(got) == len(expected)
            for a, b in zip(got, expected):
                np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    finally:
        trainer.close()


def test_resumed_seeds_continue_and_disagreeing_checkpoints_are_refused(tmp_path):
    config = tiny(*VMAPPED)
    Trainer(config, tmp_path / "full", progress=False, seeds=(0, 1)).run()
    half = tiny(*VMAPPED, updates=2)
    Trainer(half, tmp_path / "split", progress=False, seeds=(0, 1)).run()
    Trainer(config, tmp_path / "split", resume=True, progress=False, seeds=(0, 1)).run()
    for seed in (0, 1):
        assert_rows_close(rows_of(seed_dir(tmp_path / "split", seed)),
                          rows_of(seed_dir(tmp_path / "full", seed)))
    # Seed 1 moves on alone: the pair no longer agrees, and resuming them together says so.
    longer = replace_nested(tiny(*VMAPPED, updates=UPDATES + 2), {"seed": 1})
    Trainer(longer, seed_dir(tmp_path / "split", 1), resume=True, progress=False).run()
    with pytest.raises(CheckpointError, match="disagree"):
        Trainer(config, tmp_path / "split", resume=True, progress=False, seeds=(0, 1))


def test_parse_seeds():
    assert parse_seeds("0:4") == (0, 1, 2, 3)
    assert parse_seeds("2,7,9") == (2, 7, 9)
    assert parse_seeds([4, 1]) == (4, 1)
    for bad in ("a:b", "3:3", "1;2"):
        with pytest.raises(ValueError, match="seeds"):
            parse_seeds(bad)


def test_wandb_offline_logs_every_seed_without_a_network(tmp_path, monkeypatch):
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    config = replace_nested(tiny(*VMAPPED), {"wandb": True})
    Trainer(config, tmp_path / "run", progress=False, seeds=(0, 1)).run()
    for seed in (0, 1):
        runs = list((seed_dir(tmp_path / "run", seed) / "wandb").glob("offline-run-*"))
        assert len(runs) == 1
        logged = list(runs[0].glob("*.wandb"))
        assert logged and logged[0].stat().st_size > 0
        # metrics.jsonl is written whatever else is on.
        assert len(MetricsLog(seed_dir(tmp_path / "run", seed) / "metrics.jsonl").read()) == UPDATES
