"""The default test tier's wall time as a newcomer meets it: a fresh clone of a tree, the README's
test command with an empty compilation cache (cold), then the same clone again (warm), with the
machine's matmul peak read before, between and after. A measurement, not a test (issue 30).

    python benchmarks/tier_time.py [--tree REV] [--keep]

This machine's speed moves: its `zone bench --what matmul` peak moved between 180 and 490 GFLOP/s
within a day, and the same tests' summed time by 2.2x with it. A wall time means little without
the readings beside it (FACTS.md's figures were measured at about 240 GFLOP/s). The clone's own
``src`` is put first on ``PYTHONPATH``, so it is the clone's code that runs, not the checkout's
editable install. ``--keep`` keeps the clone, its cache and the two logs (their paths are printed).
Beside each time it prints where the test processes' JAX time went (``jax_time.py``, loaded
through ``PYTEST_PLUGINS``, so the command stays the README's): tracing, lowering, compiling or
reading the cache, summed over the workers, against the workers' summed time.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parent
sys.path.insert(0, str(BENCHMARKS))
from jax_time import DIRECTORY, summed  # noqa: E402
from soak import machine  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# The README's test command (the default tier, its workers following the machine).
TEST_COMMAND = [sys.executable, "-m", "pytest"]


def matmul_peak() -> float:
    """The machine's fp32 matmul peak now, in GFLOP/s: ``zone bench --what matmul``'s 2048^3
    reading (``zone.bench.matmul_rate``), in a process of its own, as the tier's workers are."""
    done = subprocess.run([sys.executable, "-c", "from zone.bench import matmul_rate; "
                           "print(matmul_rate(2048, 2048, 2048))"],
                          capture_output=True, text=True, check=True)
    return float(done.stdout)


def run_tier(clone: Path, cache: Path, log: Path, jax_time: Path) -> tuple[float, str]:
    """The default tier in ``clone`` with ``cache`` as its compilation cache, its processes'
    JAX time written to ``jax_time``: (wall seconds, pytest's last line)."""
    jax_time.mkdir()
    env = {**os.environ, "ZONE_JAX_CACHE": str(cache), "PYTEST_PLUGINS": "jax_time",
           DIRECTORY: str(jax_time),
           "PYTHONPATH": os.pathsep.join(filter(None, [str(clone / "src"), str(BENCHMARKS),
                                                       os.environ.get("PYTHONPATH")]))}
    start = time.perf_counter()
    with open(log, "w") as out:
        done = subprocess.run(TEST_COMMAND, cwd=clone, env=env, stdout=out,
                              stderr=subprocess.STDOUT)
    seconds = time.perf_counter() - start
    summary = [line for line in log.read_text().splitlines() if re.search(r"\d+ (passed|failed)", line)]
    return seconds, (summary[-1].strip("= ") if summary else f"pytest exited {done.returncode}")


def breakdown(jax_time: Path) -> str:
    """Where the workers' time went, as one line: JAX's kinds of work, each in seconds, with
    its count of programs and its share of the workers' summed session time."""
    kinds, sessions = summed(jax_time)
    parts = [f"{kind} {seconds:.0f} s ({count:,}, {seconds / sessions:.0%})"
             for kind, (seconds, count) in kinds.items()] if sessions else []
    return f"workers' time {sessions:.0f} s: " + "; ".join(parts)


def minutes(seconds: float) -> str:
    return f"{int(seconds // 60)} min {seconds % 60:.0f} s"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tree", default="HEAD", help="the commit to clone (default HEAD)")
    parser.add_argument("--keep", action="store_true", help="keep the clone, cache and logs")
    args = parser.parse_args()

    work = Path(tempfile.mkdtemp(prefix="zone-tier-"))
    clone, cache = work / "clone", work / "cache"
    subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
    subprocess.run(["git", "-C", str(clone), "checkout", "-q", args.tree], check=True)
    tree = subprocess.run(["git", "-C", str(clone), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True, check=True).stdout.strip()
    print(f"machine: {machine()}")
    print(f"tree: {tree}")
    readings = [matmul_peak()]
    cold, cold_summary = run_tier(clone, cache, work / "cold.log", work / "cold-jax")
    readings.append(matmul_peak())
    warm, warm_summary = run_tier(clone, cache, work / "warm.log", work / "warm-jax")
    readings.append(matmul_peak())
    print(f"cold (empty cache): {minutes(cold)}  ({cold_summary})")
    print(f"  {breakdown(work / 'cold-jax')}")
    print(f"warm (same clone):  {minutes(warm)}  ({warm_summary})")
    print(f"  {breakdown(work / 'warm-jax')}")
    print("matmul peak before, between, after: "
          + ", ".join(f"{r:.0f}" for r in readings) + " GFLOP/s")
    if args.keep:
        print(f"kept: {work} (cold.log, warm.log, clone/, cache/)")
    else:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
