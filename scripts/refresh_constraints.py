"""Refreshes ``constraints.txt``: the exact versions of every package zone, its tests and its
docs install, which ``.ci/run`` and the README's commands install with (``pip install -e . -c
constraints.txt``), so that an install works on any day while ``pyproject.toml`` keeps ranges.

It makes a fresh virtual environment in a temporary folder, installs ``.[test,docs]`` there from
the ranges alone (the newest releases they admit), writes what was installed, and prints what
changed against the file it replaces. Run it, run the tests with the new file, and commit both
with the figures measured on them (``benchmarks/RESULTS.md`` names the file's date).

    python scripts/refresh_constraints.py [--dry-run]
"""

from __future__ import annotations

import argparse
import datetime
import subprocess
import sys
import tempfile
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONSTRAINTS = ROOT / "constraints.txt"
HEADER = ("# The exact versions zone's figures and tests were measured with; pyproject.toml keeps "
          "ranges.\n# Install with: pip install -e . -c constraints.txt "
          "(scripts/refresh_constraints.py rewrites it).\n")


def pins(text: str) -> dict[str, str]:
    """name -> version of the ``name==version`` lines of a freeze or a constraints file."""
    out = {}
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("#") and "==" in line:
            name, version = line.split("==", 1)
            out[name.lower()] = version
    return out


def fresh_freeze() -> str:
    with tempfile.TemporaryDirectory() as folder:
        venv.create(folder, with_pip=True)
        python = Path(folder) / "bin" / "python"
        subprocess.run([python, "-m", "pip", "install", "-q", "-e", f"{ROOT}[test,docs]"],
                       check=True)
        frozen = subprocess.run([python, "-m", "pip", "freeze", "--exclude-editable"],
                                check=True, capture_output=True, text=True).stdout
    return frozen


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dry-run", action="store_true", help="print the changes, write nothing")
    args = parser.parse_args()
    new = pins(fresh_freeze())
    old = pins(CONSTRAINTS.read_text()) if CONSTRAINTS.exists() else {}
    for name in sorted(old.keys() | new.keys()):
        if old.get(name) != new.get(name):
            print(f"{name}: {old.get(name, '-')} -> {new.get(name, '-')}")
    if not args.dry_run:
        body = "".join(f"{name}=={version}\n" for name, version in sorted(new.items()))
        CONSTRAINTS.write_text(f"{HEADER}# Written {datetime.date.today()} on Python "
                               f"{sys.version.split()[0]}.\n{body}")
        print(f"wrote {CONSTRAINTS} ({len(new)} packages)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
