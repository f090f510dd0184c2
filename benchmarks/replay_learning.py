"""Does Robust PLR beat DR on the held-out mazes at the same budget? Both at the ``cpu`` preset,
several seeds each, one after the other; prints each seed's held-out solve rate and, per
algorithm, the IQM over seeds with its stratified-bootstrap 95% interval, and the probability
that Robust PLR improves on DR, with the machine and the wall time.

    python benchmarks/replay_learning.py [--algos dr robust-plr] [--seeds 0:5]
                                         [--total-steps 3000000] [--out runs/bench/replay]

A seed's score is its solve rate averaged over the held-out mazes and over the evaluations of
the last quarter of its run (one evaluation is too noisy to say anything: FACTS.md's pilot).
Runs resume, so an interrupted benchmark continues where it stopped; their directories keep
everything ``zone report`` needs.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from zone import enable_compilation_cache
from zone.bench import machine
from zone.report.stats import probability_of_improvement_ci, stratified_bootstrap_ci
from zone.run.config import parse_seeds, preset, replace_nested
from zone.run.files import MetricsLog
from zone.run.train import Trainer

# The share of a run's last evaluations a seed's score averages over.
LAST_SHARE = 0.25


def held_out_scores(run_dir: Path) -> list[float]:
    """Per held-out maze, the solve rate averaged over the last quarter's evaluations."""
    rows = [row for row in MetricsLog(run_dir / "metrics.jsonl").read()
            if any(k.startswith("eval/") for k in row)]
    last = rows[-max(1, round(len(rows) * LAST_SHARE)):]
    mazes = [k for k in last[-1] if k.startswith("eval/") and k.endswith("/solve_rate")]
    return [float(np.mean([row[maze] for row in last])) for maze in mazes]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", default=["dr", "robust-plr"])
    parser.add_argument("--seeds", default="0:5")
    parser.add_argument("--total-steps", type=int, default=3_000_000)
    parser.add_argument("--out", type=Path, default=Path("runs/bench/replay"))
    args = parser.parse_args()
    enable_compilation_cache()
    seeds = parse_seeds(args.seeds)
    print(f"machine: {machine()}")

    scores: dict[str, list[list[float]]] = {}
    for algo in args.algos:
        started = time.perf_counter()
        for seed in seeds:
            config = replace_nested(preset("cpu", algo), {"seed": seed,
                                                          "total_steps": args.total_steps})
            run_dir = args.out / algo / f"seed_{seed}"
            Trainer(config, run_dir, resume=run_dir.exists(), progress=False).run()
            scores.setdefault(algo, []).append(held_out_scores(run_dir))
            print(f"{algo} seed {seed}: held-out solve rates "
                  f"{', '.join(f'{v:.2f}' for v in scores[algo][-1])}", flush=True)
        print(f"{algo}: {len(seeds)} seeds of {args.total_steps:,} steps in "
              f"{(time.perf_counter() - started) / 60:.1f} min", flush=True)

    print(f"\nheld-out solve rate on {', '.join(config.eval.mazes)}, each the mean of the last "
          f"{LAST_SHARE:.0%} of evaluations; IQM over {len(seeds)} seeds x mazes "
          f"[stratified-bootstrap 95% interval]")
    for algo, values in scores.items():
        value, low, high = stratified_bootstrap_ci(values)
        print(f"  {algo:12s} IQM {value:.3f} [{low:.3f}, {high:.3f}]   mean "
              f"{np.mean(values):.3f}")
    base, *others = args.algos
    for algo in others:
        value, low, high = probability_of_improvement_ci(scores[algo], scores[base])
        print(f"  P({algo} > {base}) = {value:.2f} [{low:.2f}, {high:.2f}]")

if __name__ == "__main__":
    main()
