"""A seed trained beside others (``--seeds``) against the same seed trained alone, per loop: how
far apart are they? A measurement, not a test (issue 27).

    python benchmarks/seeds_alongside.py [--loops maze goals domain domain-gan] [--updates N]

Seeds in one program do not leak into each other (``tests/test_seed_independence.py``: seed 1
logs the same bits beside seed 0 as beside seed 5). But the batched program is another program:
XLA fuses and orders its float work differently with a seed axis, so seed 1 of ``--seeds 0,1``
need not be bitwise seed 1 alone, and training can amplify a last-bit difference. This prints,
per loop, at the ``cpu`` preset cut to a few updates: whether the two logs are bitwise equal,
the first update and metric where they differ and by how much (relative), and at the last
update the largest relative difference and that of the headline metrics.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from soak import machine  # noqa: E402

from zone import enable_compilation_cache  # noqa: E402
from zone.run.config import preset, replace_nested  # noqa: E402
from zone.run.files import MetricsLog  # noqa: E402
from zone.run.train import TIMING_FIELDS, Trainer, seed_dir  # noqa: E402

NOT_COMPARED = TIMING_FIELDS + ("update", "env_steps")
FEW = {"checkpoint_every": 1000, "images_every": 1000, "tensorboard": False}
LOOPS = {
    # PAIRED+REJECT+GRAD on the maze at the cpu preset.
    "maze": lambda n: replace_nested(preset("cpu", "paired"), {
        "zone": "reject+grad", "rounds": n, "eval": {"every": n, "episodes": 10}, **FEW}),
    # Goal GAN+REJECT on the point U-maze, its outer iterations cut to 2,000-step batches.
    "goals": lambda n: replace_nested(preset("cpu", "goalgan"), {
        "zone": "reject", "rounds": n, "eval": {"every": n},
        "goals": {"batch_steps": 2000, "pretrain_states": 1000, "on_policy_states": 1000,
                  "eval_episodes": 1},
        "gan": {"gan_iterations": 50, "num_new_goals": 40, "num_old_goals": 20}, **FEW}),
    # PAIRED with SAC students on the point mass.
    "domain": lambda n: replace_nested(preset("cpu", "paired", "point-mass"), {
        "rounds": n, "eval": {"every": n}, **FEW}),
    # Goal GAN with a SAC student on the point mass.
    "domain-gan": lambda n: replace_nested(preset("cpu", "goalgan", "point-mass"), {
        "rounds": n, "eval": {"every": n}, **FEW}),
}
HEADLINE = ("student/return", "student/solve_rate", "student/success", "eval/coverage",
            "zone/grad_norm_mean", "teacher/regret")


def relative(a: float, b: float) -> float:
    return abs(a - b) / max(abs(a), abs(b), 1e-12)


def compare(alongside: list[dict], alone: list[dict]) -> dict:
    first = None
    for x, y in zip(alongside, alone):
        keys = sorted((x.keys() | y.keys()) - set(NOT_COMPARED))
        differing = [(k, relative(x[k], y[k]) if k in x and k in y else math.inf)
                     for k in keys if x.get(k) != y.get(k)]
        if differing:
            key, by = max(differing, key=lambda kv: kv[1])
            first = {"update": x["update"], "metric": key, "relative": by,
                     "metrics_differing": len(differing), "of": len(keys)}
            break
    last_x, last_y = alongside[-1], alone[-1]
    shared = (last_x.keys() & last_y.keys()) - set(NOT_COMPARED)
    return {"bitwise": first is None, "first_difference": first,
            "last_max_relative": max((relative(last_x[k], last_y[k]) for k in shared), default=0),
            "last_headline": {k: (last_x[k], last_y[k]) for k in HEADLINE if k in shared}}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--loops", nargs="+", choices=tuple(LOOPS), default=list(LOOPS))
    parser.add_argument("--updates", type=int, default=10)
    args = parser.parse_args()
    enable_compilation_cache()
    print(f"machine: {machine()}")
    print(time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()))
    for name in args.loops:
        config = LOOPS[name](args.updates)
        with tempfile.TemporaryDirectory() as root:
            Trainer(config, Path(root) / "pair", progress=False, seeds=(0, 1)).run()
            Trainer(replace_nested(config, {"seed": 1}), Path(root) / "alone",
                    progress=False).run()
            alongside = MetricsLog(seed_dir(Path(root) / "pair", 1) / "metrics.jsonl").read()
            alone = MetricsLog(Path(root) / "alone" / "metrics.jsonl").read()
        result = compare(alongside, alone)
        first = result["first_difference"]
        where = ("bitwise equal over every update" if first is None else
                 f"first differs at update {first['update']} of {args.updates} "
                 f"({first['metrics_differing']} of {first['of']} metrics; largest: "
                 f"{first['metric']}, relative {first['relative']:.1e})")
        headline = ", ".join(f"{k} {a:.4g} vs {b:.4g}" for k, (a, b) in
                             result["last_headline"].items())
        print(f"{name:10s} {where}; at update {args.updates}: largest relative difference "
              f"{result['last_max_relative']:.1e}; {headline}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
