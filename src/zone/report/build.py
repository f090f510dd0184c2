"""``zone report DIR... -o OUT``: the paper's figures and tables from run directories alone.

Every folder under the given DIRs that holds ``config.json`` and ``metrics.jsonl`` is a run. Runs
group by their sweep cell (the folder above ``seed_<n>``) or, outside a sweep, by variant; the
seeds of a group are its runs. OUT gets ``index.html`` (self-contained: every image is embedded)
and ``figures/`` with each figure as PNG and SVG.

The report takes what real folders hold. A run in progress counts with the rows it has (a torn
last line, a write under way, is left out); a folder that cannot be reported (no config, no
metrics yet, a file that does not parse, not a run at all) is listed on the page under
"Skipped" with its reason, and the usable runs are still reported. A band over seeds covers the
evaluations every seed of its group reached (the shortest seed bounds it); the tables take each
seed's own evaluations. A single seed gets its value and "n = 1": no interval, no probability of
improvement.
"""

from __future__ import annotations

import base64
import html
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, NamedTuple

import numpy as np

from zone.report import stats
from zone.run.files import CONFIG_NAME, METRICS_NAME, RUN_INFO_NAME, write_atomic

EARLY_SHARE = 0.1     # "the first 10% of training" of the paper's Figure 5a
WALL_BINS = 30        # bins of the early-walls histogram, over the values' own range
# The paper's colours: the base algorithm black, REJECT red, GRAD blue, REJECT+GRAD purple.
PAPER_COLOURS = {"": "black", "+reject": "tab:red", "+grad": "tab:blue",
                 "+reject+grad": "tab:purple", "grad-only": "tab:green"}
SMOOTHING = 10        # updates in the running mean of per-update diagnostics
BAND_SAMPLES = 500    # bootstrap resamples per point of a curve's band
MIN_SEEDS = 2         # the seeds an interval or a probability of improvement needs
LAST_QUARTER = 0.25   # the share of a run's evaluations that the last-quarter mean averages
SINGLE_SEED = "not computed (n = 1)"
SINGLE_POINT_MARKER = "o"   # a curve of one evaluation is a dot, not an invisible line
# The config fields every page reads, and their types.
REQUIRED_CONFIG = {"seed": int, "algo": str, "zone": str}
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


@dataclass
class Skipped:
    """A folder the report leaves out, and why (one line)."""
    path: Path
    reason: str


class NotARun(ValueError):
    """A folder that cannot be reported as a run; the message says why."""


def _read_json(path: Path):
    """The JSON in ``path``; NotARun names the file and what is wrong with it."""
    try:
        return json.loads(path.read_bytes())
    except OSError as err:
        raise NotARun(f"{path.name} cannot be read ({err.strerror or err})") from None
    except (ValueError, UnicodeDecodeError) as err:
        raise NotARun(f"{path.name} is not valid JSON ({err})") from None


def _json_object(line: bytes) -> dict | None:
    """A line of JSON holding an object, or None where it is not one."""
    try:
        row = json.loads(line)
    except (ValueError, UnicodeDecodeError):
        return None
    return row if isinstance(row, dict) else None


def read_rows(path: Path) -> list[dict]:
    """The rows of a ``metrics.jsonl``, read as a run in progress leaves it: a last line that
    does not parse (a write under way or cut short) is left out. An unreadable file, or a line
    before the last that is not a JSON object, raises NotARun."""
    try:
        lines = [line for line in path.read_bytes().split(b"\n") if line.strip()]
    except OSError as err:
        raise NotARun(f"{METRICS_NAME} cannot be read ({err.strerror or err})") from None
    rows = []
    for number, line in enumerate(lines, start=1):
        row = _json_object(line)
        if row is None:
            if number == len(lines):
                break
            raise NotARun(f"{METRICS_NAME}: row {number} of {len(lines)} is not a JSON object")
        rows.append(row)
    return rows


def _known_worlds() -> set[str]:
    """The worlds a run can train in: the maze, the goal worlds and the goal domains."""
    from zone.envs.domains.worlds import NAMES as DOMAINS
    from zone.envs.goals.worlds import NAMES as GOAL_WORLDS

    return {"maze", *GOAL_WORLDS, *DOMAINS}


def config_problem(config) -> str | None:
    """Why ``config`` (a parsed config.json) cannot be reported, or None when it can: the
    fields the pages read must be there, with their types."""
    if not isinstance(config, dict):
        return f"{CONFIG_NAME} is not a JSON object"
    for key, kind in REQUIRED_CONFIG.items():
        if not isinstance(config.get(key), kind):
            return f"{CONFIG_NAME} has no {kind.__name__} '{key}'"
    world = config.get("world", "maze")
    if world not in _known_worlds():
        return f"{CONFIG_NAME} names an unknown world {world!r}"
    evaluation = config.get("eval")
    mazes = evaluation.get("mazes") if isinstance(evaluation, dict) else None
    if world == "maze" and not (isinstance(mazes, list) and all(isinstance(m, str) for m in mazes)):
        return f"{CONFIG_NAME} lists no evaluation mazes (eval.mazes)"
    return None


def _run_info(path: Path) -> dict:
    """The run's ``run.json`` (its variant's name and code version), empty where it is missing
    or unreadable: the report does without it."""
    try:
        info = _read_json(path / RUN_INFO_NAME) if (path / RUN_INFO_NAME).exists() else {}
    except NotARun:
        return {}
    return info if isinstance(info, dict) else {}


def read_run(path: Path) -> Run:
    """The run in folder ``path``; NotARun says why it cannot be reported."""
    for name, missing in ((CONFIG_NAME, f"no {CONFIG_NAME} beside {METRICS_NAME}"),
                          (METRICS_NAME, f"no {METRICS_NAME} yet (no update logged)")):
        if not (path / name).is_file():
            raise NotARun(missing)
    config = _read_json(path / CONFIG_NAME)
    problem = config_problem(config)
    if problem:
        raise NotARun(problem)
    return Run(path, config, _run_info(path), read_rows(path / METRICS_NAME))


def find_runs(dirs: list[Path]) -> tuple[list[Run], list[Skipped]]:
    """The usable runs under ``dirs``, and the folders skipped with their reasons. A folder
    that holds ``config.json`` or ``metrics.jsonl`` is a run, or is skipped; a DIR that holds
    neither anywhere (or does not exist) is skipped as a whole."""
    runs, skipped = [], []
    for d in map(Path, dirs):
        if not d.is_dir():
            skipped.append(Skipped(d, "no such folder"))
            continue
        found = sorted({p.parent for name in (CONFIG_NAME, METRICS_NAME) for p in d.rglob(name)})
        if not found:
            skipped.append(Skipped(d, f"not a run: no folder inside holds {CONFIG_NAME} and "
                                      f"{METRICS_NAME}"))
        for path in found:
            try:
                runs.append(read_run(path))
            except NotARun as err:
                skipped.append(Skipped(path, str(err)))
    return runs, skipped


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


def _finite(value) -> bool:
    """Whether ``value`` is a finite number (not a bool, a string, None, NaN or infinite)."""
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value))


def series(run: Run, key: str) -> tuple[np.ndarray, np.ndarray]:
    """(env_steps, values) of the rows where ``key`` and ``env_steps`` hold finite numbers."""
    points = [(r.get("env_steps"), r.get(key)) for r in run.rows]
    points = [(s, v) for s, v in points if _finite(s) and _finite(v)]
    if not points:
        return np.zeros(0), np.zeros(0)
    steps, values = zip(*points)
    return np.asarray(steps, float), np.asarray(values, float)


class Band(NamedTuple):
    """A curve over seeds: the mean at each point and its interval (low and high are None
    with a single seed: no interval of zero width), and how many seeds it holds."""
    steps: np.ndarray
    mean: np.ndarray
    low: np.ndarray | None
    high: np.ndarray | None
    seeds: int


def seed_band(group: Group, key: str, smooth: int = 1, mean_steps: bool = False) -> Band | None:
    """The band over the group's seeds of ``key``, point by point over the evaluations every
    seed reached (runs of different lengths: the shortest seed bounds the band). A point's step
    is the first seed's, or with ``mean_steps`` the seeds' mean. ``smooth`` > 1: a running mean
    over that many points first. None where no seed logged ``key``."""
    curves = [series(run, key) for run in group.runs]
    curves = [(s, v) for s, v in curves if len(s)]
    if not curves:
        return None
    length = min(len(s) for s, _ in curves)
    all_steps = np.stack([s[:length] for s, _ in curves])
    steps = all_steps.mean(axis=0) if mean_steps else all_steps[0]
    values = np.stack([v[:length] for _, v in curves])
    if smooth > 1 and length >= smooth:
        kernel = np.ones(smooth) / smooth
        values = np.stack([np.convolve(v, kernel, mode="valid") for v in values])
        steps = steps[smooth - 1:]
    if len(curves) < MIN_SEEDS:
        return Band(steps, values[0], None, None, 1)
    bands = np.array([stats.bootstrap_ci(values[:, i], samples=BAND_SAMPLES, seed=i)
                      for i in range(values.shape[1])])
    return Band(steps, bands[:, 0], bands[:, 1], bands[:, 2], len(curves))


# -- scores per seed ----------------------------------------------------------------------------


def final_value(values: np.ndarray) -> float:
    """A run's last evaluation."""
    return float(values[-1])


def last_quarter_mean(values: np.ndarray) -> float:
    """The mean of a run's last quarter of evaluations: its last ceil(n / 4) of n (at least
    one). Single evaluations swing hard; this steadies them."""
    count = max(1, math.ceil(LAST_QUARTER * len(values)))
    return float(np.mean(values[-count:]))


def all_evaluations_mean(values: np.ndarray) -> float:
    """The mean of all a run's evaluations: the area under its learning curve over the
    evaluation points, which separates variants that reach the same end at different speeds."""
    return float(np.mean(values))


# What the tables give of each seed's evaluations, one row per entry.
SCORES: dict[str, Callable[[np.ndarray], float]] = {
    "final evaluation": final_value,
    "mean of the last quarter of evaluations": last_quarter_mean,
    "mean of all evaluations": all_evaluations_mean,
}


def seed_scores(group: Group, key: str, score=final_value) -> np.ndarray:
    """Each seed's ``score`` of its evaluations of ``key`` (seeds that never logged it are
    left out)."""
    evaluations = [series(run, key)[1] for run in group.runs]
    return np.array([score(values) for values in evaluations if len(values)])


def score_matrix(group: Group, keys: list[str], score=final_value) -> np.ndarray:
    """(seeds, keys): each seed's ``score`` of each key, for the seeds that logged every key."""
    rows = []
    for run in group.runs:
        evaluations = [series(run, key)[1] for key in keys]
        if all(len(values) for values in evaluations):
            rows.append([score(values) for values in evaluations])
    return np.array(rows).reshape(len(rows), len(keys))


def mean_ci(scores: np.ndarray):
    """(mean, low, high) over the seeds' scores; low and high None for a single seed; None
    without scores."""
    if not len(scores):
        return None
    if len(scores) < MIN_SEEDS:
        return float(scores[0]), None, None
    return stats.bootstrap_ci(scores)


def iqm_ci(scores: np.ndarray):
    """(IQM, low, high) of (seeds, tasks) scores with a stratified bootstrap interval; low and
    high None for a single seed; None without scores."""
    if not scores.size:
        return None
    if len(scores) < MIN_SEEDS:
        return stats.iqm(scores), None, None
    return stats.stratified_bootstrap_ci(scores)


def improvement_ci(scores: np.ndarray, base: np.ndarray):
    """(P(X > Y), low, high) of (seeds, tasks) scores over the base's; SINGLE_SEED where either
    side has one seed (no probability from one draw); None where either has none."""
    if not scores.size or not base.size:
        return None
    if min(len(scores), len(base)) < MIN_SEEDS:
        return SINGLE_SEED
    return stats.probability_of_improvement_ci(scores, base)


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
    ``seed_band``) on ``ax``; groups that never logged ``key`` are left out. A single seed's
    curve has no band; a curve of a single point is a marker (with its interval as a bar)."""
    band_of = band_of or seed_band
    for group in groups:
        band = band_of(group, key, smooth)
        if band is None:
            continue
        colour = colours[group.name]
        single_point = len(band.steps) == 1
        ax.plot(band.steps, band.mean, color=colour, label=f"{group.name} (n={band.seeds})",
                marker=SINGLE_POINT_MARKER if single_point else None)
        if band.low is None:
            continue
        if single_point:
            ax.vlines(band.steps, band.low, band.high, color=colour, alpha=0.4, lw=4)
        else:
            ax.fill_between(band.steps, band.low, band.high, color=colour, alpha=0.2)
    ax.set_xlabel(xlabel)
    ax.grid(alpha=0.3)


def solve_key(maze: str) -> str:
    """The metric of the held-out solve rate on ``maze``."""
    return f"eval/{maze}/solve_rate"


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
        _band_plot(ax, groups, solve_key(maze), colours)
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
    early = {}
    for group in groups:
        values = []
        for run in group.runs:
            _, walls = series(run, "teacher/wall_fraction")
            values.extend(walls[:max(1, int(EARLY_SHARE * len(walls)))])
        if values:
            early[group.name] = values
    if early:
        # One set of bins over the values' own range, so that variants a few walls apart
        # still land in different bins; outlines, so that every variant stays visible.
        edges = np.histogram_bin_edges(np.concatenate(list(early.values())), bins=WALL_BINS)
        for name, values in early.items():
            ax.hist(values, bins=edges, histtype="step", linewidth=1.5, label=name,
                    color=colours[name])
    ax.set_xlabel("wall fraction of the generated levels (batch mean per update)")
    ax.set_ylabel("updates")
    ax.set_title(f"Walls in the first {EARLY_SHARE:.0%} of training")
    if ax.get_legend_handles_labels()[0]:  # runs without wall fractions draw no histogram
        ax.legend(fontsize=7)
    figures["walls"] = _figure_files(fig, out, "walls")
    return figures


# -- the page -----------------------------------------------------------------------------------


def _data_uri(path: Path) -> str:
    kind = {"png": "image/png", "gif": "image/gif", "svg": "image/svg+xml"}[path.suffix[1:]]
    return f"data:{kind};base64," + base64.b64encode(path.read_bytes()).decode()


def _img(path: Path, alt: str, width: str = "100%") -> str:
    return f'<img src="{_data_uri(path)}" alt="{html.escape(alt)}" style="max-width:{width}">'


def interval_text(numbers) -> str:
    """(value, low, high) as "v [low, high]", or "v (n = 1)" where there is no interval."""
    value, low, high = numbers
    if low is None:
        return f"{value:.2f} (n = 1)"
    return f"{value:.2f} [{low:.2f}, {high:.2f}]"


def cell(numbers, suffix: str = "") -> str:
    """A table cell: (value, low, high) as ``interval_text`` then ``suffix`` (HTML), a text as
    it is, None a dash."""
    if numbers is None:
        return "<td>-</td>"
    if isinstance(numbers, str):
        return f"<td>{html.escape(numbers)}</td>"
    return f"<td>{interval_text(numbers)}{suffix}</td>"


def improvement_cell(scores: np.ndarray, base_scores: np.ndarray, base: str | None) -> str:
    """The cell of the probability of improvement of (seeds, tasks) ``scores`` over those of
    the base algorithm ``base`` (a dash without a base)."""
    if base is None:
        return cell(None)
    return cell(improvement_ci(scores, base_scores), f" over {html.escape(base)}")


def score_table(groups: list[Group], headers: list[str], cells_of) -> str:
    """A table of one row per group and entry of SCORES: the group, the score's name, the
    cells ``cells_of(group, score)`` (under ``headers``) and the number of seeds. A group that
    ``cells_of`` gives None for (no evaluation yet) gets one row saying so."""
    rows = ["<table><tr><th>variant</th><th>score</th>"
            + "".join(f"<th>{html.escape(h)}</th>" for h in headers) + "<th>seeds</th></tr>"]
    for group in groups:
        name, seeds = html.escape(group.name), f"<td>{len(group.runs)}</td>"
        for label, score in SCORES.items():
            cells = cells_of(group, score)
            if cells is None:
                rows.append(f"<tr><td>{name}</td><td>-</td><td colspan={len(headers)}>"
                            f"not evaluated yet</td>{seeds}</tr>")
                break
            rows.append(f"<tr><td>{name}</td><td>{label}</td>{''.join(cells)}{seeds}</tr>")
    return "".join(rows) + "</table>"


def notes(groups: list[Group], skipped: list[Skipped]) -> list[str]:
    """What to know before the figures: how the tables summarise a run, the folders skipped
    and why, the groups of a single seed, and those whose runs differ in length."""
    parts = [f"<p>The tables give each seed's final evaluation and the mean of its last "
             f"quarter of evaluations (the last ceil({LAST_QUARTER:g} n) of its n, at least one), "
             f"each summarised over seeds alike.</p>"]
    if skipped:
        parts.append("<h2>Skipped</h2><ul class='skipped'>" + "".join(
            f"<li><code>{html.escape(str(s.path))}</code>: {html.escape(s.reason)}</li>"
            for s in skipped) + "</ul>")
    single = [html.escape(g.name) for g in groups if len(g.runs) < MIN_SEEDS]
    if single:
        parts.append(f"<p>n = 1 for {', '.join(single)}: one seed's values are shown without an "
                     f"interval, and no probability of improvement is computed.</p>")
    uneven = [html.escape(g.name) for g in groups if len({len(r.rows) for r in g.runs}) > 1]
    if uneven:
        parts.append(f"<p>Runs of different lengths in {', '.join(uneven)} (a run in progress?): "
                     f"a band covers the evaluations every seed reached; the tables take each "
                     f"seed's own evaluations.</p>")
    return parts


def three_points(group: Group, pattern: str) -> list[Path]:
    """The first seed's images matching ``pattern`` at the start, middle and end of training
    (all of them when there are three or fewer)."""
    images = sorted((group.runs[0].path / "images").glob(pattern))
    return images if len(images) <= 3 else [images[0], images[len(images) // 2], images[-1]]


def is_goal_run(group: Group) -> bool:
    return group.runs[0].config.get("world", "maze") != "maze"


def build_report(dirs: list[Path], out: Path) -> Path:
    """Writes OUT/index.html and OUT/figures/; returns the page's path. Folders that cannot be
    reported are listed on the page; with no usable run at all it stops with their reasons."""
    out = Path(out)
    runs, skipped = find_runs(dirs)
    if not runs:
        raise ValueError("no run to report: "
                         + "; ".join(f"{s.path}: {s.reason}" for s in skipped))
    groups = group_runs(runs)
    (title, *body), tables = page_parts(groups, out)
    from zone.report.tables import TABLES_NAME, markdown_page
    write_atomic(out / TABLES_NAME, markdown_page(
        f"zone report: tables ({', '.join(str(d) for d in dirs)})", tables).encode())
    return _write_page(out, [title, *notes(groups, skipped), *body])


def page_parts(groups: list[Group], out: Path) -> tuple[list[str], list]:
    """The page's parts (HTML strings, the title first) of the kind the runs need, the goal
    domains', the goal worlds' or the mazes', and its comparison tables
    (``zone.report.tables.Table``), which the page shows and ``OUT/tables.md`` repeats."""
    from zone.report.domain_page import domain_page, is_domain_report  # it imports this module
    if is_domain_report(groups):
        return domain_page(groups, out)
    goal_runs = [is_goal_run(g) for g in groups]
    if any(goal_runs):
        if not all(goal_runs):
            raise ValueError("the runs mix maze and goal worlds: report them separately")
        from zone.report.goal_page import goal_page
        return goal_page(groups, out)
    return maze_page(groups, out)


def maze_page(groups: list[Group], out: Path) -> tuple[list[str], list]:
    """The page's parts for maze groups, and its comparison tables."""
    from zone.report.tables import early_share, held_out_tables, html_table, training_tables, whole_run
    figures = make_figures(groups, out)
    names = [g.name for g in groups]
    mazes = common_mazes(groups)
    keys = [solve_key(m) for m in mazes]
    parts = [f"<h1>zone report</h1><p>{len(groups)} variants, "
             f"{sum(len(g.runs) for g in groups)} runs. Intervals are 95% percentile bootstrap "
             f"intervals over seeds; aggregates follow Agarwal et al. (2021) as the rliable "
             f"library computes them, written in <code>zone.report.stats</code> with numpy.</p>"]
    parts.append("<h2>Held-out solve rate over training (Figure 3)</h2>" + _img(figures["solve_rate"], "solve rate"))
    parts.append("<h2>Rejection rate and gradient norm (Figure 5b, 5c)</h2>" + _img(figures["zone"], "zone diagnostics"))
    parts.append("<h2>Wall fraction early in training (Figure 5a)</h2>" + _img(figures["walls"], "walls", "60%"))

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
    parts.append("<h2>Every variant against every other</h2>"
                 + "".join(html_table(t) for t in tables))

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
    return parts, tables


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
