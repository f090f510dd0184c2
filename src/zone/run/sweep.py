"""Sweeps: a spec names cells (algorithm x ZONE variant x override grid), each trained over the
same seeds in one program, all under one output folder with an index.

A spec is a TOML file:

    preset = "cpu"                    # the base config (paper or cpu)
    seeds = "0:10"                    # START:STOP or a list of seeds
    cells = [                         # algorithm(s) and ZONE variant(s) per entry, crossed
      {algo = "paired", zone = ["none", "reject", "grad", "reject+grad"]},
      {algo = "grad-only"},
      {algo = ["plr", "accel"], zone = ["none", "reject+grad"]},
      {algo = "paired", zone = "reject", set = {"reject.filter_teacher" = false}},
    ]
    [overrides]                       # applied to every cell (dotted keys for nested fields)
    total_steps = 5_000_000
    [grid]                            # each key a list: one cell per combination
    "ppo.learning_rate" = [1e-4, 3e-4]

An entry's ``set`` changes its own cells only (dotted keys, as in ``[overrides]``, applied after
them); like a grid value it is part of the cells' names (``paired+reject__reject.filter_teacher=
False``), so a switched cell never shares a folder with the plain one.

Backends: ``run_local`` trains the cells one after another on this machine; ``run_ray`` makes
each unfinished cell a Ray task on an existing cluster (every node must see the output folder,
e.g. on a shared filesystem, and have ``zone`` installed), retries a failed task, and reports
the cells that still fail in the index.

The output folder holds ``index.json`` (every cell: name, variant, overrides, seeds, state)
and one folder per cell with a run directory per seed (``<cell>/seed_<n>``). A sweep started
again skips the cells already finished and resumes the unfinished ones from their checkpoints,
so an interruption loses at most the updates since the last checkpoint. ``only`` names the cells
to run (the others are listed in the index as they are, and left alone): a sweep split across
machines, or one whose finished cells were brought back as logs without their checkpoints.
"""

from __future__ import annotations

import itertools
import json
import tomllib
import traceback
from dataclasses import dataclass, field
from pathlib import Path

from zone.run import config as config_lib
from zone.run.config import PRESETS, TrainConfig, parse_seeds
from zone.run.files import CHECKPOINT_NAME, METRICS_NAME, MetricsLog, write_atomic

INDEX_NAME = "index.json"
SPEC_KEYS = {"preset", "seeds", "cells", "overrides", "grid"}


@dataclass(frozen=True)
class Cell:
    """One configuration of a sweep, trained over ``seeds``."""

    name: str
    config: TrainConfig
    seeds: tuple[int, ...]
    overrides: dict = field(default_factory=dict)


def _nested(flat: dict, where: str) -> dict:
    """{"ppo.learning_rate": x} -> {"ppo": {"learning_rate": x}}."""
    out: dict = {}
    for key, value in flat.items():
        parts = key.split(".")
        node = out
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ValueError(f"{where}: {key!r} sets a field inside a value")
        node[parts[-1]] = tuple(value) if isinstance(value, list) else value
    return out


def load_spec(path: Path) -> list[Cell]:
    """The cells a spec file describes; a malformed spec stops with one line saying where."""
    path = Path(path)
    try:
        spec = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise ValueError(f"cannot read sweep spec {path}: {err}") from None
    unknown = set(spec) - SPEC_KEYS
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {', '.join(sorted(unknown))}; "
                         f"expected {', '.join(sorted(SPEC_KEYS))}")
    preset_name = spec.get("preset", "paper")
    if preset_name not in PRESETS:
        raise ValueError(f"{path}: unknown preset {preset_name!r}; known: {', '.join(PRESETS)}")
    seeds = parse_seeds(spec.get("seeds", "0:1"))
    overrides = _nested(spec.get("overrides", {}), f"{path} [overrides]")
    grid = spec.get("grid", {})
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ValueError(f"{path} [grid]: {key!r} must be a non-empty list")
    entries = spec.get("cells") or [{"algo": "dr"}]

    cells = []
    for n, entry in enumerate(entries):
        where = f"{path} cells[{n}]"
        if set(entry) - {"algo", "zone", "set"}:
            raise ValueError(f"{where}: only algo, zone and set may be given, got {sorted(entry)}")
        switches = entry.get("set", {})
        if not isinstance(switches, dict) or any(isinstance(v, dict) for v in switches.values()):
            raise ValueError(f"{where}: set must be a table of dotted keys, got {switches!r}")
        clash = sorted(set(switches) & set(grid))
        if clash:
            raise ValueError(f"{where}: set and [grid] both give {', '.join(clash)}")
        zones, algos = entry.get("zone", "none"), entry.get("algo", "dr")
        for algo, zone in itertools.product(algos if isinstance(algos, list) else [algos],
                                            zones if isinstance(zones, list) else [zones]):
            for combo in itertools.product(*grid.values()):
                chosen = {**switches, **dict(zip(grid, combo))}
                try:
                    chosen_changes = _nested(chosen, where)
                    world = config_lib.merge(overrides, chosen_changes).get("world")
                    changes = config_lib.merge(
                        config_lib.preset_changes(preset_name, algo, world), overrides,
                        chosen_changes, {"zone": zone})
                    config = config_lib.replace_nested(TrainConfig(), changes)
                except (TypeError, ValueError) as err:
                    raise ValueError(f"{where}: {str(err).splitlines()[0]}") from None
                suffix = "".join(f"__{k}={v}" for k, v in chosen.items())
                cells.append(Cell(name=config.variant + suffix, config=config, seeds=seeds,
                                  overrides=chosen))
    names = [cell.name for cell in cells]
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates:
        raise ValueError(f"{path}: cells repeat: {', '.join(duplicates)}")
    return cells


def cell_finished(out: Path, cell: Cell) -> bool:
    """Whether every seed of the cell has its final update logged and checkpointed."""
    from zone.run.train import seed_dir, updates_for

    last = updates_for(cell.config)
    for seed in cell.seeds:
        run = seed_dir(out / cell.name, seed)
        rows = MetricsLog(run / METRICS_NAME).read() if (run / METRICS_NAME).exists() else []
        if not rows or rows[-1]["update"] < last or not (run / CHECKPOINT_NAME).exists():
            return False
    return True


NOT_SELECTED = "not selected"


def select_cells(cells: list[Cell], names: list[str]) -> frozenset[str]:
    """The names of the cells to run, checked against the spec's: an unknown name is an error
    that lists the spec's cells."""
    known = [cell.name for cell in cells]
    unknown = [name for name in names if name not in known]
    if unknown:
        raise ValueError(f"no cell named {', '.join(unknown)} in the spec; its cells: "
                         f"{', '.join(known)}")
    return frozenset(names)


def initial_states(out: Path, cells: list[Cell], only: frozenset[str] | None) -> dict[str, str]:
    """Each cell's state before a sweep runs: done, pending, or not selected (outside ``only``)."""
    return {c.name: ("done" if cell_finished(out, c)
                     else NOT_SELECTED if only is not None and c.name not in only else "pending")
            for c in cells}


def to_run(states: dict[str, str]) -> set[str]:
    """The cells an ``initial_states`` result leaves to run: the pending ones."""
    return {name for name, state in states.items() if state == "pending"}


def run_cell(out: Path, cell: Cell, progress: bool = False) -> str:
    """Trains one cell (all its seeds in one program), resuming it if it was started."""
    from zone.run.train import Trainer, seed_dir

    if cell_finished(out, cell):
        return "done"
    started = any((seed_dir(out / cell.name, s) / METRICS_NAME).exists() for s in cell.seeds)
    trainer = Trainer(cell.config, out / cell.name, resume=started, progress=progress,
                      seeds=cell.seeds)
    trainer.run()
    trainer.save_gifs()
    return "done"


def write_index(out: Path, cells: list[Cell], states: dict[str, str], errors: dict[str, str]) -> None:
    index = {"cells": [{"name": c.name, "variant": c.config.variant, "algo": c.config.algo,
                        "zone": c.config.zone, "overrides": c.overrides, "seeds": list(c.seeds),
                        "dir": c.name, "state": states.get(c.name, "pending"),
                        **({"error": errors[c.name]} if c.name in errors else {})}
                       for c in cells]}
    write_atomic(out / INDEX_NAME, json.dumps(index, indent=2).encode())


def run_local(out: Path, cells: list[Cell], progress: bool = True,
              only: frozenset[str] | None = None) -> dict[str, str]:
    """Runs the unfinished cells (of ``only``, when given) one after another on this machine. A
    cell that fails is reported in the index and the sweep goes on; running the sweep again
    retries only what is unfinished."""
    out.mkdir(parents=True, exist_ok=True)
    states = initial_states(out, cells, only)
    errors: dict[str, str] = {}
    write_index(out, cells, states, errors)
    pending = to_run(states)
    for cell in cells:
        if cell.name not in pending:
            continue
        states[cell.name] = "running"
        write_index(out, cells, states, errors)
        try:
            states[cell.name] = run_cell(out, cell, progress)
        except Exception as err:  # a failed cell must not stop the others
            states[cell.name] = "failed"
            errors[cell.name] = f"{type(err).__name__}: {err}".splitlines()[0]
            traceback.print_exc()
        write_index(out, cells, states, errors)
    return states


def _cell_task(out: str, cell: Cell) -> str:
    """A Ray task's body: one cell on whichever node runs it. Each attempt names its node in the
    worker's log (``ray logs``), so a cell retried after its node was lost shows where it went."""
    import os
    import socket

    import ray

    from zone import enable_compilation_cache

    node = ray.get_runtime_context().get_node_id()
    print(f"zone sweep: cell {cell.name} on node {node} ({socket.gethostname()}, "
          f"pid {os.getpid()})", flush=True)
    enable_compilation_cache()
    return run_cell(Path(out), cell)


def run_ray(out: Path, cells: list[Cell], address: str, retries: int = 2,
            cpus_per_cell: float = 1, only: frozenset[str] | None = None) -> dict[str, str]:
    """Runs every unfinished cell (of ``only``, when given) as a Ray task on the cluster at
    ``address``; a task that fails is retried ``retries`` times, then reported as failed.
    Results land in ``out``, which the driver and every node must share."""
    import ray

    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    states = initial_states(out, cells, only)
    errors: dict[str, str] = {}
    write_index(out, cells, states, errors)
    chosen = to_run(states)
    ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
    try:
        task = ray.remote(num_cpus=cpus_per_cell, max_retries=retries,
                          retry_exceptions=True)(_cell_task)
        pending = {task.remote(str(out), cell): cell for cell in cells if cell.name in chosen}
        for cell in pending.values():
            states[cell.name] = "running"
        write_index(out, cells, states, errors)
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            cell = pending.pop(ref)
            try:
                states[cell.name] = ray.get(ref)
            except Exception as err:  # reported in the index; the other cells go on
                states[cell.name] = "failed"
                cause = getattr(err, "cause", None) or err
                errors[cell.name] = f"{type(cause).__name__}: {cause}".splitlines()[0]
            write_index(out, cells, states, errors)
    finally:
        ray.shutdown()
    return states

