"""Steps per second of whole `zone train` runs, the training driver included (`zone bench` times
the compiled update alone), for comparing two versions of the code side by side.

    python benchmarks/train_sps.py --algo dr paired --updates 60 --rounds 2 \\
        --source current=src --source before=/tmp/base/src

Each (source, algo) pair trains ``--updates`` updates at the ``cpu`` preset (no evaluation, no
images, tensorboard on as in real runs) in a fresh process with PYTHONPATH set to the source, the
sources interleaved ``--rounds`` times so that a change in the machine's load hits both alike.
It prints, per pair and round, the median steps/s over the updates after the first
``WARM_UP_UPDATES`` (``sps`` in metrics.jsonl counts the compiled chunk only, compilation
excluded), and the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

WARM_UP_UPDATES = 5
STEPS_PER_UPDATE = 16 * 256   # the cpu preset: 16 levels x 256 steps


def train_sps(source: str, algo: str, updates: int) -> float:
    """The median steps/s of one run of ``updates`` updates with the code at ``source``."""
    with tempfile.TemporaryDirectory(prefix="zone-sps-") as tmp:
        run_dir = Path(tmp) / "run"
        command = [sys.executable, "-m", "zone.cli", "train", "--preset", "cpu", "--algo", algo,
                   "--total-steps", str(updates * STEPS_PER_UPDATE), "--eval.every", "1000000",
                   "--images-every", "1000000", "--checkpoint-every", "1000000",
                   "--run-dir", str(run_dir), "--no-progress", "--no-gifs"]
        environment = dict(os.environ, PYTHONPATH=str(Path(source).resolve()))
        subprocess.run(command, check=True, env=environment, stdout=subprocess.DEVNULL)
        rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    return statistics.median(row["sps"] for row in rows[WARM_UP_UPDATES:])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", nargs="+", default=["dr", "paired"])
    parser.add_argument("--updates", type=int, default=60)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--source", action="append", required=True,
                        help="NAME=PATH of a source tree (its src folder); give two or more")
    args = parser.parse_args()
    sources = dict(item.split("=", 1) for item in args.source)
    from zone.bench import cpu_model

    print(f"machine: {cpu_model()}, {os.cpu_count()} cores; {args.updates} updates at cpu, "
          f"median sps after {WARM_UP_UPDATES}")
    results: dict[tuple[str, str], list[float]] = {}
    for round_ in range(args.rounds):
        for algo in args.algo:
            for name, path in sources.items():
                sps = train_sps(path, algo, args.updates)
                results.setdefault((algo, name), []).append(sps)
                print(f"round {round_ + 1}  {algo:8s} {name:10s} {sps:10,.0f} steps/s", flush=True)
    for (algo, name), values in results.items():
        print(f"{algo:8s} {name:10s} " + "; ".join(f"{v:,.0f}" for v in values))


if __name__ == "__main__":
    main()
