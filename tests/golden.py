"""Golden metrics: a tiny run of every variant, its ``metrics.jsonl`` kept in ``tests/golden/``,
so that a change that should not change the numbers (a refactor, a move of files) is checked
to change none of them (``tests/test_golden_metrics.py``).

    python tests/golden.py record [VARIANT_ID ...]     # write tests/golden/<id>.jsonl
    python tests/golden.py check [VARIANT_ID ...]      # compare, printing every difference

Record only on purpose, on the code whose numbers are the reference, never to make a failing
check pass. Today's files were recorded on commit 0d17b60, the code before the package was laid
out by job, with this file (as of e5510af) and ``variants.py`` copied into its checkout.

A recording's floats are those of the machine that computed them: XLA compiles for the host's
CPU (its instruction set, the cache sizes its matrix products block for), so another CPU rounds
some operations differently and a run there moves the last bits. ``record`` therefore writes
``tests/golden/MACHINE.json``, the recording machine's ``machine()``; the tests compare bit for
bit on that machine and within a tolerance on any other (``conftest.recorded_numbers``). The
first files (2026-12-22) named no machine, and on another CPU (2026-12-24, AVX-512) 26 of their
29 runs differed in the last bits: they were recorded again there from 0d17b60, and the moved
code's runs equal them bit for bit.
"""

from __future__ import annotations

import hashlib
import json
import platform
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from variants import VARIANTS, Variant, rows_of, tiny  # noqa: E402

GOLDEN = Path(__file__).resolve().parent / "golden"
UPDATES = 4
# The variants with golden files: every one the maze offers; Goal GAN with and without REJECT
# on the point U-maze; Goal GAN on the free ant; PAIRED and Goal GAN on the point mass.
GOLDEN_VARIANTS = tuple(v for v in VARIANTS if v.world == "maze") + (
    Variant("goalgan", "point-umaze", "none"), Variant("goalgan", "point-umaze", "reject"),
    Variant("goalgan", "ant", "none"), Variant("paired", "point-mass", "none"),
    Variant("goalgan", "point-mass", "none"))


MACHINE_PATH = GOLDEN / "MACHINE.json"


def machine() -> dict:
    """What decides a compiled program's floats on this machine: the CPU (its name, cache size
    and instruction-set flags, from ``/proc/cpuinfo`` where Linux gives it) and jaxlib."""
    import jaxlib
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        lines = []
    fields = {}
    for line in lines:   # the first processor's fields: the others' are the same
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    flags = " ".join(sorted(fields.get("flags", "").split()))
    return {"cpu": {"name": fields.get("model name", platform.processor() or platform.machine()),
                    "cache": fields.get("cache size", ""),
                    "flags": hashlib.sha256(flags.encode()).hexdigest()[:16]},
            "jaxlib": jaxlib.__version__}


def recorded_on_this_machine(machine_path: Path = MACHINE_PATH) -> bool:
    """Whether ``machine_path`` (a recording's ``machine()``) names this machine as the one that
    recorded it: False where there is no such file."""
    try:
        return json.loads(Path(machine_path).read_text()) == machine()
    except (OSError, ValueError):
        return False


def golden_path(variant: Variant) -> Path:
    return GOLDEN / f"{variant.id}.jsonl"


def run_rows(variant: Variant) -> list[dict]:
    """The metrics (timing aside) of ``variant``'s tiny run of ``UPDATES`` updates."""
    from zone.run.train import Trainer
    with tempfile.TemporaryDirectory() as run_dir:
        Trainer(tiny(variant, UPDATES), Path(run_dir), progress=False).run()
        return rows_of(Path(run_dir))


def read_golden(variant: Variant) -> list[dict]:
    return [json.loads(line) for line in golden_path(variant).read_text().splitlines()]


def differences(got: list[dict], want: list[dict], rtol: float = 0.0, atol: float = 0.0
                ) -> list[str]:
    """Every value that differs, in words (empty when every value is equal): numbers further
    apart than ``atol + rtol * |wanted|``, anything else not equal."""
    out = [f"{len(got)} rows, the golden file has {len(want)}"] if len(got) != len(want) else []
    for g, w in zip(got, want):
        for key in sorted(g.keys() | w.keys()):
            a, b = g.get(key), w.get(key)
            numbers = all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in (a, b))
            if a != b and not (numbers and abs(a - b) <= atol + rtol * abs(b)):
                out.append(f"update {w.get('update')}: {key} is {a!r}, golden {b!r}")
    return out


def main(argv: list[str]) -> int:
    from zone import enable_compilation_cache
    enable_compilation_cache()
    command, ids = argv[0], set(argv[1:])
    chosen = [v for v in GOLDEN_VARIANTS if not ids or v.id in ids]
    failed = 0
    if command == "record":
        GOLDEN.mkdir(exist_ok=True)
        MACHINE_PATH.write_text(json.dumps(machine(), indent=1, sort_keys=True) + "\n")
    for variant in chosen:
        rows = run_rows(variant)
        if command == "record":
            golden_path(variant).write_text("".join(json.dumps(r, sort_keys=True) + "\n"
                                                    for r in rows))
            print(f"recorded {golden_path(variant).name}: {len(rows)} rows")
        else:
            found = differences(rows, read_golden(variant))
            failed += bool(found)
            print(f"{variant.id}: {'same' if not found else f'{len(found)} differences'}")
            for line in found[:20]:
                print(f"  {line}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:] or ["check"]))
