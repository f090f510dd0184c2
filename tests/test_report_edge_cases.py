"""The report on what real folders hold, from run folders written by hand: folders that are not
(usable) runs, skipped with their reason; a run in progress with a torn last line; runs of
different lengths; metrics missing or not finite; a single seed (n = 1); a single evaluation
(drawn as a marker); and the tables' mean of the last quarter of evaluations, checked by hand
on the maze, goal and domain pages."""

import html
import json
import math
import re

import numpy as np
import pytest

from zone.report.build import build_report
from zone.run.config import preset, replace_nested, save

MAZES = ("Maze", "FourRooms")
# A cpu-preset PAIRED run's five consecutive evaluations on Maze (issue 11): the final one says
# 0.98, the last quarter (the last two of five) 0.74.
SWINGING = (0.06, 0.14, 0.56, 0.50, 0.98)
STEPS_PER_EVALUATION = 1000
TORN_LINE = '{"update": 9, "env_steps": 90'


def solve_key(maze):
    """The metric of the held-out solve rate on ``maze``."""
    return f"eval/{maze}/solve_rate"


def write_run(folder, config, rows, tail=""):
    """A run folder: ``config`` as config.json, ``rows`` as metrics.jsonl, then ``tail``."""
    folder.mkdir(parents=True, exist_ok=True)
    save(config, folder / "config.json")
    (folder / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows) + tail)
    return folder


def maze_config(seed, algo="paired", zone="none"):
    """The cpu preset of ``algo`` evaluated on MAZES."""
    return replace_nested(preset("cpu", algo), {"zone": zone, "seed": seed,
                                                "eval": {"mazes": MAZES}})


def evaluation_rows(values_by_key):
    """One row per evaluation, ``key: value`` for each key's value at that evaluation (a key
    whose list is shorter is missing from the later rows)."""
    count = max(len(values) for values in values_by_key.values())
    return [{"update": i + 1, "env_steps": STEPS_PER_EVALUATION * (i + 1),
             **{key: values[i] for key, values in values_by_key.items() if i < len(values)}}
            for i in range(count)]


def maze_rows(maze_values, four_rooms_values=None):
    """Rows of solve rates on Maze and (the same, unless given) FourRooms."""
    four_rooms = maze_values if four_rooms_values is None else four_rooms_values
    return evaluation_rows({solve_key("Maze"): maze_values, solve_key("FourRooms"): four_rooms})


def build(dirs, out):
    """The report's page, as text."""
    return build_report(dirs, out).read_text()


def table_cells(page, heading, variant, score="final evaluation"):
    """The cells after the variant and the score of ``variant``'s row of ``score`` in the
    table under ``heading``."""
    table = page.split(heading, 1)[1].split("</table>", 1)[0]
    row = re.search(rf"<tr><td>{re.escape(variant)}</td><td>{re.escape(score)}</td>(.*?)</tr>",
                    table)
    assert row, f"no row {variant} / {score} under {heading}"
    return re.findall(r"<td[^>]*>(.*?)</td>", row.group(1))


def skipped_items(page):
    """The Skipped list's lines as text."""
    listed = page.split("<h2>Skipped</h2>", 1)[1].split("</ul>", 1)[0]
    return [html.unescape(re.sub(r"<[^>]+>", "", item))
            for item in re.findall(r"<li>(.*?)</li>", listed)]


ZERO_WIDTH = re.compile(r"(\d\.\d\d) \[\1, \1\]")     # an "interval" [x, x] around x


# -- folders that are not runs ------------------------------------------------------------------


def test_folders_that_cannot_be_reported_are_listed_with_why_and_the_runs_still_reported(tmp_path):
    runs = tmp_path / "runs"
    for seed in (0, 1):
        write_run(runs / "paired" / f"seed_{seed}", maze_config(seed), maze_rows([0.2, 0.4]))
    not_started = runs / "paired" / "seed_2"            # config written, no update logged yet
    not_started.mkdir(parents=True)
    save(maze_config(2), not_started / "config.json")
    bad_config = write_run(runs / "bad-config" / "seed_0", maze_config(0), maze_rows([0.5]))
    (bad_config / "config.json").write_text('{"algo": "paired", "seed": ')
    no_seed = write_run(runs / "no-seed" / "seed_0", maze_config(0), maze_rows([0.5]))
    config = json.loads((no_seed / "config.json").read_text())
    del config["seed"]
    (no_seed / "config.json").write_text(json.dumps(config))
    damaged = write_run(runs / "damaged" / "seed_0", maze_config(0), [])
    (damaged / "metrics.jsonl").write_text('{"update": 1, "env_steps": 10}\nnot json\n'
                                           '{"update": 3, "env_steps": 30}\n')
    orphan = runs / "orphan"                             # metrics without a config
    orphan.mkdir()
    (orphan / "metrics.jsonl").write_text('{"update": 1, "env_steps": 10}\n')
    not_a_run = tmp_path / "notes"
    not_a_run.mkdir()
    (not_a_run / "README.txt").write_text("not a run")
    missing = tmp_path / "no-such-folder"

    page = build([runs, not_a_run, missing], tmp_path / "out")
    assert skipped_items(page) == [
        f"{runs / 'bad-config' / 'seed_0'}: config.json is not valid JSON "
        f"(Expecting value: line 1 column 28 (char 27))",
        f"{damaged}: metrics.jsonl: row 2 of 3 is not a JSON object",
        f"{runs / 'no-seed' / 'seed_0'}: config.json has no int 'seed'",
        f"{orphan}: no config.json beside metrics.jsonl",
        f"{not_started}: no metrics.jsonl yet (no update logged)",
        f"{not_a_run}: not a run: no folder inside holds config.json and metrics.jsonl",
        f"{missing}: no such folder",
    ]
    # The two usable seeds of paired are reported, and only they.
    assert table_cells(page, "Final held-out solve rate", "paired")[-1] == "2"
    assert page.count("<summary>config</summary>") == 2
    assert "bad-config" not in page.split("<h2>Runs</h2>")[1]


def test_with_every_run_complete_nothing_is_listed_as_skipped(tmp_path):
    for seed in (0, 1):
        write_run(tmp_path / "runs" / "paired" / f"seed_{seed}", maze_config(seed),
                  maze_rows([0.2, 0.4]))
    assert "Skipped" not in build([tmp_path / "runs"], tmp_path / "out")


def test_with_no_usable_run_at_all_it_stops_with_every_reason(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match=r"no run to report: .*empty: not a run"):
        build_report([tmp_path / "empty"], tmp_path / "out")


# -- runs in progress, of different lengths, with metrics missing -------------------------------


def test_a_run_in_progress_with_a_torn_last_line_beside_a_longer_one(tmp_path):
    runs = tmp_path / "runs" / "paired"
    write_run(runs / "seed_0", maze_config(0), maze_rows(list(SWINGING)))
    write_run(runs / "seed_1", maze_config(1), maze_rows([0.2, 0.4, 0.6]), tail=TORN_LINE)
    page = build([tmp_path / "runs"], tmp_path / "out")
    assert "Skipped" not in page
    assert "Runs of different lengths in paired" in page
    # Each seed's own last evaluation counts: (0.98 + 0.6) / 2.
    assert table_cells(page, "Final held-out solve rate", "paired")[0].startswith("0.79 [")
    # The band stops where the shorter seed stops.
    from zone.report.runs import find_runs, group_runs
    from zone.report.scores import seed_band

    (group,) = group_runs(find_runs([tmp_path / "runs"])[0])
    band = seed_band(group, solve_key("Maze"))
    np.testing.assert_allclose(band.steps, [1000, 2000, 3000])
    np.testing.assert_allclose(band.mean, [0.13, 0.27, 0.58])
    assert band.seeds == 2


def test_metrics_missing_or_not_finite_are_left_out(tmp_path):
    runs = tmp_path / "runs" / "paired"
    write_run(runs / "seed_0", maze_config(0), maze_rows([0.2, 0.4], [0.1, 0.3]))
    # Seed 1 never evaluated FourRooms, and its last Maze rows say NaN, null and a string.
    rows = evaluation_rows({solve_key("Maze"): [0.6, float("nan"), None, "0.9"]})
    write_run(runs / "seed_1", maze_config(1), rows + [{"update": 5}])   # a row without steps
    page = build([tmp_path / "runs"], tmp_path / "out")
    maze, four_rooms, seeds = table_cells(page, "Final held-out solve rate", "paired")
    assert maze.startswith("0.50 [")                   # (0.4 + 0.6) / 2: the 0.6 is seed 1's last
    assert four_rooms == "0.30 (n = 1)" and seeds == "2"
    # Only seed 0 has both mazes: the IQM over mazes is its own, (0.4 + 0.3) / 2.
    assert table_cells(page, "Aggregate over mazes", "paired")[0] == "0.35 (n = 1)"


# -- a single seed ------------------------------------------------------------------------------


def test_a_single_seed_gets_its_value_n_1_and_no_probability_of_improvement(tmp_path):
    runs = tmp_path / "runs"
    write_run(runs / "paired" / "seed_0", maze_config(0), maze_rows([0.2, 0.5]))
    for seed in (0, 1):
        write_run(runs / "paired+reject" / f"seed_{seed}", maze_config(seed, zone="reject"),
                  maze_rows([0.3, 0.6 + 0.2 * seed]))
    page = build([runs], tmp_path / "out")
    assert "n = 1 for paired:" in page
    assert not ZERO_WIDTH.search(page)
    assert table_cells(page, "Final held-out solve rate", "paired")[:2] == ["0.50 (n = 1)"] * 2
    iqm, improvement, _ = table_cells(page, "Aggregate over mazes", "paired+reject")
    assert iqm.startswith("0.70 [") and improvement == "not computed (n = 1)"
    # Two seeds on both sides: the probability of improvement is there again.
    write_run(runs / "paired" / "seed_1", maze_config(1), maze_rows([0.2, 0.5]))
    page = build([runs], tmp_path / "out2")
    assert "n = 1" not in page
    improvement = table_cells(page, "Aggregate over mazes", "paired+reject")[1]
    assert improvement.startswith("1.00 [") and improvement.endswith("over paired")


@pytest.mark.parametrize("kind, heading", [("goal", "Final coverage"),
                                           ("domain", "Final out-of-domain scores")])
def test_a_single_seed_on_the_goal_and_domain_pages(tmp_path, kind, heading):
    single_evaluation_runs(tmp_path / "runs", kind, seeds=(0,))
    page = build([tmp_path / "runs"], tmp_path / "out")
    base = "goalgan" if kind == "goal" else "paired"
    mean, iqm, improvement = table_cells(page, heading, f"{base}+reject")[:3]
    assert mean == iqm == "0.50 (n = 1)" and improvement == "not computed (n = 1)"
    assert f"n = 1 for {base}, {base}+reject:" in page and not ZERO_WIDTH.search(page)


def test_a_single_seeds_curve_has_no_band(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from zone.report.figures import band_plot
    from zone.report.runs import Group, Run

    rows = maze_rows([0.2, 0.5, 0.7])
    group = Group("paired", [Run(tmp_path, {"seed": 0}, {}, rows)])
    fig, ax = plt.subplots()
    band_plot(ax, [group], solve_key("Maze"), {"paired": "black"})
    assert [line.get_label() for line in ax.lines] == ["paired (n=1)"]
    assert not ax.collections                          # no band of zero width
    plt.close(fig)


# -- a single evaluation point ------------------------------------------------------------------


@pytest.fixture
def figure_lines(monkeypatch):
    """Every line of every figure the pages save, as (figure, line label, marker, points)."""
    from zone.report import domain_page, figures, goal_page, maze_page

    seen = []
    original = figures.figure_files

    def recording(fig, out, name):
        seen.extend((name, line.get_label(), line.get_marker(), len(line.get_xdata()))
                    for ax in fig.axes for line in ax.lines)
        return original(fig, out, name)

    for module in (maze_page, goal_page, domain_page):
        monkeypatch.setattr(module, "figure_files", recording)
    return seen


def single_evaluation_runs(root, kind, seeds=(0, 1)):
    """Two variants (the base algorithm and its +REJECT) of ``seeds`` each, of ``kind`` (maze,
    goal or domain), evaluated once."""
    algos = {"maze": ("paired", None), "goal": ("goalgan", "point-umaze"),
             "domain": ("paired", "point-mass")}
    algo, world = algos[kind]
    key = {"maze": solve_key("Maze"), "goal": "eval/coverage", "domain": "eval/ood/success"}[kind]
    for zone in ("none", "reject"):
        for seed in seeds:
            if kind == "maze":
                config = maze_config(seed, algo, zone)
                values = {solve_key(m): [0.5 + 0.1 * seed] for m in MAZES}
            else:
                config = replace_nested(preset("cpu" if kind == "goal" else "paper", algo, world),
                                        {"zone": zone, "seed": seed})
                values = {key: [0.5 + 0.1 * seed]}
            write_run(root / config.variant / f"seed_{seed}", config, evaluation_rows(values))


@pytest.mark.parametrize("kind", ["maze", "goal", "domain"])
def test_a_single_evaluation_is_drawn_as_a_marker(tmp_path, figure_lines, kind):
    single_evaluation_runs(tmp_path / "runs", kind)
    build([tmp_path / "runs"], tmp_path / "out")
    assert figure_lines, "no line was drawn"
    for name, label, marker, points in figure_lines:
        assert points == 1 and marker == "o", (name, label, marker)


def test_a_curve_of_several_points_has_no_markers(tmp_path, figure_lines):
    for seed in (0, 1):
        write_run(tmp_path / "runs" / "paired" / f"seed_{seed}", maze_config(seed),
                  maze_rows([0.2, 0.4]))
    build([tmp_path / "runs"], tmp_path / "out")
    assert figure_lines and all(marker in ("None", None, "") for *_, marker, _ in figure_lines)


# -- the mean of the last quarter of evaluations ------------------------------------------------


def test_the_last_quarter_is_the_last_ceil_n_over_4_evaluations():
    from zone.report.scores import last_quarter_mean

    for n in range(1, 10):
        values = np.arange(1.0, n + 1)
        count = math.ceil(n / 4)
        assert last_quarter_mean(values) == pytest.approx(values[-count:].mean())
    assert last_quarter_mean(np.array(SWINGING)) == pytest.approx(0.74)
    assert last_quarter_mean(np.array([0.3])) == 0.3


LAST_QUARTER = "mean of the last quarter of evaluations"
SECOND = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)     # 9 evaluations: the last 3 count


def test_the_maze_tables_give_the_last_quarter_beside_the_final_evaluation(tmp_path):
    runs = tmp_path / "runs" / "paired"
    write_run(runs / "seed_0", maze_config(0), maze_rows(list(SWINGING), [0.0] * 5))
    write_run(runs / "seed_1", maze_config(1), maze_rows(list(SECOND), [1.0] * 9))
    page = build([tmp_path / "runs"], tmp_path / "out")
    quarter = (np.mean(SWINGING[-2:]) + np.mean(SECOND[-3:])) / 2       # (0.74 + 0.8) / 2
    final = (SWINGING[-1] + SECOND[-1]) / 2
    maze, four_rooms, seeds = table_cells(page, "Final held-out solve rate", "paired", LAST_QUARTER)
    assert maze.startswith(f"{quarter:.2f} [") and four_rooms.startswith("0.50 [")
    assert table_cells(page, "Final held-out solve rate", "paired")[0].startswith(f"{final:.2f} [")
    # The IQM over (seeds x mazes) of 4 scores drops the lowest and highest: 0.74 and 0.8 remain.
    iqm = table_cells(page, "Aggregate over mazes", "paired", LAST_QUARTER)[0]
    assert iqm.startswith(f"{(0.74 + 0.8) / 2:.2f} [")


def two_seeds_of(root, world, algo, key, preset_name):
    """Two seeds of ``algo`` in ``world`` that evaluated ``key`` as SWINGING and SECOND."""
    for seed, values in enumerate((SWINGING, SECOND)):
        config = replace_nested(preset(preset_name, algo, world), {"seed": seed})
        write_run(root / config.variant / f"seed_{seed}", config,
                  evaluation_rows({key: list(values), "eval/ood/return": [10.0 * seed] * 3}))


def test_the_goal_page_gives_the_last_quarter_of_coverage(tmp_path):
    two_seeds_of(tmp_path / "runs", "point-umaze", "goalgan", "eval/coverage", "cpu")
    page = build([tmp_path / "runs"], tmp_path / "out")
    quarter = (0.74 + 0.8) / 2
    coverage, iqm, improvement, seeds = table_cells(page, "Final coverage", "goalgan", LAST_QUARTER)
    assert coverage.startswith(f"{quarter:.2f} [") and iqm.startswith(f"{quarter:.2f} [")
    assert seeds == "2"
    assert table_cells(page, "Final coverage", "goalgan")[0].startswith("0.94 [")


def test_the_domain_page_gives_the_last_quarter_of_ood_success(tmp_path):
    two_seeds_of(tmp_path / "runs", "point-mass", "paired", "eval/ood/success", "paper")
    page = build([tmp_path / "runs"], tmp_path / "out")
    cells = table_cells(page, "Final out-of-domain scores", "paired", LAST_QUARTER)
    success, iqm, improvement, returns, return_iqm, seeds = cells
    assert success.startswith(f"{(0.74 + 0.8) / 2:.2f} [") and improvement == "-"
    assert returns.startswith("5.00 [") and seeds == "2"     # seeds' returns 0 and 10
    assert table_cells(page, "Final out-of-domain scores", "paired")[0].startswith("0.94 [")
