"""A run directory's files: atomic writes, the metrics log, checkpoints.

Layout of a run directory::

    config.json        the TrainConfig, as JSON
    metrics.jsonl      one JSON object per update
    checkpoint.zckpt   the latest checkpoint (written atomically)
    checkpoint.previous.zckpt
                       the one before it, which resume falls back to if the latest is damaged
    tb/                tensorboard event files
    images/            pictures of training levels, GIFs of the student on held-out mazes
    eval.json          the latest held-out evaluation (written by ``zone eval`` and at the end)

A checkpoint is a magic line, a JSON header line (format version, update count, the config it
was written under, the payload's length and SHA-256), then the flax-serialised training state.
Anything that does not check out is refused with one line saying why.
"""

from __future__ import annotations

import errno
import hashlib
import json
import math
import os
import sys
from pathlib import Path
from typing import Callable

import jax
import numpy as np
from flax import serialization

CHECKPOINT_MAGIC = b"ZONE-CHECKPOINT\n"
CHECKPOINT_VERSION = 1
CHECKPOINT_NAME = "checkpoint.zckpt"
PREVIOUS_CHECKPOINT_NAME = "checkpoint.previous.zckpt"
DAMAGED_CHECKPOINT_NAME = "checkpoint.damaged.zckpt"
METRICS_NAME = "metrics.jsonl"
GOALS_NAME = "goals.jsonl"
CONFIG_NAME = "config.json"
RUN_INFO_NAME = "run.json"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used; the message is one line saying why."""


class DamagedCheckpointError(CheckpointError):
    """A checkpoint whose bytes do not check out (unreadable, truncated, altered), as opposed to
    a sound one written under another config."""


class RunFileError(Exception):
    """A run's file that could not be written (full disk, no permission, read-only place); the
    message is one line naming the file and the reason, ``errno`` the OS's code."""

    def __init__(self, message: str, errno_code: int | None):
        super().__init__(message)
        self.errno = errno_code


def file_error(err: OSError, path: Path) -> RunFileError:
    """``err`` (raised while writing ``path``) as one line: the file, the reason, its errno."""
    code = errno.errorcode.get(err.errno, str(err.errno)) if err.errno else type(err).__name__
    reason = err.strerror or str(err)
    return RunFileError(f"cannot write {path}: {reason} ({code})", err.errno)


def write_atomic(path: Path, data: bytes, keep_previous: Path | None = None) -> None:
    """Writes ``data`` to ``path`` so that readers see the old file or the new one, never half;
    with ``keep_previous`` the old one is moved there once the new one is written in full. A
    failed write leaves the old file as it was and raises RunFileError."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        if keep_previous is not None and path.exists():
            os.replace(path, keep_previous)
        os.replace(tmp, path)
    except OSError as err:
        _remove_quietly(tmp)
        raise file_error(err, path) from None


def remove_stale_temporaries(folder: Path) -> list[Path]:
    """Removes the temporary files ``write_atomic`` left in ``folder`` (and one level of
    sub-folders, ``images/``) when its process was killed mid-write; returns them. Only the
    folder's one writer, holding its lock, may call this: another writer's file in progress
    would look the same. Without it, every kill during a checkpoint's write would leave a copy
    of the state behind, until the disk filled."""
    folder = Path(folder)
    stale = [p for pattern in (".*.tmp", "*/.*.tmp") for p in folder.glob(pattern)]
    for path in stale:
        _remove_quietly(path)
    return stale


def _remove_quietly(path: Path) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass


def save_checkpoint(path: Path, state, update: int, config: dict) -> None:
    """Writes the checkpoint at ``path`` atomically, the one it replaces kept as
    ``checkpoint.previous.zckpt`` beside it (the new one is written in full before either is
    touched, so a failed write leaves both as they were)."""
    path = Path(path)
    payload = serialization.to_bytes(state)
    header = {
        "version": CHECKPOINT_VERSION,
        "update": int(update),
        "config": config,
        "payload_bytes": len(payload),
        "payload_sha256": hashlib.sha256(payload).hexdigest(),
    }
    write_atomic(path, CHECKPOINT_MAGIC + json.dumps(header, sort_keys=True).encode() + b"\n"
                 + payload, keep_previous=path.with_name(PREVIOUS_CHECKPOINT_NAME))


def checkpoint_candidates(run_dir: Path) -> list[Path]:
    """The checkpoints a resume may start from, newest first (those that exist). A save that
    died between its two renames leaves only the previous one."""
    return [p for p in (Path(run_dir) / CHECKPOINT_NAME, Path(run_dir) / PREVIOUS_CHECKPOINT_NAME)
            if p.exists()]


def load_latest_checkpoint(run_dir: Path, target, config: dict, ignore: tuple[str, ...] = (),
                           upgrade: Callable[[dict], dict] = lambda saved: saved):
    """``load_checkpoint`` of the run's latest checkpoint, falling back to the previous one
    with a one-line warning when the latest is damaged (it is then set aside as
    ``checkpoint.damaged.zckpt``). A checkpoint of another config stops as ever. Returns (state,
    update), or None when the run has no checkpoint."""
    candidates = checkpoint_candidates(run_dir)
    for i, path in enumerate(candidates):
        try:
            return load_checkpoint(path, target, config, ignore, upgrade)
        except DamagedCheckpointError as err:
            if i + 1 == len(candidates):
                raise
            print(f"zone: warning: {err}; resuming from {candidates[i + 1].name} instead",
                  file=sys.stderr)
            os.replace(path, path.with_name(DAMAGED_CHECKPOINT_NAME))
    return None


def read_checkpoint_header(path: Path) -> tuple[dict, bytes]:
    """Returns (header, payload) after checking the magic, header, length and checksum."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise DamagedCheckpointError(f"cannot read checkpoint {path}: {err.strerror}") from None
    if not data.startswith(CHECKPOINT_MAGIC):
        raise DamagedCheckpointError(f"{path} is not a zone checkpoint (bad magic line)")
    rest = data[len(CHECKPOINT_MAGIC):]
    line_end = rest.find(b"\n")
    try:
        header = json.loads(rest[:line_end])
        payload = rest[line_end + 1:]
        expected_bytes, expected_hash = header["payload_bytes"], header["payload_sha256"]
    except (ValueError, KeyError, TypeError):
        raise DamagedCheckpointError(f"{path} is corrupt: unreadable header") from None
    if header.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{path} has format version {header.get('version')}, "
                              f"this zone reads version {CHECKPOINT_VERSION}")
    if len(payload) != expected_bytes:
        raise DamagedCheckpointError(f"{path} is corrupt: payload is {len(payload)} bytes, "
                                     f"header says {expected_bytes} (truncated write?)")
    if hashlib.sha256(payload).hexdigest() != expected_hash:
        raise DamagedCheckpointError(f"{path} is corrupt: payload checksum does not match")
    return header, payload


def load_checkpoint(path: Path, target, config: dict, ignore: tuple[str, ...] = (),
                    upgrade: Callable[[dict], dict] = lambda saved: saved):
    """Restores the state saved at ``path`` into the structure of ``target``.

    Refuses a checkpoint written under a config that differs from ``config`` in any field not
    named in ``ignore``, naming the first differing fields; ``upgrade`` first completes the saved
    config (a checkpoint of an older zone lacks the fields added since, which take their
    defaults). Returns (state, update).
    """
    header, payload = read_checkpoint_header(path)
    differences = config_differences(upgrade(header["config"]), config, ignore)
    if differences:
        raise CheckpointError(f"{path} was written under a different config: "
                              + "; ".join(differences[:3]))
    try:
        state = serialization.from_bytes(target, payload)
    except Exception as err:  # flax raises several types for a mismatched state
        first_line = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise CheckpointError(f"{path} does not match this run's state: {first_line}") from None
    mismatch = first_leaf_mismatch(state, target)
    if mismatch:
        raise CheckpointError(f"{path} does not match this run's state: {mismatch}")
    return state, header["update"]


def first_leaf_mismatch(restored, target) -> str | None:
    """The first array of ``restored`` whose shape or dtype differs from ``target``'s, in
    words, or None. flax restores whatever arrays the bytes hold into the target's structure
    without comparing them, so a checkpoint of a differently sized network would otherwise load
    and fail later, far from the cause."""
    restored_leaves = jax.tree_util.tree_leaves_with_path(restored)
    target_leaves = jax.tree_util.tree_leaves(target)
    for (where, got), want in zip(restored_leaves, target_leaves):
        got_shape, want_shape = np.shape(got), np.shape(want)
        got_dtype, want_dtype = _dtype(got), _dtype(want)
        if got_shape != want_shape or got_dtype != want_dtype:
            return (f"{jax.tree_util.keystr(where)} is {got_dtype}{list(got_shape)} there, "
                    f"{want_dtype}{list(want_shape)} here")
    return None


def _dtype(leaf) -> np.dtype:
    """An array's (or a shape template's) dtype; a Python number's as NumPy would store it."""
    return np.dtype(leaf.dtype) if hasattr(leaf, "dtype") else np.result_type(leaf)


def config_differences(saved: dict, current: dict, ignore=(), prefix: str = "") -> list[str]:
    """Human-readable differences between two nested config dicts, ignoring named fields."""
    out = []
    for key in sorted(set(saved) | set(current)):
        name = f"{prefix}{key}"
        if name in ignore:
            continue
        a, b = saved.get(key, "<missing>"), current.get(key, "<missing>")
        if isinstance(a, dict) and isinstance(b, dict):
            out += config_differences(a, b, ignore, name + ".")
        elif _normalise(a) != _normalise(b):
            out.append(f"{name} is {a!r} there, {b!r} here")
    return out


def _normalise(value):
    return list(value) if isinstance(value, tuple) else value


class MetricsLog:
    """The append-only ``metrics.jsonl``. A metric that is not finite is left out of its row:
    NaN marks what was not measured in that update (a skipped learner's PPO statistics, a
    return with no finished episode)."""

    def __init__(self, path: Path):
        self.path = Path(path)

    def truncate_after(self, update: int) -> None:
        """Cuts the log back to the rows of updates 1 .. ``update`` (a checkpoint's): the rows
        past it, left by a run that died after its last checkpoint, are computed again on
        resume. A torn last line (a crash mid-write) is dropped with them. A malformed line
        before the last, or a log that lacks some of the rows up to ``update``, cannot be
        recovered and stops with one line naming the file (and the line)."""
        if not self.path.exists():
            return
        lines = self.path.read_bytes().split(b"\n")
        kept, last = [], 0
        for number, line in enumerate(lines, start=1):
            if not line.strip():
                continue
            row = _parse_row(line)
            if row is None:
                if any(rest.strip() for rest in lines[number:]):
                    raise CheckpointError(f"{self.path}:{number}: not a metrics row (the log is "
                                          f"damaged before its end)")
                break  # the torn last line of a write that never finished
            if row["update"] <= update:
                kept.append(line)
                last = max(last, row["update"])
        if last < update:
            raise CheckpointError(f"{self.path} ends at update {last}, but the checkpoint is at "
                                  f"update {update}: rows {last + 1}-{update} are lost")
        write_atomic(self.path, b"".join(line + b"\n" for line in kept))

    def append(self, rows: list[dict]) -> None:
        """Appends the rows (a failed write raises RunFileError; the torn line it may leave is
        recovered on resume)."""
        try:
            with open(self.path, "a") as f:
                for row in rows:
                    f.write(json.dumps(finite_only(row)) + "\n")
                f.flush()
                os.fsync(f.fileno())
        except OSError as err:
            raise file_error(err, self.path) from None

    def read(self) -> list[dict]:
        if not self.path.exists():
            return []
        return [json.loads(line) for line in self.path.read_text().splitlines() if line.strip()]


def _parse_row(line: bytes) -> dict | None:
    """A metrics line as a dict with an int ``update``, or None where it is not one."""
    try:
        row = json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None
    if not isinstance(row, dict) or not isinstance(row.get("update"), int):
        return None
    return row


def finite_only(row: dict) -> dict:
    """The row without its non-finite (NaN, infinite) and None values."""
    return {k: v for k, v in row.items()
            if v is not None and not (isinstance(v, float) and not math.isfinite(v))}


def run_info(variant: str) -> dict:
    """What identifies a run beyond its config: the variant's name, and the code and library
    versions that produced it (the git commit when the package runs from a checkout)."""
    import platform
    import subprocess
    import time

    import jax

    import zone

    source = Path(zone.__file__).resolve().parent

    def git(*args):
        try:
            done = subprocess.run(["git", *args], cwd=source, capture_output=True, text=True,
                                  timeout=10, check=False)
        except (OSError, subprocess.TimeoutExpired):
            return None
        return done.stdout.strip() if done.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    return {
        "variant": variant,
        "zone_version": zone.__version__,
        "git_commit": commit,
        "git_dirty": bool(git("status", "--porcelain", "--untracked-files=no")) if commit else None,
        "jax_version": jax.__version__,
        "python": platform.python_version(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
