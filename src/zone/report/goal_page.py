"""The report's page for goal-world runs (Goal GAN): coverage over training with intervals over
seeds (the paper's Figure 4 a-c), the rejection rate (Figure 7), the final coverage with IQM and
probability of improvement, goal maps at three points of training, the coverage grid as a heat
map, and the final student's paths.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

from zone.envs.goals import render as goal_figures
from zone.report.figures import SMOOTHING, band_plot, figure_files, group_colours
from zone.report.html import cell, counted, img, improvement_cell, runs_table, score_table
from zone.report.runs import Group, base_of, three_points
from zone.report.scores import iqm_ci, mean_ci, seed_scores
from zone.report.tables import held_out_tables, html_table, training_tables, whole_run

COVERAGE = "eval/coverage"
REJECTION = "zone/rejection_rate"


def _curves(groups: list[Group], out: Path) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (out / "figures").mkdir(parents=True, exist_ok=True)
    colours = group_colours(groups)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), layout="constrained")
    band_plot(axes[0], groups, COVERAGE, colours)
    axes[0].set_title("coverage of the evaluation grid")
    axes[0].set_ylabel("coverage")
    axes[0].set_ylim(-0.02, 1.02)
    band_plot(axes[1], groups, REJECTION, colours, SMOOTHING)
    axes[1].set_title(f"share of the usable goals outside the zone (running mean over {SMOOTHING})")
    for ax in axes:
        ax.set_xlabel("environment steps (student)")
        if ax.lines:
            ax.legend(fontsize=7)
    fig.suptitle("Coverage and rejection rate (mean and 95% bootstrap interval over seeds)")
    return figure_files(fig, out, "coverage")


def _heat_map(group: Group, out: Path) -> Path | None:
    """The first seed's last coverage grid as a heat map."""
    import matplotlib.pyplot as plt

    from zone.envs.goals import worlds

    records = sorted((group.runs[0].path / "images").glob("coverage_*.json"))
    if not records:
        return None
    record = json.loads(records[-1].read_text())
    scene = worlds.scene(group.runs[0].config["world"])
    fig, ax = plt.subplots(figsize=(3.2, 3.2))
    goal_figures.draw_coverage(ax, scene, record["goals"], record["success"])
    ax.set_title(f"{group.name}: coverage {np.mean(record['success']):.2f} at update "
                 f"{record['update']}", fontsize=8)
    return figure_files(fig, out, f"heat_{group.name}")


def goal_page(groups: list[Group], out: Path) -> tuple[list[str], list]:
    """The page's parts (HTML strings) for goal-world groups, and its comparison tables."""
    names = [g.name for g in groups]
    curves = _curves(groups, out)
    parts = [f"<h1>zone report: goal worlds</h1><p>{counted(groups)}. Intervals are 95% "
             f"percentile bootstrap intervals over seeds. Coverage is the mean success over the world's evaluation "
             f"grid (every free cell split into 4x4 sub-cells, 2 episodes of 400 steps each).</p>",
             "<h2>Coverage and rejection rate over training (Figures 4 and 7)</h2>"
             + img(curves, "coverage")]

    def coverage(group, score):
        """The mean and IQM coverage over seeds, and the probability of improvement over the
        base algorithm."""
        scores = seed_scores(group, COVERAGE, score)
        if not len(scores):
            return None
        base = base_of(group, names)
        base_scores = (seed_scores(groups[names.index(base)], COVERAGE, score) if base is not None
                       else np.zeros(0))
        return [cell(mean_ci(scores)), cell(iqm_ci(scores[:, None])),
                improvement_cell(scores[:, None], base_scores[:, None], base)]

    parts.append("<h2>Final coverage</h2>" + score_table(
        groups, ["coverage", "IQM", "P(improvement over base)"], coverage))
    tables = held_out_tables(groups, [COVERAGE], "coverage") + training_tables(groups, [
        ("rejection rate, mean over all updates (Figure 7)", REJECTION, whole_run)])
    parts.append("<h2>Every variant against every other</h2>"
                 + "".join(html_table(t) for t in tables))

    parts.append("<h2>Generated goals over training, coloured by label</h2>")
    for group in groups:
        chosen = three_points(group, "goals_*.png")
        parts.append(f"<h3>{html.escape(group.name)} (seed {group.runs[0].seed})</h3>" + "".join(
            f"<figure class='levels'>{img(p, p.stem)}</figure>" for p in chosen))

    parts.append("<h2>The coverage grid and the final student's paths</h2>")
    for group in groups:
        pictures = [p for p in (_heat_map(group, out),
                                group.runs[0].path / "images" / "final_trajectories.png")
                    if p is not None and p.exists()]
        if pictures:
            parts.append(f"<h3>{html.escape(group.name)} (seed {group.runs[0].seed})</h3>" + "".join(
                f"<figure class='levels'>{img(p, p.stem)}</figure>" for p in pictures))
    parts.append(runs_table(groups))
    return parts, tables
