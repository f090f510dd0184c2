"""The report: its statistics against hand-worked examples, and a page built from small real
runs that a real browser (headless Chromium) opens with every image shown."""

import re
import shutil
import subprocess

import numpy as np
import pytest

from test_sweep import TINY

import zone.cli as cli
from zone.report import stats


def test_bootstrap_interval_of_two_seeds_by_hand():
    # Resampling [0, 1] gives means 0, 0.5, 1 with chances 1/4, 1/2, 1/4: the 95% interval
    # reaches both ends, and the mean is 0.5.
    mean, low, high = stats.bootstrap_ci([0.0, 1.0], samples=4000)
    assert (mean, low, high) == (0.5, 0.0, 1.0)
    # All seeds equal: no spread at all.
    assert stats.bootstrap_ci([0.3, 0.3, 0.3]) == pytest.approx((0.3, 0.3, 0.3))
    # Three seeds 0, 0, 1: the resampled mean is 0 with chance 8/27 (> 2.5%) and 1 with chance
    # 1/27 (> 2.5%), so the interval is [0, 1].
    assert stats.bootstrap_ci([0.0, 0.0, 1.0], samples=4000)[1:] == (0.0, 1.0)
    # Ten seeds 0..9: the interval lies inside the range and around the mean 4.5.
    mean, low, high = stats.bootstrap_ci(np.arange(10.0))
    assert mean == 4.5 and 2.5 < low < 4.5 < high < 6.5


def test_iqm_by_hand():
    assert stats.iqm(np.arange(1.0, 9.0)) == 4.5            # mean of 3, 4, 5, 6
    assert stats.iqm([[1.0, 100.0], [2.0, 3.0]]) == 2.5     # drops 1 and 100
    assert stats.iqm([5.0, 5.0, 5.0]) == 5.0                # int(0.75) = 0 dropped


def test_probability_of_improvement_by_hand():
    x = np.array([[1.0, 0.5], [0.0, 0.5]])     # two seeds, two tasks
    y = np.array([[0.5, 0.5], [0.5, 0.5]])
    # task 0: pairs (1 > .5) twice, (0 < .5) twice -> 1/2; task 1: all ties -> 1/2.
    assert stats.probability_of_improvement(x, y) == 0.5
    assert stats.probability_of_improvement(x + 1, y) == 1.0
    assert stats.probability_of_improvement(y, x + 1) == 0.0
    value, low, high = stats.probability_of_improvement_ci(x + 1, y)
    assert value == low == high == 1.0


def test_stratified_bootstrap_keeps_tasks_apart():
    # Task 0 is always 0 and task 1 always 1: resampling seeds within each task cannot mix
    # them, so the mean over tasks is exactly 0.5 in every resample.
    scores = np.array([[0.0, 1.0]] * 5)
    assert stats.stratified_bootstrap_ci(scores, statistic=np.mean) == (0.5, 0.5, 0.5)


def test_the_difference_of_two_groups_and_its_interval():
    # Constant groups: the difference is exact in every resample.
    x, y = np.full((5, 2), 0.75), np.full((4, 2), 0.5)
    assert stats.difference_ci(x, y) == (0.25, 0.25, 0.25)
    # Each group resampled on its own: y's spread shows in the interval, and the interval
    # holds the difference of the IQMs (by hand: IQM of [0, 1, 2, 3] is 1.5).
    y = np.array([[0.0], [1.0], [2.0], [3.0]])
    value, low, high = stats.difference_ci(np.full((3, 1), 2.0), y, samples=4000)
    assert value == pytest.approx(0.5) and low < 0.0 < 0.5 < high
    assert stats.difference_ci(np.full((3, 1), 2.0), y, samples=4000) == (value, low, high)


def test_the_stacked_resamples_give_the_numbers_of_one_resample_at_a_time():
    # The intervals compute every resample at once; a statistic the module does not know is
    # applied one resample at a time: both must give the same numbers, to the bit.
    rng = np.random.default_rng(3)
    x, y = np.round(rng.random((5, 4)), 1), np.round(rng.random((3, 4)), 1)   # with ties
    one_at_a_time = lambda scores: stats.iqm(scores)     # not stats.iqm itself
    assert stats.stratified_bootstrap_ci(x) == stats.stratified_bootstrap_ci(x, one_at_a_time)
    assert stats.difference_ci(x, y) == stats.difference_ci(x, y, one_at_a_time)
    # P(X > Y)'s interval by a loop over the same draws (x's seeds, then y's, per resample).
    draws = np.random.default_rng(0)
    loop = []
    for _ in range(stats.BOOTSTRAP_SAMPLES):
        rx = draws.integers(0, 5, size=x.shape)
        ry = draws.integers(0, 3, size=y.shape)
        loop.append(stats.probability_of_improvement(np.take_along_axis(x, rx, 0),
                                                     np.take_along_axis(y, ry, 0)))
    low, high = np.percentile(loop, [2.5, 97.5])
    assert stats.probability_of_improvement_ci(x, y) == (stats.probability_of_improvement(x, y),
                                                         low, high)
    # One group's interval by a loop over its draws, a resample at a time.
    draws = np.random.default_rng(0)
    loop = [stats.iqm(np.take_along_axis(x, draws.integers(0, 5, size=x.shape), 0))
            for _ in range(stats.BOOTSTRAP_SAMPLES)]
    low, high = np.percentile(loop, [2.5, 97.5])
    assert stats.stratified_bootstrap_ci(x) == (stats.iqm(x), low, high)


# test_sweep's tiny DR and DR+REJECT sweep (the same programs, compiled once in a cold suite),
# held out on two mazes: every part of the maze page, DR+REJECT's rejection rate in the ZONE
# figure. The page's grad-norm panel and PAIRED's variant names are test_report_tables.py's.
# The sweep's own tiny spec (two held-out mazes), so that its cells' programs, compiled by the
# sweep's tests on the same worker (conftest.SAME_GROUP), serve the report's runs too.


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    (root / "spec.toml").write_text(TINY)
    for command in (["sweep", str(root / "spec.toml"), "--out", str(root / "runs"), "--no-progress"],
                    ["report", str(root / "runs"), "-o", str(root / "out")]):
        assert cli.main(command) == 0, command
    return root / "out"


def test_report_holds_every_part(report):
    page = (report / "index.html").read_text()
    for figure in ("solve_rate", "zone", "walls"):
        assert (report / "figures" / f"{figure}.png").stat().st_size > 1000
        assert (report / "figures" / f"{figure}.svg").exists()
    # Self-contained: every image is embedded, none is fetched from elsewhere.
    sources = re.findall(r'<img src="([^"]+)"', page)
    assert sources and all(s.startswith("data:image/") for s in sources)
    assert sum(s.startswith("data:image/gif") for s in sources) == 2 * 2   # 2 variants x 2 mazes
    for text in ("Final held-out solve rate", "IQM", "over dr", "dr+reject", "commit"):
        assert text in page
    # Every run's config is on the page.
    assert page.count("<summary>config</summary>") == 4


def chromium():
    return shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.skipif(chromium() is None, reason="needs Chromium (.ci/run installs it)")
def test_report_opens_in_chromium_with_every_image_shown(report, tmp_path):
    page = report / "index.html"
    done = subprocess.run([chromium(), "--headless", "--no-sandbox", "--disable-gpu",
                           "--virtual-time-budget=10000", "--dump-dom", page.as_uri()],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    total = re.search(r'data-images="(\d+)"', done.stdout)
    loaded = re.search(r'data-images-loaded="(\d+)"', done.stdout)
    assert total and loaded, "the page's image check did not run"
    assert int(total.group(1)) == page.read_text().count("<img ") > 0
    assert loaded.group(1) == total.group(1)
    shot = tmp_path / "report.png"
    subprocess.run([chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--window-size=1200,2400",
                    f"--screenshot={shot}", page.as_uri()], capture_output=True, timeout=120, check=True)
    assert shot.stat().st_size > 10_000


def test_each_variant_keeps_one_colour_and_the_rejection_panel_has_every_variant(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from zone.report.figures import band_plot, group_colours
    from zone.report.runs import Group, Run

    def run(variant, seed, with_rejection):
        algo, _, zone = variant.partition("+")
        rows = [{"env_steps": 10 * (u + 1), "eval/Maze/solve_rate": 0.1 * u,
                 **({"zone/rejection_rate": 0.5} if with_rejection else {})} for u in range(3)]
        return Run(tmp_path, {"algo": algo, "zone": zone or "none", "seed": seed},
                   {"variant": variant}, rows)

    variants = ["paired+reject+grad", "paired", "paired+grad", "paired+reject", "grad-only"]
    groups = [Group(v, [run(v, s, True) for s in range(2)]) for v in variants]
    colours = group_colours(groups)
    assert colours["paired"] == "black" and colours["paired+reject"] == "tab:red"
    assert colours["paired+grad"] == "tab:blue" and colours["paired+reject+grad"] == "tab:purple"
    fig, (solve, reject) = plt.subplots(1, 2)
    band_plot(solve, groups, "eval/Maze/solve_rate", colours)
    band_plot(reject, groups, "zone/rejection_rate", colours)
    from matplotlib.colors import to_hex
    solve_lines = {line.get_label(): to_hex(line.get_color()) for line in solve.lines}
    reject_lines = {line.get_label(): to_hex(line.get_color()) for line in reject.lines}
    assert len(reject_lines) == len(variants)          # plain PAIRED's rate is there too
    assert solve_lines == reject_lines
    for group in groups:
        assert solve_lines[f"{group.name} (n=2)"] == to_hex(colours[group.name])
    plt.close(fig)
    # Two bases in one report: the default cycle, still one colour per group everywhere.
    mixed = groups + [Group("dr", [run("dr", 0, False)])]
    assert len(set(group_colours(mixed).values())) == len(mixed)
