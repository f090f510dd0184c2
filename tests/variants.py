"""Every variant the command line offers, at a tiny size, for the checks that must hold on all of
them (a checkpoint's round trip, resume after a kill, seeds in one program).

``VARIANTS`` is read from the teacher table (``zone.teachers.registry.TEACHERS``: each algorithm,
each world it proposes tasks for, each ZONE variant it offers), so a teacher or world added
there is in every such check at once; ``tiny`` stops with a clear error for a world whose kind
has no tiny setting here yet. ``cli_flags`` writes a config as the ``zone train`` flags that
give it, so the same run can be started, killed and resumed as a user would.
"""

from __future__ import annotations

import shlex
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

from zone.run.config import DOMAIN_WORLDS, GOAL_WORLDS, TrainConfig, preset, replace_nested, to_dict
from zone.run.files import MetricsLog
from zone.run.train import TIMING_FIELDS
from zone.teachers.registry import TEACHERS

KILLER = Path(__file__).with_name("kill_at.py")

# The maze: 5x5 mazes, 4 levels x 16 steps, LSTM 16, one PPO epoch (the unrolled epochs are most
# of an update's tracing time); PAIRED's teacher as small; a replay buffer of 8 that replays once
# half full; SFL scoring 16 candidates every 2 updates.
MAZE = {"num_levels": 4, "maze": {"height": 5, "width": 5, "max_steps": 12},
        "student": {"lstm_size": 16}, "ppo": {"num_steps": 16, "epochs": 1},
        "paired": {"num_walls": 3, "noise_dim": 4, "ppo": {"epochs": 1},
                   "net": {"conv_filters": 4, "lstm_size": 8, "head_size": 8}},
        "plr": {"capacity": 8, "min_fill": 0.5},
        "sfl": {"candidates": 16, "batch_size": 8, "rollout_steps": 16, "buffer_size": 4,
                "refresh_every": 2},
        "eval": {"mazes": ("TrivialMaze",), "episodes": 4, "every": 2}}
# Goal GAN with TRPO: 20-step episodes, 4 environments, 12 goals, a GAN of 5 iterations.
GOALS = {"goals": {"batch_steps": 80, "horizon": 20, "student_iterations": 2,
                   "pretrain_states": 40, "on_policy_states": 40, "eval_horizon": 10,
                   "eval_episodes": 1},
         "gan": {"gan_iterations": 5, "num_new_goals": 8, "num_old_goals": 4},
         "eval": {"every": 2}}
# The goal domains: SAC 16x16 with a replay of 400, 10-step episodes; PAIRED's SAC teacher as
# small; Goal GAN's list retrained every 3 rounds.
DOMAINS = {"num_levels": 2,
           "domains": {"horizon": 10, "eval_episodes": 2, "gan_evaluations": 2,
                       "gan_retrain_every": 3, "gan_pretrain_states": 40},
           "sac": {"hidden": (16, 16), "batch_size": 8, "replay_capacity": 400,
                   "num_seed_steps": 5},
           "goal_teacher": {"sac": {"hidden": (16, 16), "batch_size": 4},
                            "buffer_capacity": 50, "updates_per_round": 3},
           "domain_gan": {"gan_iterations": 5, "first_goals": 8, "new_goals": 4,
                          "old_goals": 2, "fifo_size": 10},
           "eval": {"every": 2}}
# The command line's tiny DR run, for the driver's checks (``conftest.reference_run``): 5x5 mazes, 4 levels x 16 steps, LSTM 16, 200 updates.
# One PPO epoch: the unrolled epochs are most of an update's tracing time, and the runs below
# check the run's files and lifecycle, not PPO (test_ppo does).
TINY_FLAGS = ["--maze.height", "5", "--maze.width", "5", "--maze.max-steps", "30", "--dr.num-walls", "3",
              "--num-levels", "4", "--ppo.num-steps", "16", "--ppo.epochs", "1",
              "--student.lstm-size", "16",
              "--total-steps", str(4 * 16 * 200), "--updates-per-chunk", "2", "--checkpoint-every", "2",
              "--eval-mazes", "TrivialMaze", "TrivialMaze2", "--eval-episodes", "4", "--eval.every", "50",
              "--images-every", "100", "--no-progress", "--no-gifs"]


EVERY_RUN = {"updates_per_chunk": 1, "checkpoint_every": 2, "images_every": 2,
             "tensorboard": False}


class Variant(NamedTuple):
    algo: str
    world: str
    zone: str

    @property
    def id(self) -> str:
        return f"{self.algo}-{self.world}-{self.zone}"

    @property
    def kind(self) -> str:
        """The kind of loop that trains it (``maze``, ``goals``, ``domain``)."""
        return world_kind(self.world)


def world_kind(world: str) -> str:
    if world == "maze":
        return "maze"
    if world in GOAL_WORLDS:
        return "goals"
    if world in DOMAIN_WORLDS:
        return "domain"
    raise LookupError(f"tests/variants.py has no tiny setting for world {world!r}: add its kind")


VARIANTS = tuple(Variant(algo, world, zone) for algo, entry in TEACHERS.items()
                 for world in entry.worlds for zone in entry.zones)
# One (algo, world) per teacher-table entry and world: the richest ZONE variant it offers.
PAIRS = tuple(Variant(algo, world, entry.zones[-1]) for algo, entry in TEACHERS.items()
              for world in entry.worlds)


def _first_world_of_its_kind(variant: Variant) -> bool:
    worlds = TEACHERS[variant.algo].worlds
    return variant.world == next(w for w in worlds if world_kind(w) == variant.kind)


# Every ZONE variant of each entry on the first world of each kind of loop it trains, and its
# richest variant on every other world: REJECT's and GRAD's code is one per kind of loop whatever
# the world, and the world's part of the state is in each world's case. For the matrix whose every
# case compiles programs of its own (the resume matrix): 46 of the 64 variants today.
SPANNING = tuple(v for v in VARIANTS
                 if _first_world_of_its_kind(v) or v.zone == TEACHERS[v.algo].zones[-1])


def tiny(variant: Variant, updates: int = 6, **changes) -> TrainConfig:
    """``variant``'s ``paper`` preset shrunk to a few milliseconds an update, ``updates`` long,
    one update per chunk, a checkpoint every 2; ``changes`` are further nested overrides."""
    sizes = {"maze": MAZE, "goals": GOALS, "domain": DOMAINS}[variant.kind]
    overrides = {**sizes, **EVERY_RUN, "zone": variant.zone, "rounds": updates}
    if variant.kind == "maze":
        # DR with REJECT scores a level by its replays: one level per rollout (dcd's DR).
        overrides["dr"] = {"num_walls": 3, "new_level_per_episode": variant.zone == "none"}
    if variant.kind == "goals" and variant.world.startswith("point"):
        overrides["goals"] = {**GOALS["goals"], "wall_contacts": False}
    config = replace_nested(preset("paper", variant.algo, variant.world), overrides)
    return replace_nested(config, changes) if changes else config


def cli_flags(config: TrainConfig) -> list[str]:
    """The ``zone train`` flags that give ``config`` (``--preset paper``, the algorithm, the
    world, then every field that differs from that preset)."""
    base = preset("paper", config.algo, config.world)
    flags = ["--preset", "paper", "--algo", config.algo, "--world", config.world]
    flags += _flags(to_dict(config), to_dict(base), "")
    return flags


def _flags(values: dict, defaults: dict, prefix: str) -> list[str]:
    flags = []
    for key, value in values.items():
        name = prefix + key.replace("_", "-")
        default = defaults.get(key)
        if isinstance(value, dict):
            flags += _flags(value, default or {}, name + ".")
        elif value != default and key not in ("algo", "world"):
            if isinstance(value, bool):
                flags.append(f"--{prefix}{'' if value else 'no-'}{key.replace('_', '-')}")
            elif isinstance(value, (list, tuple)):
                flags += [f"--{name}", *map(str, value)]
            elif value is None:
                flags += [f"--{name}", "None"]
            else:
                flags += [f"--{name}", str(value)]
    return flags


def rows_of(run_dir: Path) -> list[dict]:
    """A run's metrics without its timing fields (what a resumed run must reproduce)."""
    return [{k: v for k, v in row.items() if k not in TIMING_FIELDS}
            for row in MetricsLog(Path(run_dir) / "metrics.jsonl").read()]


def zone_train(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    """``zone train ARGS`` in a fresh process."""
    return subprocess.run([sys.executable, "-m", "zone.cli", "train", *args], capture_output=True,
                          text=True, timeout=timeout)


def train_until(moment: str, rows: int, *args: str, timeout: float = 600
                ) -> subprocess.CompletedProcess:
    """``zone train ARGS`` in a fresh process that is stopped the moment it has written
    ``rows`` metrics rows (``kill_at.py``): ``moment`` is ``SIGKILL`` (it dies at once, before
    that update's checkpoint) or ``SIGTERM`` (zone's own handler stops it at the chunk's end)."""
    return subprocess.run([sys.executable, str(KILLER), moment, str(rows), "train", *args],
                          capture_output=True, text=True, timeout=timeout)


def printed_resume_command(stderr: str) -> list[str]:
    """The ``Continue with: zone train ...`` command a stopped run printed, as arguments after
    ``zone train``."""
    line = next(line for line in stderr.splitlines() if "Continue with: " in line)
    command = shlex.split(line.split("Continue with: ", 1)[1])
    assert command[:2] == ["zone", "train"] and command[-1] == "--resume", line
    return command[2:]

