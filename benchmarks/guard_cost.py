"""What the non-finite guard costs: one compiled update with and without the check of every
float array of the state (``zone.run.train.finite_leaves``), timed alternately in one process.

    python benchmarks/guard_cost.py --algo dr paired --repeats 3 --updates 12

Both programs are compiled before timing. Each repeat times ``--updates`` updates of each
program, alternating, and reports the median seconds per update after the first two; it prints
the machine and the state's size.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import jax
import numpy as np

from zone import enable_compilation_cache
from zone.run import train
from zone.run.config import preset

TIMED_FROM = 2   # the first updates of a repeat settle caches


def seconds_per_update(program, state, updates: int) -> float:
    times = []
    for _ in range(updates):
        started = time.perf_counter()
        out = program(state)
        jax.device_get(out[1:])
        times.append(time.perf_counter() - started)
        state = out[0]
    return float(np.median(times[TIMED_FROM:]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", nargs="+", default=["dr", "paired"])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--updates", type=int, default=12)
    args = parser.parse_args()
    enable_compilation_cache()
    print(f"machine: {os.cpu_count()} cores, jax {jax.__version__} on "
          f"{jax.devices()[0].platform}; preset {args.preset}")
    for algo in args.algo:
        with tempfile.TemporaryDirectory() as tmp:
            trainer = train.Trainer(preset(args.preset, algo), f"{tmp}/run", progress=False)
            floats = sum(x.size for x in jax.tree_util.tree_leaves(trainer.state)
                         if train._is_float(x))
            checked = trainer._compile(1)
            plain = jax.jit(lambda s: trainer.curriculum.run(s, num_updates=1)).lower(
                trainer.state).compile()
            rows = {"plain": [], "checked": []}
            for _ in range(args.repeats):
                for name, program in (("plain", plain), ("checked", checked)):
                    rows[name].append(seconds_per_update(program, trainer.state, args.updates))
            trainer.close()
        plain_s, checked_s = np.median(rows["plain"]), np.median(rows["checked"])
        print(f"{algo:8s} state {floats:,} floats; s/update plain "
              f"{'; '.join(f'{v:.3f}' for v in rows['plain'])}, checked "
              f"{'; '.join(f'{v:.3f}' for v in rows['checked'])}: "
              f"{100 * (checked_s / plain_s - 1):+.1f}% (medians)")


if __name__ == "__main__":
    main()
