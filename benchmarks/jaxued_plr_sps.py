"""Student steps/s of JaxUED's own maze training script (`examples/maze_plr.py`) with Robust PLR,
PLR and ACCEL, for comparing with zone's on the same machine.

    python benchmarks/jaxued_plr_sps.py --python /work/jaxued-venv/bin/python \\
        --script /work/jaxued-src/examples/maze_plr.py --variants robust-plr plr accel \\
        --updates 80 160

Each variant runs the script's default (paper) configuration, 32 envs x 256 steps with the LSTM
student: robust-plr is the script's default, plr adds ``--exploratory_grad_updates``, accel adds
``--use_accel``. It trains A and then B updates, each in a fresh process, with evaluation once at
the end (``--eval_freq`` = the run length, so the training is one compiled scan), checkpointing off
(``--checkpoint_save_interval 0``) and wandb disabled (``WANDB_MODE=disabled``; the script still
renders its images and GIFs once, at the end). Each whole process is timed by the wall clock; the
steps/s is (B - A) * 32 * 256 / (time_B - time_A), the difference removing start-up, compilation
and the final evaluation. As JaxUED counts them, every update collects 32 x 256 student steps
whichever branch (new, replay or mutated levels) it takes. The CPU seconds (user + system) per
update are printed beside, as a check on a machine that other work shares.

A must be past the buffer's filling: replay starts only once the 4,000-level buffer is half full,
so the first 63 updates (63 x 32 >= 2,000 levels) all take the new-level branch, where Robust PLR
and ACCEL apply no gradient step. From update 64 on the mix is the paper's (replay with
probability 0.8; in ACCEL a mutation update after each replay), and since every shape is fixed by
the buffer's capacity, not its fill, each branch costs the same from then on. On 2 cores a run
starts in about 35 s and a new-level update without a gradient step takes about 0.9 CPU s, one
with it about 3.5, so the three variants at 80 -> 160 take roughly half an hour to 40 minutes.

JaxUED lives in its own virtual environment, never in zone's (which pins its own jax). What
worked on Python 3.11, x86_64 CPU, with JaxUED's source tree extracted to /work/jaxued-src:

    python -m venv /work/jaxued-venv
    /work/jaxued-venv/bin/pip install "/work/jaxued-src[examples]" jax==0.10.2 jaxlib==0.10.2
    /work/jaxued-venv/bin/pip install "wandb<0.20"

giving jax 0.10.2 (zone's), flax 0.12.8, orbax-checkpoint 0.5.3 (the pin of JaxUED's extras),
optax 0.2.9, distrax 0.1.9, chex 0.1.92, gymnax 1.1.0 and wandb 0.19.11, with which the script runs
unmodified. wandb is held below 0.20 because later releases refuse the script's
``wandb.Video(frames, fps=4)`` (no ``format``), disabled or not.
"""

from __future__ import annotations

import argparse
import datetime
import os
import resource
import subprocess
import tempfile
import time

from zone.bench import cpu_model

STEPS_PER_UPDATE = 32 * 256   # the script's defaults: --num_train_envs 32, --num_steps 256
FILL_UPDATES = 63   # new-level updates that fill the buffer to 2,000 levels, half of 4,000
# maze_plr.py's flags per variant; "dr" is for --script maze_dr.py (its DR baseline, no flags).
VARIANTS = {"robust-plr": [], "plr": ["--exploratory_grad_updates"], "accel": ["--use_accel"],
            "dr": []}


def children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_seconds(python: str, script: str, flags: list[str], updates: int) -> tuple[float, float]:
    """Wall-clock and CPU (user + system) seconds of one whole training process."""
    command = [python, script, "--num_updates", str(updates), "--eval_freq", str(updates),
               "--checkpoint_save_interval", "0", *flags]
    with tempfile.TemporaryDirectory(prefix="jaxued-sps-") as cwd:
        cpu_start, start = children_cpu(), time.perf_counter()
        done = subprocess.run(command, cwd=cwd, env=dict(os.environ, WANDB_MODE="disabled"),
                              capture_output=True, text=True)
        wall, cpu = time.perf_counter() - start, children_cpu() - cpu_start
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed:\n{done.stderr[-3000:]}")
    return wall, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--python", required=True, help="the JaxUED venv's python")
    parser.add_argument("--script", required=True,
                        help="path to JaxUED's examples/maze_plr.py (maze_dr.py for --variants dr)")
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    parser.add_argument("--updates", nargs=2, type=int, default=[80, 160], metavar=("A", "B"))
    args = parser.parse_args()
    short, long = args.updates
    if long <= short:
        parser.error("--updates A B needs B > A")
    versions = subprocess.run(
        [args.python, "-c", "import jax, flax, orbax.checkpoint as o; "
         "print(f'jax {jax.__version__}, flax {flax.__version__}, orbax-checkpoint {o.__version__}')"],
        capture_output=True, text=True, check=True).stdout.strip()

    print(f"{datetime.date.today()}; {cpu_model()}, {os.cpu_count()} cores; {versions}")
    print(f"JaxUED {os.path.basename(args.script)}, 32 envs x 256 steps, LSTM; updates {short} -> {long}"
          + ("" if short >= FILL_UPDATES else f" (all new-level updates: replay starts after "
             f"{FILL_UPDATES})"))
    print(f"{'variant':<12}{f'wall {short}':>9}{f'wall {long}':>9}{'s/update':>10}"
          f"{'steps/s':>9}{'cpu s/update':>14}")
    for variant in args.variants:
        wall_a, cpu_a = run_seconds(args.python, args.script, VARIANTS[variant], short)
        wall_b, cpu_b = run_seconds(args.python, args.script, VARIANTS[variant], long)
        per_update = (wall_b - wall_a) / (long - short)
        print(f"{variant:<12}{wall_a:>9.1f}{wall_b:>9.1f}{per_update:>10.2f}"
              f"{STEPS_PER_UPDATE / per_update:>9.0f}{(cpu_b - cpu_a) / (long - short):>14.2f}",
              flush=True)


if __name__ == "__main__":
    main()
