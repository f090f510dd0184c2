"""The report's comparison tables (``zone.report.tables``) on run folders written by hand: the
pairwise probability of improvement against hand-worked values, the training diagnostics'
windows, the mean of all evaluations, and ``tables.md`` repeating the page's numbers."""

import json
import re

import numpy as np
import pytest

from zone.report.build import build_report
from zone.report.scores import all_evaluations_mean
from zone.report.tables import (Table, comparisons, early_share, markdown_table, whole_run)
from zone.run.config import preset, replace_nested, save

MAZES = ("Maze", "FourRooms")


def write_run(folder, config, rows):
    folder.mkdir(parents=True, exist_ok=True)
    save(config, folder / "config.json")
    (folder / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


def maze_rows(solve, rejection, walls, updates=20, every=5):
    """``updates`` training rows with the given per-update diagnostics (lists or constants),
    and held-out solve rates ``solve`` (one per evaluation) every ``every`` updates."""
    rows, evaluations = [], iter(solve)
    for u in range(1, updates + 1):
        row = {"update": u, "env_steps": 100 * u,
               "zone/rejection_rate": rejection[u - 1] if isinstance(rejection, list) else rejection,
               "zone/grad_norm_mean": 0.1 * u,
               "teacher/wall_fraction": walls[u - 1] if isinstance(walls, list) else walls}
        if u % every == 0:
            value = next(evaluations)
            row.update({f"eval/{m}/solve_rate": value for m in MAZES})
        rows.append(row)
    return rows


def config(algo, zone, seed):
    return replace_nested(preset("cpu", algo), {"zone": zone, "seed": seed, "eval": {"mazes": MAZES}})


def test_pairwise_probability_of_improvement_by_hand():
    # A beats B on every pair but one tie: P(A > B) = (3 wins + 0.5 tie) / 4 pairs = 0.875.
    a = np.array([[0.5], [0.9]])
    b = np.array([[0.5], [0.1]])
    aggregate, pairwise = comparisons("x", {"A": a, "B": b, "empty": np.zeros((0, 1))})
    assert [row[0] for row in aggregate.rows] == ["A", "B"]       # the empty group is left out
    assert pairwise.headers == ("row \\ column", "A", "B")
    assert pairwise.rows[0][1] == "-" and pairwise.rows[1][2] == "-"
    assert pairwise.rows[0][2].startswith("0.875 [") and pairwise.rows[1][1].startswith("0.125 [")
    # The IQM of two scores keeps both (int(0.25 * 2) = 0 dropped each side).
    assert aggregate.rows[0][1].startswith("0.700 [") and aggregate.rows[0][2] == "2"


def test_a_single_seed_gets_no_probability():
    _, pairwise = comparisons("x", {"A": np.array([[1.0]]), "B": np.array([[0.0], [0.5]])})
    assert pairwise.rows[0][2] == "not computed (n = 1)"


def test_windows_of_a_training_metric():
    values = np.arange(1.0, 31.0)              # 30 updates: the first 10% is the first 3
    assert early_share(values) == pytest.approx(2.0)
    assert early_share(np.array([4.0, 5.0])) == 4.0       # at least one update
    assert whole_run(values) == pytest.approx(15.5)
    assert whole_run(np.array([])) is None and early_share(np.array([])) is None
    assert all_evaluations_mean(np.array([0.1, 0.2, 0.6])) == pytest.approx(0.3)


def test_markdown_escapes_bars_and_keeps_every_cell():
    table = Table("t", ("a", "b"), (("x|y", "1"),))
    assert markdown_table(table) == "## t\n\n| a | b |\n| --- | --- |\n| x\\|y | 1 |\n"


def test_the_maze_report_compares_every_variant_and_writes_tables_md(tmp_path):
    runs = tmp_path / "runs"
    # paired+reject rejects less and builds more walls early than paired on every seed, and
    # solves more of the held-out mazes: every pairwise probability is 1 one way, 0 the other.
    for seed in range(3):
        write_run(runs / "paired" / f"seed_{seed}", config("paired", "none", seed),
                  maze_rows([0.1, 0.2, 0.2, 0.3], rejection=0.8, walls=[0.1] * 2 + [0.9] * 18))
        write_run(runs / "paired+reject" / f"seed_{seed}", config("paired", "reject", seed),
                  maze_rows([0.2, 0.5, 0.6, 0.9], rejection=0.3, walls=[0.4] * 2 + [0.0] * 18))
    page = build_report([runs], tmp_path / "out").read_text()
    tables = (tmp_path / "out" / "tables.md").read_text()

    def pairwise_row(text, title, variant):
        section = text.split(f"## {title}: P(row > column)")[1].split("## ")[0]
        return re.search(rf"^\| {re.escape(variant)} \| (.*) \|$", section, re.M).group(1).split(" | ")

    # rows and columns in the groups' order: paired, paired+reject
    assert pairwise_row(tables, "held-out solve rate, mean of all evaluations", "paired+reject") == [
        "1.000 [1.000, 1.000]", "-"]
    assert pairwise_row(tables, "held-out solve rate, final evaluation", "paired") == [
        "-", "0.000 [0.000, 0.000]"]
    assert pairwise_row(tables, "rejection rate, mean over all updates (Figure 5b)", "paired") == [
        "-", "1.000 [1.000, 1.000]"]
    # The first 10% of 20 updates is the first 2: walls 0.1 against 0.4.
    walls = "wall fraction, mean over the first 10% of updates (Figure 5a)"
    assert pairwise_row(tables, walls, "paired+reject") == ["1.000 [1.000, 1.000]", "-"]
    assert re.search(rf"## {re.escape(walls)}: IQM.*?\| paired \| 0\.100 \[0\.100, 0\.100\] \| 3 \|",
                     tables, re.S)
    # The mean of all evaluations (0.55 for paired+reject) is a row of the page's tables too.
    assert "mean of all evaluations" in page
    assert re.search(r"\| paired\+reject \| 0\.550 \[0\.550, 0\.550\] \| 3 \|", tables)
    # The page shows the same tables.
    assert "Every variant against every other" in page and "0.550 [0.550, 0.550]" in page


def test_a_single_dr_run_says_what_it_did_not_measure_instead_of_drawing_empty_axes(tmp_path):
    # DR with a new level per episode logs no rejection rate and no gradient norms: the
    # quick start's report. Its Figure 5b/5c section says so in one line, and with one variant
    # there is nothing to compare.
    rows = [{k: v for k, v in row.items() if not k.startswith("zone/")}
            for row in maze_rows([0.1, 0.3, 0.4, 0.6], rejection=0.0, walls=0.2)]
    write_run(tmp_path / "runs" / "dr", config("dr", "none", 0), rows)
    page = build_report([tmp_path / "runs"], tmp_path / "out").read_text()
    zone_section = page.split("Rejection rate and gradient norm (Figure 5b, 5c)</h2>")[1].split("<h2>")[0]
    assert "Not measured in these runs: no run logs a rejection rate" in zone_section
    assert "<img" not in zone_section
    assert not (tmp_path / "out" / "figures" / "zone.png").exists()
    compare = page.split("Every variant against every other</h2>")[1].split("<h2>")[0]
    assert "One variant (dr): nothing to compare it with" in compare and "<table" not in compare
    assert "1 variant, 1 run." in page
    # The walls were logged: their histogram is drawn.
    assert (tmp_path / "out" / "figures" / "walls.png").exists()
