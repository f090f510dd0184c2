"""``zone`` commands for the tests: in the test's process (``cli.main``, as the ``zone`` script
calls it: its compiled programs stay loaded, and no interpreter starts), or as a user starts one
(``python -m zone.cli``), where a test is about the process itself: its exit status and streams
reaching the shell, a signal."""

from __future__ import annotations

import subprocess
import sys
from types import SimpleNamespace

import zone.cli as cli


def in_process(capsys, *args: str) -> SimpleNamespace:
    """``zone ARGS`` run by ``cli.main``: ``returncode`` (a help page's ``SystemExit`` included),
    ``stdout`` and ``stderr``, as ``subprocess.run`` gives them."""
    capsys.readouterr()
    try:
        status = cli.main(list(args))
    except SystemExit as stop:
        status = stop.code
    out, err = capsys.readouterr()
    return SimpleNamespace(returncode=status, stdout=out, stderr=err)


def as_a_process(*args: str, **kwargs) -> subprocess.CompletedProcess:
    """``python -m zone.cli ARGS``, its output captured as text."""
    return subprocess.run([sys.executable, "-m", "zone.cli", *args], capture_output=True,
                          text=True, **kwargs)
