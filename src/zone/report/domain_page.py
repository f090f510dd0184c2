"""The report's page for goal-domain runs (PAIRED and its variants with SAC students on the
continuous goal domains), one section per domain: out-of-domain success over environment steps
with intervals over seeds (the paper's Figures 3 e-h and 4 d-g), out-of-domain return beside
success (Figure 8), in-domain success, the rejection rate and the gradient norm (Figures 6 and
7), the final out-of-domain success and return with IQM and probability of improvement, and the
teacher's goals over the domain at three points of training.
"""

from __future__ import annotations

import html
from pathlib import Path

import numpy as np

from zone.envs.catalog import GOAL_DOMAINS as DOMAINS
from zone.report.figures import SMOOTHING, band_plot, figure_files, group_colours
from zone.report.html import cell, img, runs_table, score_table
from zone.report.runs import Group, Run, base_of, three_points
from zone.report.scores import (Band, final_value, improvement_ci, iqm_ci, mean_ci, seed_band,
                                seed_scores)
from zone.report.tables import held_out_tables, html_table, training_tables, whole_run

OOD_SUCCESS, OOD_RETURN = "eval/ood/success", "eval/ood/return"
IN_SUCCESS = "eval/in/success"
REJECTION, GRAD_NORM = "zone/rejection_rate", "zone/grad_norm"
PANEL_SIZE = (5.0, 3.4)   # inches per panel of a figure
SUCCESS_LIMITS = (-0.02, 1.02)


def is_domain_run(run: Run) -> bool:
    """Whether ``run`` trained on one of the goal domains."""
    return run.config.get("world") in DOMAINS


def is_domain_report(groups: list[Group]) -> bool:
    """Whether the runs are goal-domain runs: all of them (True) or none (False). A mix stops
    with an error naming the worlds on each side, as a mix of maze and goal worlds does: each
    kind has its own page."""
    worlds = {run.config.get("world", "maze"): is_domain_run(run)
              for group in groups for run in group.runs}
    domains = sorted(w for w, domain in worlds.items() if domain)
    others = sorted(w for w, domain in worlds.items() if not domain)
    if domains and others:
        raise ValueError(f"the runs mix goal domains ({', '.join(domains)}) with other worlds "
                         f"({', '.join(others)}): report them separately")
    return bool(domains)


def by_domain(groups: list[Group]) -> dict[str, list[Group]]:
    """The groups of each domain, in order of appearance. A group whose runs span domains (one
    variant's folder name in two domains) becomes one group per domain, so seeds of different
    domains never share a band."""
    domains: dict[str, dict[str, Group]] = {}
    for group in groups:
        for run in group.runs:
            named = domains.setdefault(run.config["world"], {})
            named.setdefault(group.name, Group(group.name)).runs.append(run)
    return {domain: list(named.values()) for domain, named in domains.items()}


# -- numbers ------------------------------------------------------------------------------------


def domain_band(group: Group, key: str, smooth: int = 1) -> Band | None:
    """The band over the group's seeds, point by point at the rounds every seed logged ``key``.
    Every seed logs at the same rounds, but a round's environment steps differ between seeds
    (an episode ends once its goal is reached), so a point's step is the seeds' mean there."""
    return seed_band(group, key, smooth, mean_steps=True)


def final_summary(group: Group, base: Group | None, score=final_value) -> dict:
    """The score table's numbers for ``group`` with each seed's ``score`` of its evaluations
    (its last by default), each (value, low, high) or None: the mean and IQM of the seeds' OOD
    success and return, and the probability that its OOD success beats ``base``'s (the text
    SINGLE_SEED where either has one seed)."""
    success = seed_scores(group, OOD_SUCCESS, score)
    returns = seed_scores(group, OOD_RETURN, score)
    base_success = seed_scores(base, OOD_SUCCESS, score) if base is not None else np.zeros(0)
    return {"success": mean_ci(success), "success_iqm": iqm_ci(success[:, None]),
            "return": mean_ci(returns), "return_iqm": iqm_ci(returns[:, None]),
            "improvement": improvement_ci(success[:, None], base_success[:, None])}


# -- figures ------------------------------------------------------------------------------------


def _domain_band_plot(ax, groups: list[Group], key: str, colours: dict[str, str], smooth=1):
    """The maze page's ``band_plot`` with ``domain_band``: the seeds' mean steps as x."""
    band_plot(ax, groups, key, colours, smooth, band_of=domain_band,
               xlabel="environment steps (protagonist, mean over seeds)")


def _panels(groups: list[Group], panels, out: Path, name: str, title: str, smooth=1) -> Path:
    """A figure of side-by-side panels, one per (metric, panel title, y label), each a band
    over seeds per group; a panel no run logged says so instead of staying blank."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (out / "figures").mkdir(parents=True, exist_ok=True)
    colours = group_colours(groups)
    width, height = PANEL_SIZE
    fig, axes = plt.subplots(1, len(panels), figsize=(width * len(panels), height),
                             squeeze=False, layout="constrained")
    for ax, (key, panel_title, ylabel) in zip(axes[0], panels):
        _domain_band_plot(ax, groups, key, colours, smooth)
        ax.set_title(panel_title, fontsize=9)
        ax.set_ylabel(ylabel)
        if key.endswith("/success"):
            ax.set_ylim(*SUCCESS_LIMITS)
        if ax.lines:
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, f"{key}: not logged by these runs (yet)", ha="center",
                    transform=ax.transAxes)
    fig.suptitle(title, fontsize=10)
    return figure_files(fig, out, name)


def domain_figures(domain: str, groups: list[Group], out: Path) -> dict[str, Path]:
    """The section's four figures (PNG and SVG under ``out/figures``, named after the domain)."""
    band = "mean and 95% bootstrap interval over seeds"
    return {
        "ood_success": _panels(groups, [(OOD_SUCCESS, "out-of-domain test goals", "success")],
                               out, f"{domain}_ood_success", f"{domain}: OOD success ({band})"),
        "return_success": _panels(
            groups, [(OOD_RETURN, "OOD return", "return"), (OOD_SUCCESS, "OOD success", "success")],
            out, f"{domain}_return_success", f"{domain}: OOD return and success ({band})"),
        "in_success": _panels(groups, [(IN_SUCCESS, "in-domain test goals", "success")],
                              out, f"{domain}_in_success", f"{domain}: in-domain success ({band})"),
        "zone": _panels(
            groups, [(REJECTION, "share of goals outside the zone (REJECT on or not)", "share"),
                     (GRAD_NORM, "protagonist's gradient norm (mean over goals)", "norm")],
            out, f"{domain}_zone", f"{domain}: ZONE diagnostics (running mean over {SMOOTHING} "
                                   f"rounds, {band})", SMOOTHING),
    }


# -- the page -----------------------------------------------------------------------------------


def final_table(groups: list[Group]) -> str:
    """The OOD success (mean, IQM, probability of improvement over the base algorithm) and the
    OOD return (mean, IQM) per group, of each seed's final evaluation and of its last quarter,
    intervals over seeds."""
    names = [g.name for g in groups]

    def scores(group, score):
        """The row's cells; None where the group has no OOD success yet."""
        base_name = base_of(group, names)
        base = groups[names.index(base_name)] if base_name is not None else None
        summary = final_summary(group, base, score)
        if summary["success"] is None:
            return None
        over = f" over {html.escape(base_name)}" if base_name is not None else ""
        return [cell(summary["success"]), cell(summary["success_iqm"]),
                cell(summary["improvement"], over), cell(summary["return"]),
                cell(summary["return_iqm"])]

    return score_table(groups, ["OOD success", "IQM", "P(improvement over base)", "OOD return",
                                "IQM"], scores)


def _goal_pictures(groups: list[Group]) -> list[str]:
    """Each group's first seed's goal pictures at three points of training."""
    parts = []
    for group in groups:
        chosen = three_points(group, "goals_*.png")
        if chosen:
            parts.append(
                f"<h4>{html.escape(group.name)} (seed {group.runs[0].seed})</h4>" + "".join(
                    f"<figure class='levels'>{img(p, p.stem)}<figcaption>up to round "
                    f"{int(p.stem.split('_')[1])}</figcaption></figure>" for p in chosen))
    return parts or ["<p>No goal pictures yet.</p>"]


def domain_tables(domain: str, groups: list[Group]) -> list:
    """One domain's comparison tables: out-of-domain success and return, every variant against
    every other, and the ZONE diagnostics over all rounds."""
    return (held_out_tables(groups, [OOD_SUCCESS], f"{domain}: OOD success")
            + held_out_tables(groups, [OOD_RETURN], f"{domain}: OOD return")
            + training_tables(groups, [
                (f"{domain}: rejection rate, mean over all rounds (Figure 6)", REJECTION, whole_run),
                (f"{domain}: gradient norm, mean over all rounds (Figure 6)", GRAD_NORM, whole_run)]))


def domain_section(domain: str, groups: list[Group], out: Path, tables: list) -> list[str]:
    """One domain's part of the page, with its comparison ``tables``."""
    figures = domain_figures(domain, groups, out)
    return [f"<h2 id='{html.escape(domain)}'>{html.escape(domain)}</h2>",
            "<h3>Out-of-domain success over training (Figures 3 and 4)</h3>"
            + img(figures["ood_success"], f"{domain} OOD success", "60%"),
            "<h3>Out-of-domain return and success (Figure 8)</h3>"
            + img(figures["return_success"], f"{domain} OOD return and success"),
            "<h3>In-domain success over training</h3>"
            + img(figures["in_success"], f"{domain} in-domain success", "60%"),
            "<h3>Rejection rate and gradient norm (Figures 6 and 7)</h3>"
            + img(figures["zone"], f"{domain} ZONE diagnostics"),
            "<h3>Final out-of-domain scores</h3>" + final_table(groups),
            "<h3>Every variant against every other</h3>" + "".join(html_table(t) for t in tables),
            "<h3>The teacher's goals over the domain (green box: the teacher's; grey: the test "
            "region)</h3>", *_goal_pictures(groups)]


def domain_page(groups: list[Group], out: Path) -> tuple[list[str], list]:
    """The page's parts (HTML strings) for goal-domain groups: one section per domain, then
    every run; and the comparison tables of every domain."""
    out = Path(out)
    sections = by_domain(groups)
    parts = [f"<h1>zone report: goal domains</h1><p>Domains: "
             f"{', '.join(html.escape(d) for d in sections)}. Runs: "
             f"{sum(len(g.runs) for g in groups)}. One update is one round of the teacher. "
             f"OOD (in-domain) success and return are the means over the episodes of the "
             f"domain's out-of-domain (in-domain) test cases. Intervals are 95% percentile "
             f"bootstrap intervals over seeds; IQM and probability of improvement are computed "
             f"as the rliable library does (<code>zone.report.stats</code>).</p>"]
    tables = []
    for domain, domain_groups in sections.items():
        domain_table_list = domain_tables(domain, domain_groups)
        tables += domain_table_list
        parts.extend(domain_section(domain, domain_groups, out, domain_table_list))
    parts.append(runs_table([g for domain_groups in sections.values() for g in domain_groups]))
    return parts, tables
