"""The comparison's tables, verdicts and figures (``PLAN.md``), from its logs.

    python experiments/reference/report.py collect [--runs runs/reference]   # runs -> logs/
    python experiments/reference/report.py report  [--figures experiments/reference/figures]

``collect`` copies what the report reads from each finished run of ``run.py`` into
``experiments/reference/logs/<zone|jaxued>/<algo>/seed_<n>/`` (zone: ``metrics.jsonl`` and
``config.json``; JaxUED: ``train.jsonl`` and ``eval.jsonl``) and the wall times, so that a clean
clone regenerates everything. ``report`` prints the markdown tables and verdicts and writes the
figures.

The scores are the plan's, per seed: the training solve rate and return averaged over the last
``WINDOW`` updates (per update: over the episodes that finished in its rollout), and per maze
the held-out solve rate averaged over the last ``LAST_EVALS`` evaluations. A side's aggregate is
the IQM over seeds (over seeds x mazes for the held-out score), the comparison the difference
of the IQMs, zone minus JaxUED, with a bootstrap interval of ``SAMPLES`` resamples, each side's
seeds resampled on their own within each maze (``zone.report.stats.difference_ci``). Verdicts
against the plan's margin: "same" when the interval lies inside it, "differ" when outside,
"inconclusive" otherwise.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import numpy as np

from zone.report.stats import difference_ci, stratified_bootstrap_ci

HERE = Path(__file__).resolve().parent
LOGS = HERE / "logs"
ALGOS = ("dr", "robust-plr", "accel")
SIDES = ("zone", "jaxued")
WINDOW = 61          # updates: the last evaluation interval (2.5M-3M steps)
LAST_EVALS = 2       # ceil(6 / 4): the study's last quarter of the evaluations
MARGIN = 0.10        # PLAN.md, chosen before any run
SAMPLES = 10_000
ZONE_FILES = ("metrics.jsonl", "config.json")
JAXUED_FILES = ("train.jsonl", "eval.jsonl")


def read_jsonl(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def collect(runs: Path) -> None:
    """Copies every finished run's logs (a ``DONE`` file beside them) into ``LOGS``."""
    for side, files in (("zone", ZONE_FILES), ("jaxued", JAXUED_FILES)):
        for done in sorted((runs / side).glob("*/seed_*/DONE")):
            run = done.parent
            target = LOGS / side / run.parent.name / run.name
            target.mkdir(parents=True, exist_ok=True)
            for name in files:
                shutil.copy2(run / name, target / name)
    if (runs / "wall_times.jsonl").exists():
        shutil.copy2(runs / "wall_times.jsonl", LOGS / "wall_times.jsonl")


# -- one run's curves ---------------------------------------------------------------------------


def zone_curves(run: Path) -> dict:
    """A zone run's per-update training solve rate and return (NaN where no episode finished)
    and its held-out solve rates {maze: [(update, rate), ...]}."""
    rows = read_jsonl(run / "metrics.jsonl")
    mazes = json.loads((run / "config.json").read_text())["eval"]["mazes"]
    return {"solve_rate": np.array([r.get("student/solve_rate", np.nan) for r in rows]),
            "return": np.array([r.get("student/return", np.nan) for r in rows]),
            "held_out": {m: [(r["update"], r[f"eval/{m}/solve_rate"]) for r in rows
                             if f"eval/{m}/solve_rate" in r] for m in mazes}}


def jaxued_curves(run: Path) -> dict:
    """The same from a JaxUED run's recorded rollouts (one per update) and logged evaluations."""
    rollouts = read_jsonl(run / "train.jsonl")
    episodes = np.array([r["episodes"] for r in rollouts], float)
    safe = np.where(episodes > 0, episodes, np.nan)
    evals = read_jsonl(run / "eval.jsonl")
    mazes = [k.split("/", 1)[1] for k in evals[0] if k.startswith("solve_rate/")
             and k != "solve_rate/mean"]
    return {"solve_rate": np.array([r["solves"] for r in rollouts]) / safe,
            "return": np.array([r["return_sum"] for r in rollouts]) / safe,
            "held_out": {m: [(e["num_updates"], e[f"solve_rate/{m}"]) for e in evals]
                         for m in mazes}}


def runs_of(side: str, algo: str) -> list[dict]:
    read = zone_curves if side == "zone" else jaxued_curves
    return [read(run) for run in sorted((LOGS / side / algo).glob("seed_*"))]


# -- scores and verdicts ------------------------------------------------------------------------


def scores(runs: list[dict], metric: str) -> np.ndarray:
    """(seeds, tasks): the training metrics' window means (one task), or per maze the mean of
    the last evaluations."""
    if metric == "held_out":
        mazes = sorted(runs[0]["held_out"])
        return np.array([[np.mean([rate for _, rate in run["held_out"][m][-LAST_EVALS:]])
                          for m in mazes] for run in runs])
    return np.array([[np.nanmean(run[metric][-WINDOW:])] for run in runs])


def verdict(low: float, high: float) -> str:
    if -MARGIN < low and high < MARGIN:
        return "same"
    if high < -MARGIN or low > MARGIN:
        return "differ"
    return "inconclusive"


METRICS = {"solve_rate": "training solve rate", "return": "training return",
           "held_out": "held-out solve rate"}


def report(figures: Path) -> None:
    lines = ["| algorithm | metric | zone IQM [95% CI] | JaxUED IQM [95% CI] | zone - JaxUED "
             "[95% CI] | verdict (margin 0.10) |", "|---|---|---|---|---|---|"]
    curves = {}
    for algo in ALGOS:
        sides = {side: runs_of(side, algo) for side in SIDES}
        if not all(sides.values()):
            lines.append(f"| {algo} | (runs missing: zone {len(sides['zone'])}, JaxUED "
                         f"{len(sides['jaxued'])} seeds) | | | | |")
            continue
        curves[algo] = sides
        mazes = {side: sorted(runs[0]["held_out"]) for side, runs in sides.items()}
        if mazes["zone"] != mazes["jaxued"]:
            raise SystemExit(f"{algo}: the two sides evaluate different mazes: {mazes}")
        for metric, label in METRICS.items():
            ours, theirs = scores(sides["zone"], metric), scores(sides["jaxued"], metric)
            a, b = (stratified_bootstrap_ci(s, samples=SAMPLES) for s in (ours, theirs))
            d = difference_ci(ours, theirs, samples=SAMPLES)
            said = verdict(d[1], d[2])
            if max(a[2], b[2]) == 0:
                # Both sides' intervals are [0, 0]: a floor, which says nothing of agreement.
                said += (f" (a floor: {int((ours > 0).sum())} of {ours.size} zone scores and "
                         f"{int((theirs > 0).sum())} of {theirs.size} JaxUED scores above 0)")
            lines.append(f"| {algo} | {label} | {a[0]:.3f} [{a[1]:.3f}, {a[2]:.3f}] | "
                         f"{b[0]:.3f} [{b[1]:.3f}, {b[2]:.3f}] | {d[0]:+.3f} [{d[1]:+.3f}, "
                         f"{d[2]:+.3f}] | {said} |")
    print("\n".join(lines))
    if curves:
        plot(curves, figures)


def plot(curves: dict, figures: Path) -> None:
    """One row per algorithm, one panel per metric: each side's mean over seeds with a band of
    its bootstrap interval, training metrics per WINDOW-update window."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from zone.report.stats import bootstrap_ci

    figures.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(len(curves), 3, figsize=(12, 3.2 * len(curves)), squeeze=False)
    for row, (algo, sides) in enumerate(curves.items()):
        for col, (metric, label) in enumerate(METRICS.items()):
            ax = axes[row][col]
            for side, colour in zip(SIDES, ("tab:blue", "tab:orange")):
                x, per_seed = curve_points(sides[side], metric)
                stats = np.array([bootstrap_ci(values) for values in per_seed.T])
                ax.plot(x, stats[:, 0], color=colour, label=side)
                ax.fill_between(x, stats[:, 1], stats[:, 2], color=colour, alpha=0.25)
            ax.set_title(f"{algo}: {label}")
            ax.set_xlabel("updates (8,192 student steps each)")
            ax.set_ylim(0, 1)
        axes[row][0].legend()
    fig.tight_layout()
    fig.savefig(figures / "curves.png", dpi=110)


def curve_points(runs: list[dict], metric: str) -> tuple[np.ndarray, np.ndarray]:
    """(x, (seeds, points)): window means of a training metric, or the mean over mazes of the
    held-out solve rate at each evaluation."""
    if metric == "held_out":
        mazes = sorted(runs[0]["held_out"])
        x = np.array([u for u, _ in runs[0]["held_out"][mazes[0]]])
        return x, np.array([[np.mean([run["held_out"][m][i][1] for m in mazes])
                             for i in range(len(x))] for run in runs])
    length = min(len(run[metric]) for run in runs)
    windows = length // WINDOW
    x = (np.arange(windows) + 1) * WINDOW
    return x, np.array([[np.nanmean(run[metric][i * WINDOW:(i + 1) * WINDOW])
                         for i in range(windows)] for run in runs])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("command", choices=["collect", "report"])
    parser.add_argument("--runs", type=Path, default=Path("runs/reference"))
    parser.add_argument("--figures", type=Path, default=HERE / "figures")
    args = parser.parse_args(argv)
    collect(args.runs) if args.command == "collect" else report(args.figures)


if __name__ == "__main__":
    main()
