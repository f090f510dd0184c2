"""The report's page for goal-domain runs (zone.report.domain_page), built from tiny real runs of
PAIRED and PAIRED+REJECT+GRAD on the point mass (2 seeds each): every section's figure embedded,
the final-score table against a hand computation, runs without evaluations yet, several domains
in one report, and runs of other worlds kept off the page."""

import json
import re
import shutil
import subprocess

import numpy as np
import pytest

import variants

from zone.report.build import build_report
from zone.report.html import data_uri
from zone.report.runs import Group, Run, find_runs, group_runs
from zone.report.scores import SCORES
from zone.report.domain_page import OOD_RETURN, OOD_SUCCESS, by_domain, domain_band, final_summary
from zone.run import config as config_lib
from zone.run.config import preset, replace_nested
from zone.run.train import Trainer

VARIANTS = (("paired", "none"), ("paired", "reject+grad"))
SEEDS = (0, 1)
FIGURES = ("ood_success", "return_success", "in_success", "zone")
MIN_FIGURE_BYTES = 1000
FINAL = next(iter(SCORES))       # the score tables' row of each seed's final evaluation


def tiny(algo: str, zone: str):
    """The suite's tiny point-mass run of the variant, 4 rounds, evaluated every 2
    (``variants.tiny``: the programs test_domain_curriculum's runs compile)."""
    return variants.tiny(variants.Variant(algo, "point-mass", zone), 4)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """runs/<variant>/seed_<n>, as a sweep lays them out. The seeds train one after the other
    (not ``Trainer(seeds=...)``): a seed's program is then the same as the other seed's, and
    compiles once."""
    root = tmp_path_factory.mktemp("domain_runs")
    for algo, zone in VARIANTS:
        config = tiny(algo, zone)
        for seed in SEEDS:
            Trainer(replace_nested(config, {"seed": seed}), root / config.variant / f"seed_{seed}",
                    progress=False).run()
    return root


@pytest.fixture(scope="module")
def report(runs, tmp_path_factory):
    """The report of the tiny runs."""
    out = tmp_path_factory.mktemp("domain_report")
    build_report([runs], out)
    return out


def read_rows(run_dir):
    """A run's ``metrics.jsonl`` rows."""
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def write_rows(run_dir, rows):
    """Replaces a run's ``metrics.jsonl`` rows."""
    (run_dir / "metrics.jsonl").write_text("".join(json.dumps(row) + "\n" for row in rows))


def last_logged(run_dir, key):
    """The last value of ``key`` a run logged."""
    return [row[key] for row in read_rows(run_dir) if key in row][-1]


def hand_iqm(values):
    """The mean of the values left once the lowest and highest quarter (rounded down) go."""
    ordered = sorted(values)
    cut = len(ordered) // 4
    middle = ordered[cut:len(ordered) - cut]
    return sum(middle) / len(middle)


def table_row(page, domain, variant, score=FINAL):
    """The cells after the variant and the score (``-`` for a variant not evaluated yet) of
    ``variant``'s row of ``score`` in ``domain``'s final-score table."""
    section = page.split(f"<h2 id='{domain}'>")[1].split("<h2")[0]
    table = section.split("Final out-of-domain scores")[1]
    row = re.search(rf"<tr><td>{re.escape(variant)}</td><td>{re.escape(score)}</td>(.*?)</tr>",
                    table).group(1)
    return re.findall(r"<td[^>]*>(.*?)</td>", row)


def test_the_page_holds_every_section_with_its_figure_embedded(report):
    page = (report / "index.html").read_text()
    assert "<h1>zone report: goal domains</h1>" in page and "<h2 id='point-mass'>" in page
    for figure in FIGURES:
        png = report / "figures" / f"point-mass_{figure}.png"
        assert png.stat().st_size > MIN_FIGURE_BYTES
        assert (report / "figures" / f"point-mass_{figure}.svg").stat().st_size > MIN_FIGURE_BYTES
        assert data_uri(png) in page
    for heading in ("Out-of-domain success over training", "Figure 8", "In-domain success",
                    "Rejection rate and gradient norm", "Final out-of-domain scores",
                    "The teacher's goals over the domain"):
        assert heading in page
    for algo, zone in VARIANTS:
        assert f"<td>{tiny(algo, zone).variant}</td>" in page
    assert "over paired" in page                           # the probability of improvement
    sources = re.findall(r'<img src="([^"]+)"', page)
    assert sources and all(s.startswith("data:image/png;base64,") for s in sources)
    # The four figures and each variant's goal pictures (rounds 2 and 4 of its first seed).
    assert len(sources) == len(FIGURES) + len(VARIANTS) * 2
    assert page.count("<summary>config</summary>") == len(VARIANTS) * len(SEEDS)


def test_the_final_table_is_the_iqm_of_each_seeds_last_evaluation(runs, tmp_path):
    root = tmp_path / "runs"
    shutil.copytree(runs, root)
    # Four seeds of paired (the two real ones twice over) with known final OOD successes, so
    # the IQM (0.375) differs from the mean (0.4375); every earlier evaluation says 0.9, so
    # only the last one may count.
    base, other = root / "paired", root / "paired+reject+grad"
    for seed in (2, 3):
        shutil.copytree(base / f"seed_{seed - 2}", base / f"seed_{seed}")
        config = json.loads((base / f"seed_{seed}" / "config.json").read_text())
        (base / f"seed_{seed}" / "config.json").write_text(json.dumps({**config, "seed": seed}))
    finals = {base: (0.0, 0.25, 0.5, 1.0), other: (0.5, 1.0)}
    for variant, values in finals.items():
        for seed, value in enumerate(values):
            rows = read_rows(variant / f"seed_{seed}")
            evaluated = [i for i, row in enumerate(rows) if OOD_SUCCESS in row]
            for i in evaluated:
                rows[i][OOD_SUCCESS] = 0.9 if i != evaluated[-1] else value
            write_rows(variant / f"seed_{seed}", rows)

    def seed_dirs(variant):
        """A variant's seed folders."""
        return sorted(variant.glob("seed_*"))

    success = {v: [last_logged(d, OOD_SUCCESS) for d in seed_dirs(v)] for v in finals}
    returns = {v: [last_logged(d, OOD_RETURN) for d in seed_dirs(v)] for v in finals}
    assert sorted(success[base]) == [0.0, 0.25, 0.5, 1.0]
    wins = sum(1.0 if x > y else 0.5 if x == y else 0.0
               for x in success[other] for y in success[base])
    improvement = wins / (len(success[other]) * len(success[base]))
    assert improvement == 0.75

    groups = {g.name: g for g in by_domain(group_runs(find_runs([root])[0]))["point-mass"]}
    summary = final_summary(groups["paired+reject+grad"], groups["paired"])
    assert summary["success_iqm"][0] == pytest.approx(hand_iqm(success[other]))
    assert summary["return_iqm"][0] == pytest.approx(hand_iqm(returns[other]))
    assert summary["improvement"][0] == pytest.approx(improvement)
    summary = final_summary(groups["paired"], None)
    assert summary["success_iqm"][0] == pytest.approx(hand_iqm(success[base])) == 0.375
    assert summary["success"][0] == pytest.approx(np.mean(success[base]))
    assert summary["return_iqm"][0] == pytest.approx(hand_iqm(returns[base]))
    assert summary["improvement"] is None

    out = tmp_path / "out"
    page = build_report([root], out).read_text()
    mean, iqm, over, mean_return, iqm_return, seeds = table_row(page, "point-mass", "paired")
    assert iqm.startswith(f"{hand_iqm(success[base]):.2f} [")
    assert iqm_return.startswith(f"{hand_iqm(returns[base]):.2f} [")
    assert over == "-" and seeds == "4"
    cells = table_row(page, "point-mass", "paired+reject+grad")
    assert cells[1].startswith(f"{hand_iqm(success[other]):.2f} [")
    assert cells[2].startswith(f"{improvement:.2f} [") and cells[2].endswith("over paired")


def test_a_run_without_evaluations_or_pictures_yet_still_reports(runs, tmp_path):
    # A run just started: no evaluation, no gradient norms (no GRAD and none logged), no
    # pictures.
    root = tmp_path / "runs"
    fresh = root / "paired" / "seed_0"
    shutil.copytree(runs / "paired" / "seed_0", fresh)
    shutil.rmtree(fresh / "images")
    write_rows(fresh, [{k: v for k, v in row.items()
                        if not k.startswith("eval/") and k != "zone/grad_norm"}
                       for row in read_rows(fresh)])
    page = build_report([root], tmp_path / "alone").read_text()
    assert "not evaluated yet" in page and "No goal pictures yet" in page
    for figure in FIGURES:
        assert (tmp_path / "alone" / "figures" / f"point-mass_{figure}.png").exists()
    # Beside an evaluated variant: its numbers, and no improvement over an unevaluated base.
    shutil.copytree(runs / "paired+reject+grad", root / "paired+reject+grad")
    page = build_report([root], tmp_path / "beside").read_text()
    assert table_row(page, "point-mass", "paired", "-")[0] == "not evaluated yet"
    cells = table_row(page, "point-mass", "paired+reject+grad")
    assert re.fullmatch(r"\d\.\d\d \[\d\.\d\d, \d\.\d\d\]", cells[0]) and cells[2] == "-"


def test_each_domain_gets_its_own_section_and_bands(runs, tmp_path):
    # The same variants' folders in a second domain (the runs relabelled): the groups of the
    # same name must not pool the two domains' seeds.
    other = tmp_path / "walker"
    shutil.copytree(runs, other)
    for config_path in other.rglob("config.json"):
        config = json.loads(config_path.read_text())
        config_path.write_text(json.dumps({**config, "world": "walker"}))
    sections = by_domain(group_runs(find_runs([runs, other])[0]))
    assert list(sections) == ["point-mass", "walker"]
    for groups in sections.values():
        assert [len(g.runs) for g in groups] == [len(SEEDS)] * len(VARIANTS)
    out = tmp_path / "out"
    page = build_report([runs, other], out).read_text()
    assert page.index("<h2 id='point-mass'>") < page.index("<h2 id='walker'>")
    for domain in sections:
        for figure in FIGURES:
            assert data_uri(out / "figures" / f"{domain}_{figure}.png") in page
    assert page.count("<summary>config</summary>") == 2 * len(VARIANTS) * len(SEEDS)


@pytest.mark.parametrize("world, algo", [("maze", "dr"), ("point-umaze", "goalgan")])
def test_domain_runs_beside_other_worlds_stop_with_a_clear_error(runs, tmp_path, world, algo):
    # As maze and goal-world runs together do: each kind has its own page.
    other = tmp_path / "other"
    other.mkdir()
    config_lib.save(preset("cpu", algo, world), other / "config.json")
    (other / "metrics.jsonl").write_text(json.dumps({"update": 1, "env_steps": 10}) + "\n")
    with pytest.raises(ValueError, match=rf"mix goal domains \(point-mass\) with other worlds "
                                         rf"\({world}\): report them separately"):
        build_report([runs, other], tmp_path / "out")
    assert not (tmp_path / "out" / "index.html").exists()


def test_a_band_pairs_the_seeds_round_by_round_at_their_mean_steps(tmp_path):
    # A round's steps differ between seeds (episodes end at the goal): a point is one round of
    # every seed, placed at the seeds' mean steps; the shorter seed bounds the curve.
    def run(seed, steps, success):
        """A run that logged ``success`` at ``steps``."""
        rows = [{"env_steps": s, OOD_SUCCESS: v} for s, v in zip(steps, success)]
        return Run(tmp_path, {"seed": seed, "world": "point-mass"}, {}, rows)

    group = Group("paired", [run(0, [10, 30, 50], [0.0, 0.5, 1.0]), run(1, [20, 40], [0.0, 1.0])])
    band = domain_band(group, OOD_SUCCESS)
    np.testing.assert_allclose(band.steps, [15, 35])
    np.testing.assert_allclose(band.mean, [0.0, 0.75])
    assert band.low[1] == 0.5 and band.high[1] == 1.0 and band.seeds == 2
    assert domain_band(group, "eval/in/success") is None


def chromium():
    """Chromium's executable, or None."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.skipif(chromium() is None, reason="needs Chromium (.ci/run installs it)")
def test_the_page_opens_in_chromium_with_every_image_shown(report):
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
