"""The report's page for maze runs: held-out solve rates over training (the paper's Figure 3),
the ZONE diagnostics (Figure 5), the early walls (Figure 5a), the score tables, the levels the
teachers wrote (Table 1) and the final students' GIFs."""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from zone.report.figures import SMOOTHING, WALL_BINS, band_plot, figure_files, group_colours
from zone.report.html import cell, counted, improvement_cell, img, runs_table, score_table
from zone.report.runs import Group, base_of, common_mazes, series, three_points
from zone.report.scores import EARLY_SHARE, iqm_ci, mean_ci, score_matrix, seed_scores
from zone.report.tables import early_share, held_out_tables, html_table, training_tables, whole_run

# The ZONE diagnostics the paper plots (Figure 5b, 5c), each drawn where some run logs it.
ZONE_DIAGNOSTICS = (("zone/rejection_rate", "share of tasks the criterion rejects (REJECT on or not)"),
                    ("zone/grad_norm_mean", "per-task gradient norm (mean over tasks)"))

def solve_key(maze: str) -> str:
    """The metric of the held-out solve rate on ``maze``."""
    return f"eval/{maze}/solve_rate"


def maze_figures(groups: list[Group], out: Path) -> dict[str, Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (out / "figures").mkdir(parents=True, exist_ok=True)
    figures = {}
    colours = group_colours(groups)
    mazes = common_mazes(groups)
    cols = min(3, len(mazes))
    rows = -(-len(mazes) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False,
                             layout="constrained")
    for ax, maze in zip(axes.ravel(), mazes):
        band_plot(ax, groups, solve_key(maze), colours)
        ax.set_title(maze)
        ax.set_ylabel("solve rate")
        ax.set_ylim(-0.02, 1.02)
    for ax in axes.ravel()[len(mazes):]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("Held-out solve rate (mean and 95% bootstrap interval over seeds)")
    figures["solve_rate"] = figure_files(fig, out, "solve_rate")

    diagnostics = [(key, title) for key, title in ZONE_DIAGNOSTICS if logged(groups, key)]
    if diagnostics:
        fig, axes = plt.subplots(1, len(diagnostics), figsize=(5 * len(diagnostics), 3.6),
                                 squeeze=False, layout="constrained")
        for ax, (key, title) in zip(axes[0], diagnostics):
            band_plot(ax, groups, key, colours, SMOOTHING)
            ax.set_title(title)
            ax.legend(fontsize=7)
        fig.suptitle(f"ZONE diagnostics (running mean over {SMOOTHING} updates)")
        figures["zone"] = figure_files(fig, out, "zone")

    early = {}
    for group in groups:
        values = []
        for run in group.runs:
            _, walls = series(run, "teacher/wall_fraction")
            values.extend(walls[:max(1, int(EARLY_SHARE * len(walls)))])
        if values:
            early[group.name] = values
    if early:
        fig, ax = plt.subplots(figsize=(5.5, 3.4), layout="constrained")
        # One set of bins over the values' own range, so that variants a few walls apart
        # still land in different bins; outlines, so that every variant stays visible.
        edges = np.histogram_bin_edges(np.concatenate(list(early.values())), bins=WALL_BINS)
        for name, values in early.items():
            ax.hist(values, bins=edges, histtype="step", linewidth=1.5, label=name,
                    color=colours[name])
        ax.set_xlabel("wall fraction of the generated levels (batch mean per update)")
        ax.set_ylabel("updates")
        ax.set_title(f"Walls in the first {EARLY_SHARE:.0%} of training")
        ax.legend(fontsize=7)
        figures["walls"] = figure_files(fig, out, "walls")
    return figures


def logged(groups: list[Group], key: str) -> bool:
    """Whether any run of the groups logged a finite ``key``."""
    return any(series(run, key)[1].size for group in groups for run in group.runs)


def _unmeasured(what: str) -> str:
    return f"<p class='unmeasured'>Not measured in these runs: {html.escape(what)}.</p>"


def maze_page(groups: list[Group], out: Path) -> tuple[list[str], list]:
    """The page's parts for maze groups, and its comparison tables."""
    figures = maze_figures(groups, out)
    names = [g.name for g in groups]
    mazes = common_mazes(groups)
    keys = [solve_key(m) for m in mazes]
    parts = [f"<h1>zone report</h1><p>{counted(groups)}. Intervals are 95% percentile bootstrap "
             f"intervals over seeds; aggregates follow Agarwal et al. (2021) as the rliable "
             f"library computes them, written in <code>zone.report.stats</code> with numpy.</p>"]
    parts.append("<h2>Held-out solve rate over training (Figure 3)</h2>" + img(figures["solve_rate"], "solve rate"))
    parts.append("<h2>Rejection rate and gradient norm (Figure 5b, 5c)</h2>" + (
        img(figures["zone"], "zone diagnostics") if "zone" in figures else _unmeasured(
            "no run logs a rejection rate (no difficulty criterion is evaluated where DR draws "
            "a new level for every episode, as no level is played twice) or per-task gradient "
            "norms (--grad.log-norms auto computes them for PAIRED and GRAD-only; on turns "
            "them on)")))
    parts.append("<h2>Wall fraction early in training (Figure 5a)</h2>" + (
        img(figures["walls"], "walls", "60%") if "walls" in figures else _unmeasured(
            "no run logs the generated levels' wall fraction")))

    def solve_rates(group, score):
        """The mean solve rate over seeds on each maze."""
        cells = [mean_ci(seed_scores(group, key, score)) for key in keys]
        return None if all(c is None for c in cells) else [cell(c) for c in cells]

    def aggregate(group, score):
        """The IQM over mazes and the probability of improvement over the base algorithm."""
        scores = score_matrix(group, keys, score)
        if not scores.size:
            return None
        base = base_of(group, names)
        base_scores = (score_matrix(groups[names.index(base)], keys, score) if base is not None
                       else np.zeros((0, len(keys))))
        return [cell(iqm_ci(scores)), improvement_cell(scores, base_scores, base)]

    parts.append("<h2>Final held-out solve rate</h2>" + score_table(groups, mazes, solve_rates))
    parts.append("<h2>Aggregate over mazes</h2>"
                 + score_table(groups, ["IQM solve rate", "P(improvement over base)"], aggregate))
    tables = held_out_tables(groups, keys, "held-out solve rate") + training_tables(groups, [
        ("rejection rate, mean over all updates (Figure 5b)", "zone/rejection_rate", whole_run),
        ("per-task gradient norm, mean over all updates (Figure 5c)", "zone/grad_norm_mean",
         whole_run),
        (f"wall fraction, mean over the first {EARLY_SHARE:.0%} of updates (Figure 5a)",
         "teacher/wall_fraction", early_share)])
    parts.append("<h2>Every variant against every other</h2>" + (
        "".join(html_table(t) for t in tables) if len(groups) > 1 else
        f"<p class='unmeasured'>One variant ({html.escape(names[0])}): nothing to compare it "
        f"with. Report several variants together (a sweep folder, or several run folders) to "
        f"compare them.</p>"))

    parts.append("<h2>Generated levels over training (Table 1)</h2>")
    for group in groups:
        chosen = three_points(group, "levels_*.png")
        parts.append(f"<h3>{html.escape(group.name)} (seed {group.runs[0].seed})</h3>" + "".join(
            f"<figure class='levels'>{img(p, p.stem)}<figcaption>update {int(p.stem.split('_')[1])}"
            f"</figcaption></figure>"
            for p in chosen))

    parts.append("<h2>The final student on each held-out maze</h2>")
    for group in groups:
        gifs = sorted((group.runs[0].path / "images").glob("final_*.gif"))
        if gifs:
            parts.append(f"<h3>{html.escape(group.name)} (seed {group.runs[0].seed})</h3>" + "".join(
                f"<figure class='gif'>{img(p, p.stem, '220px')}<figcaption>{html.escape(p.stem[6:])}"
                f"</figcaption></figure>" for p in gifs))

    parts.append(runs_table(groups))
    return parts, tables
