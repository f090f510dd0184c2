"""``zone report DIR... -o OUT``: the paper's figures and tables from run directories alone.

Every folder under the given DIRs that holds ``config.json`` and ``metrics.jsonl`` is a run. Runs
group by their sweep cell (the folder above ``seed_<n>``) or, outside a sweep, by variant; the
seeds of a group are its runs. OUT gets ``index.html`` (self-contained: every image is embedded)
and ``figures/`` with each figure as PNG and SVG.
"""

from __future__ import annotations

import base64
import html
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from zone.report import stats
from zone.run.files import CONFIG_NAME, METRICS_NAME, RUN_INFO_NAME, MetricsLog, write_atomic

EARLY_SHARE = 0.1     # "the first 10% of training" of the paper's Figure 5a
# The paper's colours: the base algorithm black, REJECT red, GRAD blue, REJECT+GRAD purple.
PAPER_COLOURS = {"": "black", "+reject": "tab:red", "+grad": "tab:blue",
                 "+reject+grad": "tab:purple", "grad-only": "tab:green"}
SMOOTHING = 10        # updates in the running mean of per-update diagnostics
# Once the page has loaded, the body records how many of its images a browser decoded, so a
# headless browser (the report's test) can check that every image is shown.
IMAGE_CHECK = ("<script>window.addEventListener('load',function(){var i=document.images,n=0;"
               "for(var k=0;k<i.length;k++){if(i[k].complete&&i[k].naturalWidth>0)n++;}"
               "document.body.setAttribute('data-images',i.length);"
               "document.body.setAttribute('data-images-loaded',n);});</script>")


@dataclass
class Run:
    path: Path
    config: dict
    info: dict
    rows: list[dict]

    @property
    def seed(self) -> int:
        return int(self.config["seed"])


@dataclass
class Group:
    name: str
    runs: list[Run] = field(default_factory=list)

    @property
    def variant(self) -> str:
        return self.runs[0].info.get("variant") or _variant(self.runs[0].config)

    @property
    def mazes(self) -> list[str]:
        return list(self.runs[0].config["eval"]["mazes"])


def _variant(config: dict) -> str:
    return config["algo"] if config["zone"] == "none" else f"{config['algo']}+{config['zone']}"


def find_runs(dirs: list[Path]) -> list[Run]:
    """Every run directory under ``dirs``; a folder without one stops with a clear error."""
    runs = []
    for d in dirs:
        d = Path(d)
        if not d.exists():
            raise ValueError(f"{d}: no such folder")
        found = sorted(p.parent for p in d.rglob(METRICS_NAME) if (p.parent / CONFIG_NAME).exists())
        if not found:
            raise ValueError(f"{d}: no run directory (config.json and metrics.jsonl) inside")
        for path in found:
            info_path = path / RUN_INFO_NAME
            info = json.loads(info_path.read_text()) if info_path.exists() else {}
            runs.append(Run(path, json.loads((path / CONFIG_NAME).read_text()), info,
                            MetricsLog(path / METRICS_NAME).read()))
    return runs


def group_runs(runs: list[Run]) -> list[Group]:
    groups: dict[str, Group] = {}
    for run in runs:
        in_sweep = re.fullmatch(r"seed_\d+", run.path.name)
        name = run.path.parent.name if in_sweep else (run.info.get("variant") or _variant(run.config))
        groups.setdefault(name, Group(name)).runs.append(run)
    return list(groups.values())


def common_mazes(groups: list[Group]) -> list[str]:
    """The held-out mazes every group was evaluated on, in the first group's order."""
    mazes = [m for m in groups[0].mazes if all(m in g.mazes for g in groups)]
    if not mazes:
        raise ValueError("the runs share no evaluation maze: report them separately")
    return mazes


def base_of(group: Group, names: list[str]) -> str | None:
    """The base algorithm a variant improves on: paired for paired+..., and for grad-only; dr
    for dr+...; None when that base is not in the report."""
    from zone.teachers.registry import TEACHERS

    algo = group.runs[0].config["algo"]
    base = TEACHERS[algo].base if algo in TEACHERS else algo
    return base if base in names and base != group.name else None


# -- series -------------------------------------------------------------------------------------


def series(run: Run, key: str) -> tuple[np.ndarray, np.ndarray]:
    """(env_steps, values) of the rows where ``key`` is logged."""
    points = [(r["env_steps"], r[key]) for r in run.rows if r.get(key) is not None]
    if not points:
        return np.zeros(0), np.zeros(0)
    steps, values = zip(*points)
    return np.asarray(steps, float), np.asarray(values, float)


def seed_band(group: Group, key: str, smooth: int = 1):
    """(steps, mean, low, high) over the group's seeds at the steps every seed logged."""
    curves = [series(run, key) for run in group.runs]
    curves = [(s, v) for s, v in curves if len(s)]
    if not curves:
        return None
    length = min(len(s) for s, _ in curves)
    steps = curves[0][0][:length]
    values = np.stack([v[:length] for _, v in curves])
    if smooth > 1 and length >= smooth:
        kernel = np.ones(smooth) / smooth
        values = np.stack([np.convolve(v, kernel, mode="valid") for v in values])
        steps = steps[smooth - 1:]
    bands = np.array([stats.bootstrap_ci(values[:, i], samples=500, seed=i) for i in range(values.shape[1])])
    return steps, bands[:, 0], bands[:, 1], bands[:, 2]


def final_scores(group: Group, maze: str) -> np.ndarray:
    """Each seed's last held-out solve rate on ``maze`` (seeds never evaluated are left out)."""
    finals = [series(run, f"eval/{maze}/solve_rate")[1] for run in group.runs]
    return np.array([values[-1] for values in finals if len(values)])


# -- figures ------------------------------------------------------------------------------------


def _figure_files(fig, out: Path, name: str) -> Path:
    import matplotlib.pyplot as plt

    png = out / "figures" / f"{name}.png"
    fig.savefig(png, dpi=110, bbox_inches="tight")
    fig.savefig(out / "figures" / f"{name}.svg", bbox_inches="tight")
    plt.close(fig)
    return png


def group_colours(groups: list[Group]) -> dict[str, str]:
    """One colour per group, the same in every figure: the paper's colours when each variant
    appears once and no two bases share them (paired and dr each black otherwise), else the
    default cycle by the group's place in the report."""
    variants = [g.variant for g in groups]
    bases = {v.partition("+")[0] for v in variants if v != "grad-only"}
    if len(set(variants)) == len(variants) and len(bases) <= 1:
        def zone_part(variant):
            _, plus, techniques = variant.partition("+")
            return variant if variant == "grad-only" else plus + techniques
        return {g.name: PAPER_COLOURS[zone_part(g.variant)] for g in groups}
    return {g.name: f"C{i % 10}" for i, g in enumerate(groups)}


def _band_plot(ax, groups, key, colours: dict[str, str], smooth=1, band_of=None,
               xlabel: str = "environment steps (protagonist)"):
    """Each group's band over seeds of ``key`` (``band_of(group, key, smooth)``, default
    ``seed_band``) on ``ax``; groups that never logged ``key`` are left out."""
    band_of = band_of or seed_band
    for group in groups:
        band = band_of(group, key, smooth)
        if band is None:
            continue
        steps, mean, low, high = band
        colour = colours[group.name]
        ax.plot(steps, mean, color=colour, label=f"{group.name} (n={len(group.runs)})")
        ax.fill_between(steps, low, high, color=colour, alpha=0.2)
    ax.set_xlabel(xlabel)
    ax.grid(alpha=0.3)


def make_figures(groups: list[Group], out: Path) -> dict[str, Path]:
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
        _band_plot(ax, groups, f"eval/{maze}/solve_rate", colours)
        ax.set_title(maze)
        ax.set_ylabel("solve rate")
        ax.set_ylim(-0.02, 1.02)
    for ax in axes.ravel()[len(mazes):]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("Held-out solve rate (mean and 95% bootstrap interval over seeds)")
    figures["solve_rate"] = _figure_files(fig, out, "solve_rate")

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), layout="constrained")
    _band_plot(axes[0], groups, "zone/rejection_rate", colours, SMOOTHING)
    axes[0].set_title("share of tasks the criterion rejects (REJECT on or not)")
    _band_plot(axes[1], groups, "zone/grad_norm_mean", colours, SMOOTHING)
    axes[1].set_title("per-task gradient norm (mean over tasks)")
    for ax in axes:
        if ax.lines:
            ax.legend(fontsize=7)
    fig.suptitle(f"ZONE diagnostics (running mean over {SMOOTHING} updates)")
    figures["zone"] = _figure_files(fig, out, "zone")

    fig, ax = plt.subplots(figsize=(5.5, 3.4), layout="constrained")
    for group in groups:
        early = []
        for run in group.runs:
            _, walls = series(run, "teacher/wall_fraction")
            early.extend(walls[:max(1, int(EARLY_SHARE * len(walls)))])
        if early:
            ax.hist(early, bins=20, range=(0, 1), alpha=0.5, label=group.name,
                    color=colours[group.name])
    ax.set_xlabel("wall fraction of the generated levels (batch mean per update)")
    ax.set_ylabel("updates")
    ax.set_title(f"Walls in the first {EARLY_SHARE:.0%} of training")
    ax.legend(fontsize=7)
    figures["walls"] = _figure_files(fig, out, "walls")
    return figures


# -- the page -----------------------------------------------------------------------------------


def _data_uri(path: Path) -> str:
    kind = {"png": "image/png", "gif": "image/gif", "svg": "image/svg+xml"}[path.suffix[1:]]
    return f"data:{kind};base64," + base64.b64encode(path.read_bytes()).decode()


def _img(path: Path, alt: str, width: str = "100%") -> str:
    return f'<img src="{_data_uri(path)}" alt="{html.escape(alt)}" style="max-width:{width}">'


def _interval(m, lo, hi) -> str:
    return f"{m:.2f} [{lo:.2f}, {hi:.2f}]"


def three_points(group: Group, pattern: str) -> list[Path]:
    """The first seed's images matching ``pattern`` at the start, middle and end of training
    (all of them when there are three or fewer)."""
    images = sorted((group.runs[0].path / "images").glob(pattern))
    return images if len(images) <= 3 else [images[0], images[len(images) // 2], images[-1]]


def is_goal_run(group: Group) -> bool:
    return group.runs[0].config.get("world", "maze") != "maze"


def build_report(dirs: list[Path], out: Path) -> Path:
    """Writes OUT/index.html and OUT/figures/; returns the page's path."""
    out = Path(out)
    groups = group_runs(find_runs(dirs))
    from zone.report.domain_page import domain_page, is_domain_report  # it imports this module
    if is_domain_report(groups):
        return _write_page(out, domain_page(groups, out))
    goal_runs = [is_goal_run(g) for g in groups]
    if any(goal_runs):
        if not all(goal_runs):
            raise ValueError("the runs mix maze and goal worlds: report them separately")
        from zone.report.goal_page import goal_page
        return _write_page(out, goal_page(groups, out))
    figures = make_figures(groups, out)
    names = [g.name for g in groups]
    mazes = common_mazes(groups)
    parts = [f"<h1>zone report</h1><p>{len(groups)} variants, "
             f"{sum(len(g.runs) for g in groups)} runs. Intervals are 95% percentile bootstrap "
             f"intervals over seeds; aggregates follow Agarwal et al. (2021) as the rliable "
             f"library computes them, written in <code>zone.report.stats</code> with numpy.</p>"]
    parts.append("<h2>Held-out solve rate over training (Figure 3)</h2>" + _img(figures["solve_rate"], "solve rate"))
    parts.append("<h2>Rejection rate and gradient norm (Figure 5b, 5c)</h2>" + _img(figures["zone"], "zone diagnostics"))
    parts.append("<h2>Wall fraction early in training (Figure 5a)</h2>" + _img(figures["walls"], "walls", "60%"))

    table = ["<h2>Final held-out solve rate</h2><table><tr><th>variant</th>"
             + "".join(f"<th>{html.escape(m)}</th>" for m in mazes) + "<th>seeds</th></tr>"]
    for group in groups:
        cells = []
        for maze in mazes:
            scores = final_scores(group, maze)
            cells.append(f"<td>{_interval(*stats.bootstrap_ci(scores))}</td>" if len(scores) else "<td>-</td>")
        table.append(f"<tr><td>{html.escape(group.name)}</td>{''.join(cells)}<td>{len(group.runs)}</td></tr>")
    parts.append("".join(table) + "</table>")

    aggregate = ["<h2>Aggregate over mazes</h2><table><tr><th>variant</th><th>IQM solve rate</th>"
                 "<th>P(improvement over base)</th></tr>"]
    for group in groups:
        scores = np.stack([final_scores(group, m) for m in mazes], axis=1)
        if scores.size == 0:
            aggregate.append(f"<tr><td>{html.escape(group.name)}</td><td>not evaluated yet</td><td>-</td></tr>")
            continue
        row = f"<tr><td>{html.escape(group.name)}</td><td>{_interval(*stats.stratified_bootstrap_ci(scores))}</td>"
        base = base_of(group, names)
        base_scores = (np.stack([final_scores(groups[names.index(base)], m) for m in mazes], axis=1)
                       if base is not None else np.zeros((0, len(mazes))))
        if base_scores.size == 0:
            row += "<td>-</td>"
        else:
            row += (f"<td>{_interval(*stats.probability_of_improvement_ci(scores, base_scores))} "
                    f"over {html.escape(base)}</td>")
        aggregate.append(row + "</tr>")
    parts.append("".join(aggregate) + "</table>")

    parts.append("<h2>Generated levels over training (Table 1)</h2>")
    for group in groups:
        chosen = three_points(group, "levels_*.png")
        parts.append(f"<h3>{html.escape(group.name)} (seed {group.runs[0].seed})</h3>" + "".join(
            f"<figure class='levels'>{_img(p, p.stem)}<figcaption>update {int(p.stem.split('_')[1])}"
            f"</figcaption></figure>"
            for p in chosen))

    parts.append("<h2>The final student on each held-out maze</h2>")
    for group in groups:
        gifs = sorted((group.runs[0].path / "images").glob("final_*.gif"))
        if gifs:
            parts.append(f"<h3>{html.escape(group.name)} (seed {group.runs[0].seed})</h3>" + "".join(
                f"<figure class='gif'>{_img(p, p.stem, '220px')}<figcaption>{html.escape(p.stem[6:])}"
                f"</figcaption></figure>" for p in gifs))

    parts.append(runs_table(groups))
    return _write_page(out, parts)


def runs_table(groups: list[Group]) -> str:
    """Every run with its seed, directory, code version and config."""
    runs_html = ["<h2>Runs</h2><table><tr><th>group</th><th>seed</th><th>directory</th>"
                 "<th>code</th><th>config</th></tr>"]
    for group in groups:
        for run in group.runs:
            code = f"zone {run.info.get('zone_version', '?')}, commit {run.info.get('git_commit') or 'unknown'}"
            if run.info.get("git_dirty"):
                code += " (uncommitted changes)"
            runs_html.append(
                f"<tr><td>{html.escape(group.name)}</td><td>{run.seed}</td><td>{html.escape(str(run.path))}</td>"
                f"<td>{html.escape(code)}</td><td><details><summary>config</summary><pre>"
                f"{html.escape(json.dumps(run.config, indent=1, sort_keys=True))}</pre></details></td></tr>")
    return "".join(runs_html) + "</table>"


def _write_page(out: Path, parts: list[str]) -> Path:
    page = ("<!doctype html><html><head><meta charset='utf-8'><title>zone report</title><style>"
            "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}"
            "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:4px 8px;"
            "font-size:13px}figure{display:inline-block;margin:4px;vertical-align:top}"
            "figure.levels{width:32%}figure.gif img{image-rendering:pixelated}pre{font-size:11px}</style></head><body>"
            + "\n".join(parts) + IMAGE_CHECK + "</body></html>")
    path = out / "index.html"
    write_atomic(path, page.encode())
    return path
