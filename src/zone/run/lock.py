"""One writer per folder: a run directory (``zone train``, ``zone eval``, a sweep's cell) or a
sweep's output folder (``zone sweep``).

The lock is ``FOLDER/.lock``, held with ``flock`` for as long as the writer runs and holding the
writer's PID, host and start time. The kernel drops a ``flock`` when its process dies however it
dies (SIGKILL included), so a lock file that names a writer but is not locked was left by a
process that is gone: the next writer takes it over with a warning. A clean release empties the
file.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import sys
import time
import weakref
from pathlib import Path

from zone.run.files import file_error

LOCK_NAME = ".lock"


class FolderInUseError(ValueError):
    """Another live process writes to the folder; the message names it."""


class FolderLock:
    """An exclusive lock on ``folder`` for ``what`` (the writer's command, for messages).
    ``acquire`` and ``release`` are idempotent; a context manager acquires and releases."""

    def __init__(self, folder: Path, what: str):
        self.folder, self.what = Path(folder), what
        self.path = self.folder / LOCK_NAME
        self._release: weakref.finalize | None = None

    @property
    def held(self) -> bool:
        return self._release is not None and self._release.alive

    def acquire(self) -> "FolderLock":
        """Takes the lock, or raises FolderInUseError naming the live holder."""
        if self.held:
            return self
        self.folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            os.close(fd)
            if err.errno not in (errno.EWOULDBLOCK, errno.EACCES):
                raise
            raise FolderInUseError(f"{self.folder} is in use by {describe(read_holder(self.path))}: "
                                   f"one writer per folder; wait for it to finish or stop "
                                   f"it") from None
        left = os.pread(fd, 4096, 0)
        if left.strip():
            print(f"zone: warning: taking over {self.path}, left by {describe(_parse(left))}, "
                  f"which is no longer running", file=sys.stderr)
        holder = {"pid": os.getpid(), "host": socket.gethostname(), "what": self.what,
                  "since": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, json.dumps(holder).encode(), 0)
            os.fsync(fd)
        except OSError as err:   # a full disk, a read-only place: one line naming the lock
            os.close(fd)
            raise file_error(err, self.path) from None
        # Released by ``release``, or when the lock is garbage-collected or the interpreter exits.
        self._release = weakref.finalize(self, _let_go, fd)
        return self

    def release(self) -> None:
        """Empties the lock file (a clean end) and lets the lock go."""
        if self._release is not None:
            self._release()

    def __enter__(self) -> "FolderLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def _let_go(fd: int) -> None:
    try:
        os.ftruncate(fd, 0)
    finally:
        os.close(fd)  # closing the descriptor drops the flock


def read_holder(path: Path) -> dict:
    """What the lock file at ``path`` says of its holder ({} when empty or unreadable)."""
    try:
        return _parse(Path(path).read_bytes())
    except OSError:
        return {}


def describe(holder: dict) -> str:
    if not holder:
        return "another process"
    return (f"{holder.get('what', 'a zone process')} (PID {holder.get('pid', '?')} on "
            f"{holder.get('host', '?')}, since {holder.get('since', '?')})")


def _parse(data: bytes) -> dict:
    try:
        holder = json.loads(data)
    except (ValueError, UnicodeDecodeError):
        return {}
    return holder if isinstance(holder, dict) else {}
