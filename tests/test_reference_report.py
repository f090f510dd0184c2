"""The JaxUED comparison's analysis (``experiments/reference/report.py``) by hand-worked
examples: the plan's verdict rule at its margin, each score's window, JaxUED's rollout records
read as zone's metrics, and a table whose held-out intervals are [0, 0] on both sides calling
itself a floor."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "reference" / "report.py"


@pytest.fixture(scope="module")
def report():
    spec = importlib.util.spec_from_file_location("reference_report", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("low,high,said", [
    (-0.05, 0.05, "same"), (-0.10, 0.05, "inconclusive"), (-0.02, 0.12, "inconclusive"),
    (0.11, 0.30, "differ"), (-0.40, -0.15, "differ"), (-0.20, 0.20, "inconclusive")])
def test_the_verdict_is_the_plans_rule_at_its_margin(report, low, high, said):
    assert report.MARGIN == 0.10
    assert report.verdict(low, high) == said


def test_scores_are_the_last_window_and_the_last_evaluations(report):
    window = report.WINDOW
    solve = np.r_[np.zeros(10), np.full(window - 1, 0.5), np.nan]   # no episode in the last one
    run = {"solve_rate": solve, "return": solve,
           "held_out": {"A": [(61, 0.0), (122, 0.2), (183, 0.4)],
                        "B": [(61, 1.0), (122, 1.0), (183, 0.0)]}}
    np.testing.assert_allclose(report.scores([run], "solve_rate"), [[0.5]])
    # The last two evaluations per maze, mazes in name order.
    np.testing.assert_allclose(report.scores([run], "held_out"), [[0.3, 0.5]])


def test_jaxued_rollouts_read_as_solve_rate_and_return_per_finished_episode(report, tmp_path):
    rollouts = [{"episodes": 4, "solves": 1, "return_sum": 0.8},
                {"episodes": 0, "solves": 0, "return_sum": 0.0}]
    (tmp_path / "train.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rollouts))
    (tmp_path / "eval.jsonl").write_text(json.dumps(
        {"num_updates": 61, "solve_rate/mean": 0.5, "solve_rate/A": 0.5}) + "\n")
    curves = report.jaxued_curves(tmp_path)
    np.testing.assert_allclose(curves["solve_rate"], [0.25, np.nan])
    np.testing.assert_allclose(curves["return"], [0.2, np.nan])
    assert curves["held_out"] == {"A": [(61, 0.5)]}


def test_a_table_of_zeros_calls_itself_a_floor(report, tmp_path, monkeypatch, capsys):
    def zone_run(folder: Path, solve: float) -> None:
        folder.mkdir(parents=True)
        rows = [{"update": u, "student/solve_rate": solve, "student/return": solve / 2,
                 **({"eval/A/solve_rate": 0.0} if u % 61 == 0 else {})}
                for u in range(1, 123)]
        (folder / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        (folder / "config.json").write_text(json.dumps({"eval": {"mazes": ["A"]}}))

    def jaxued_run(folder: Path, solves: int) -> None:
        folder.mkdir(parents=True)
        (folder / "train.jsonl").write_text(
            "".join(json.dumps({"episodes": 4, "solves": solves, "return_sum": solves / 2}) + "\n"
                    for _ in range(122)))
        (folder / "eval.jsonl").write_text("".join(
            json.dumps({"num_updates": u, "solve_rate/mean": 0.0, "solve_rate/A": 0.0}) + "\n"
            for u in (61, 122)))

    for seed in range(3):
        zone_run(tmp_path / "zone" / "dr" / f"seed_{seed}", 0.5)
        jaxued_run(tmp_path / "jaxued" / "dr" / f"seed_{seed}", 2)
    monkeypatch.setattr(report, "LOGS", tmp_path)
    monkeypatch.setattr(report, "ALGOS", ("dr",))
    monkeypatch.setattr(report, "SAMPLES", 200)
    report.report(tmp_path / "figures")
    table = capsys.readouterr().out
    assert "| dr | training solve rate | 0.500 [0.500, 0.500] | 0.500 [0.500, 0.500] | " \
           "+0.000 [+0.000, +0.000] | same |" in table
    assert "| dr | held-out solve rate |" in table
    assert "same (a floor: 0 of 3 zone scores and 0 of 3 JaxUED scores above 0) |" in table
    # Training scores above 0 are no floor.
    assert table.count("a floor") == 1
    assert (tmp_path / "figures" / "curves.png").stat().st_size > 1000
