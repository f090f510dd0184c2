"""The comparison of ``PLAN.md``: zone's ``jaxued`` preset and JaxUED's own scripts, run after
run, interleaved as the plan orders them (for each algorithm, for each seed: zone, then JaxUED).

    python experiments/reference/run.py --jaxued-src /path/to/jaxued [--out runs/reference]
        [--algos dr robust-plr accel] [--seeds 0:5] [--updates 366] [--eval-every 61]

``--jaxued-src`` is a checkout of DramaCow/jaxued (commit 0f8f128 for the plan's runs): its
``examples/`` are run by ``jaxued_driver.py`` with its ``src`` first on the path, in this
Python. Each run writes its own folder, ``OUT/<zone|jaxued>/<algo>/seed_<n>``, and a ``DONE``
file when it ends; a rerun of this command skips finished runs, resumes a zone run from its
checkpoint and runs an unfinished JaxUED run again from the start (its scripts do not resume).
Each finished run's wall time, CPU time and start (UTC) are in ``OUT/wall_times.jsonl``. On a
GPU, the same command with ``--updates 30000 --eval-every 250`` is the scripts' own length. ``report.py collect`` then
copies the finished runs' logs into ``experiments/reference/logs/``, and ``report.py report``
prints the tables and verdicts and draws the figure from them.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ALGOS = ("dr", "robust-plr", "accel")
# JaxUED's script and flags for each algorithm (maze_plr.py's default is Robust PLR).
JAXUED_RUNS = {"dr": ("maze_dr.py", []), "robust-plr": ("maze_plr.py", []),
               "accel": ("maze_plr.py", ["--use_accel"])}


def zone_command(algo: str, seed: int, updates: int, every: int, run_dir: Path) -> list[str]:
    command = [sys.executable, "-m", "zone.cli", "train", "--preset", "jaxued", "--algo", algo,
               "--seed", str(seed), "--rounds", str(updates), "--eval.every", str(every),
               "--run-dir", str(run_dir), "--no-progress", "--no-gifs"]
    return command + (["--resume"] if (run_dir / "config.json").exists() else [])


def jaxued_command(src: Path, algo: str, seed: int, updates: int, every: int,
                   run_dir: Path) -> list[str]:
    script, flags = JAXUED_RUNS[algo]
    return [sys.executable, str(HERE / "jaxued_driver.py"), str(run_dir),
            str(src / "examples" / script), "--seed", str(seed), "--num_updates", str(updates),
            "--eval_freq", str(every), "--checkpoint_save_interval", "0",
            "--run_name", f"{algo}-{seed}", *flags]


def run(command: list[str], run_dir: Path, env: dict, times: Path, label: str) -> None:
    if (run_dir / "DONE").exists():
        print(f"{label}: done, skipped", flush=True)
        return
    run_dir.mkdir(parents=True, exist_ok=True)
    print(f"{label}: {' '.join(command)}", flush=True)
    started, cpu_before = time.time(), _children_cpu_seconds()
    with open(run_dir / "output.log", "a") as log:
        result = subprocess.run(command, env=env, stdout=log, stderr=subprocess.STDOUT)
    if result.returncode != 0:
        raise SystemExit(f"{label} failed (exit {result.returncode}): see {run_dir / 'output.log'}")
    seconds = time.time() - started
    cpu_seconds = _children_cpu_seconds() - cpu_before
    (run_dir / "DONE").write_text(f"{seconds:.1f}\n")
    record = {"run": label, "seconds": round(seconds, 1), "cpu_seconds": round(cpu_seconds, 1),
              "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(started))}
    with open(times, "a") as f:
        f.write(json.dumps(record) + "\n")


def _children_cpu_seconds() -> float:
    """CPU time (user + system) of the finished child processes: unlike the wall time, it barely
    moves when the machine is shared, so runs made beside other work stay comparable."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jaxued-src", type=Path, required=True)
    parser.add_argument("--out", type=Path, default=Path("runs/reference"))
    parser.add_argument("--algos", nargs="+", choices=ALGOS, default=list(ALGOS))
    parser.add_argument("--seeds", default="0:5", help="first:last+1, as zone's --seeds")
    parser.add_argument("--updates", type=int, default=366)
    parser.add_argument("--eval-every", type=int, default=61)
    args = parser.parse_args(argv)
    if args.updates % args.eval_every:
        parser.error("--eval-every must divide --updates (JaxUED drops the remainder)")
    first, last = (int(x) for x in args.seeds.split(":"))
    src = args.jaxued_src.resolve()
    jaxued_env = {**os.environ, "WANDB_MODE": "disabled",
                  "PYTHONPATH": os.pathsep.join([str(src / "src"), os.environ.get("PYTHONPATH", "")])}
    args.out.mkdir(parents=True, exist_ok=True)
    times = args.out / "wall_times.jsonl"
    for algo in args.algos:
        for seed in range(first, last):
            ours = args.out / "zone" / algo / f"seed_{seed}"
            run(zone_command(algo, seed, args.updates, args.eval_every, ours), ours,
                dict(os.environ), times, f"zone {algo} seed {seed}")
            theirs = args.out / "jaxued" / algo / f"seed_{seed}"
            run(jaxued_command(src, algo, seed, args.updates, args.eval_every, theirs), theirs,
                jaxued_env, times, f"jaxued {algo} seed {seed}")


if __name__ == "__main__":
    main()
