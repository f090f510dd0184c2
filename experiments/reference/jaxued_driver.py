"""Runs one of JaxUED's maze scripts unmodified and records what the comparison reads from it.

    PYTHONPATH=<jaxued>/src WANDB_MODE=disabled \\
        python experiments/reference/jaxued_driver.py OUT_DIR SCRIPT [the script's flags ...]

writes, in OUT_DIR:

- ``eval.jsonl``: every dict the script logs (one per ``eval_freq`` updates: ``num_updates``,
  ``num_env_steps``, ``solve_rate/<maze>``, ``return/<maze>``, its losses), images and
  animations left out;
- ``train.jsonl``: one line per training rollout of the students, in order: its steps, the
  episodes that finished in it, their summed return and how many reached the goal (a positive
  reward: the maze pays only there), and for ``maze_plr.py`` the updates of each kind before it.

The script is imported as a module, not edited: its ``sample_trajectories_rnn`` is wrapped by
one that passes the rollout it computed to the host (``jax.debug.callback``, ordered), which
changes no number of the run, and its ``if __name__ == "__main__":`` block then runs in the
module's namespace with the flags given. wandb runs disabled; its ``log`` is captured after
``init`` (which rebinds it), and its ``Video`` and ``Image`` are not built (they need moviepy
and a recent wandb refuses the script's ``fps`` argument). JaxUED's PyPI release calls
``jax.tree_map``, which jax 0.10 removed: put its repository's ``src`` first on the path.
"""

from __future__ import annotations

import importlib.util
import json
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import wandb

MAIN_GUARD = 'if __name__=="__main__":'


def plain(value):
    """A logged value as JSON data, or None where it is not an array of numbers."""
    try:
        array = np.asarray(value)
    except Exception:
        return None
    return None if array.dtype == object else array.tolist()


def main(argv: list[str]) -> None:
    out_dir, script, flags = Path(argv[0]), Path(argv[1]), argv[2:]
    out_dir.mkdir(parents=True, exist_ok=True)
    evals = open(out_dir / "eval.jsonl", "w")
    rollouts = open(out_dir / "train.jsonl", "w")

    def log(values: dict, *args, **kwargs):
        row = {k: plain(v) for k, v in values.items()
               if not k.startswith(("images/", "animations/"))}
        evals.write(json.dumps({k: v for k, v in row.items() if v is not None}) + "\n")
        evals.flush()

    start_run = wandb.init

    def init(*args, **kwargs):
        run = start_run(*args, **kwargs)
        wandb.log = log
        return run

    wandb.init, wandb.log = init, log
    wandb.Video = wandb.Image = lambda *args, **kwargs: None

    spec = importlib.util.spec_from_file_location("jaxued_script", script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)          # defines everything, runs nothing

    def record(steps, episodes, return_sum, solves, kinds):
        row = {"steps": int(steps), "episodes": int(episodes),
               "return_sum": float(return_sum), "solves": int(solves)}
        if kinds is not None:
            row["dr_replay_mutation_before"] = [int(k) for k in kinds]
        rollouts.write(json.dumps(row) + "\n")
        rollouts.flush()

    sample = module.sample_trajectories_rnn

    def recorded_sample(*args, **kwargs):
        out = sample(*args, **kwargs)
        _, (_, _, rewards, dones, _, _, _) = out
        train_state = args[3]
        kinds = (jnp.stack([train_state.num_dr_updates, train_state.num_replay_updates,
                            train_state.num_mutation_updates])
                 if hasattr(train_state, "num_replay_updates") else None)
        jax.debug.callback(record, rewards.size, dones.sum(), rewards.sum(), (rewards > 0).sum(),
                           kinds, ordered=True)
        return out

    module.sample_trajectories_rnn = recorded_sample
    source = script.read_text()
    if MAIN_GUARD not in source:
        raise SystemExit(f"{script}: no '{MAIN_GUARD}' block to run")
    sys.argv = [str(script), *flags]
    exec(compile(textwrap.dedent(source.split(MAIN_GUARD, 1)[1]), str(script), "exec"),
         module.__dict__)


if __name__ == "__main__":
    main(sys.argv[1:])
