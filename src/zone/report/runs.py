"""Run folders as the report reads them: every folder under the given DIRs that holds
``config.json`` and ``metrics.jsonl`` is a ``Run``; runs group by their sweep cell (the folder
above ``seed_<n>``) or, outside a sweep, by variant (``Group``); the seeds of a group are its
runs. A run in progress counts with the rows it has (a torn last line, a write under way, is
left out); a folder that cannot be reported (no config, no metrics yet, a file that does not
parse, not a run at all) is ``Skipped`` with its reason."""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from zone.envs import catalog
from zone.run.files import CONFIG_NAME, METRICS_NAME, RUN_INFO_NAME

# The config fields every page reads, and their types.
REQUIRED_CONFIG = {"seed": int, "algo": str, "zone": str}


@dataclass
class Run:
    path: Path
    config: dict
    info: dict
    rows: list[dict]

    @property
    def seed(self) -> int:
        return int(self.config["seed"])


@dataclass
class Group:
    name: str
    runs: list[Run] = field(default_factory=list)

    @property
    def variant(self) -> str:
        return self.runs[0].info.get("variant") or variant_name(self.runs[0].config)

    @property
    def mazes(self) -> list[str]:
        return list(self.runs[0].config["eval"]["mazes"])


def variant_name(config: dict) -> str:
    return config["algo"] if config["zone"] == "none" else f"{config['algo']}+{config['zone']}"


@dataclass
class Skipped:
    """A folder the report leaves out, and why (one line)."""
    path: Path
    reason: str


class NotARun(ValueError):
    """A folder that cannot be reported as a run; the message says why."""


def _read_json(path: Path):
    """The JSON in ``path``; NotARun names the file and what is wrong with it."""
    try:
        return json.loads(path.read_bytes())
    except OSError as err:
        raise NotARun(f"{path.name} cannot be read ({err.strerror or err})") from None
    except (ValueError, UnicodeDecodeError) as err:
        raise NotARun(f"{path.name} is not valid JSON ({err})") from None


def _json_object(line: bytes) -> dict | None:
    """A line of JSON holding an object, or None where it is not one."""
    try:
        row = json.loads(line)
    except (ValueError, UnicodeDecodeError):
        return None
    return row if isinstance(row, dict) else None


def read_rows(path: Path) -> list[dict]:
    """The rows of a ``metrics.jsonl``, read as a run in progress leaves it: a last line that
    does not parse (a write under way or cut short) is left out. An unreadable file, or a line
    before the last that is not a JSON object, raises NotARun."""
    try:
        lines = [line for line in path.read_bytes().split(b"\n") if line.strip()]
    except OSError as err:
        raise NotARun(f"{METRICS_NAME} cannot be read ({err.strerror or err})") from None
    rows = []
    for number, line in enumerate(lines, start=1):
        row = _json_object(line)
        if row is None:
            if number == len(lines):
                break
            raise NotARun(f"{METRICS_NAME}: row {number} of {len(lines)} is not a JSON object")
        rows.append(row)
    return rows


def _known_worlds() -> set[str]:
    """The worlds a run can train in: the maze, the goal worlds and the goal domains."""
    return set(catalog.WORLDS)


def config_problem(config) -> str | None:
    """Why ``config`` (a parsed config.json) cannot be reported, or None when it can: the
    fields the pages read must be there, with their types."""
    if not isinstance(config, dict):
        return f"{CONFIG_NAME} is not a JSON object"
    for key, kind in REQUIRED_CONFIG.items():
        if not isinstance(config.get(key), kind):
            return f"{CONFIG_NAME} has no {kind.__name__} '{key}'"
    world = config.get("world", "maze")
    if world not in _known_worlds():
        return f"{CONFIG_NAME} names an unknown world {world!r}"
    evaluation = config.get("eval")
    mazes = evaluation.get("mazes") if isinstance(evaluation, dict) else None
    if world in catalog.MAZE and not (isinstance(mazes, list) and all(isinstance(m, str) for m in mazes)):
        return f"{CONFIG_NAME} lists no evaluation mazes (eval.mazes)"
    return None


def _run_info(path: Path) -> dict:
    """The run's ``run.json`` (its variant's name and code version), empty where it is missing
    or unreadable: the report does without it."""
    try:
        info = _read_json(path / RUN_INFO_NAME) if (path / RUN_INFO_NAME).exists() else {}
    except NotARun:
        return {}
    return info if isinstance(info, dict) else {}


def read_run(path: Path) -> Run:
    """The run in folder ``path``; NotARun says why it cannot be reported."""
    for name, missing in ((CONFIG_NAME, f"no {CONFIG_NAME} beside {METRICS_NAME}"),
                          (METRICS_NAME, f"no {METRICS_NAME} yet (no update logged)")):
        if not (path / name).is_file():
            raise NotARun(missing)
    config = _read_json(path / CONFIG_NAME)
    problem = config_problem(config)
    if problem:
        raise NotARun(problem)
    return Run(path, config, _run_info(path), read_rows(path / METRICS_NAME))


def find_runs(dirs: list[Path]) -> tuple[list[Run], list[Skipped]]:
    """The usable runs under ``dirs``, and the folders skipped with their reasons. A folder
    that holds ``config.json`` or ``metrics.jsonl`` is a run, or is skipped; a DIR that holds
    neither anywhere (or does not exist) is skipped as a whole."""
    runs, skipped = [], []
    for d in map(Path, dirs):
        if not d.is_dir():
            skipped.append(Skipped(d, "no such folder"))
            continue
        found = sorted({p.parent for name in (CONFIG_NAME, METRICS_NAME) for p in d.rglob(name)})
        if not found:
            skipped.append(Skipped(d, f"not a run: no folder inside holds {CONFIG_NAME} and "
                                      f"{METRICS_NAME}"))
        for path in found:
            try:
                runs.append(read_run(path))
            except NotARun as err:
                skipped.append(Skipped(path, str(err)))
    return runs, skipped


def group_runs(runs: list[Run]) -> list[Group]:
    groups: dict[str, Group] = {}
    for run in runs:
        in_sweep = re.fullmatch(r"seed_\d+", run.path.name)
        name = run.path.parent.name if in_sweep else (run.info.get("variant") or variant_name(run.config))
        groups.setdefault(name, Group(name)).runs.append(run)
    return list(groups.values())


def common_mazes(groups: list[Group]) -> list[str]:
    """The held-out mazes every group was evaluated on, in the first group's order."""
    mazes = [m for m in groups[0].mazes if all(m in g.mazes for g in groups)]
    if not mazes:
        raise ValueError("the runs share no evaluation maze: report them separately")
    return mazes


def base_of(group: Group, names: list[str]) -> str | None:
    """The base algorithm a variant improves on: paired for paired+..., and for grad-only; dr
    for dr+...; None when that base is not in the report."""
    from zone.teachers.registry import TEACHERS

    algo = group.runs[0].config["algo"]
    base = TEACHERS[algo].base if algo in TEACHERS else algo
    return base if base in names and base != group.name else None


def finite(value) -> bool:
    """Whether ``value`` is a finite number (not a bool, a string, None, NaN or infinite)."""
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value))


def series(run: Run, key: str) -> tuple[np.ndarray, np.ndarray]:
    """(env_steps, values) of the rows where ``key`` and ``env_steps`` hold finite numbers."""
    points = [(r.get("env_steps"), r.get(key)) for r in run.rows]
    points = [(s, v) for s, v in points if finite(s) and finite(v)]
    if not points:
        return np.zeros(0), np.zeros(0)
    steps, values = zip(*points)
    return np.asarray(steps, float), np.asarray(values, float)


def three_points(group: Group, pattern: str) -> list[Path]:
    """The first seed's images matching ``pattern`` at the start, middle and end of training
    (all of them when there are three or fewer)."""
    images = sorted((group.runs[0].path / "images").glob(pattern))
    return images if len(images) <= 3 else [images[0], images[len(images) // 2], images[-1]]


def is_goal_run(group: Group) -> bool:
    """Whether the group's runs reach for goals (not the maze's family)."""
    return group.runs[0].config.get("world", "maze") not in catalog.MAZE
