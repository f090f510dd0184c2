"""A pytest plugin that sums where a test process's JAX time goes: tracing, lowering to MLIR,
compiling or reading the compilation cache, as JAX's own monitoring events report them. Each
process (the main one, each xdist worker) writes its sums to ``$ZONE_JAX_TIME_DIR/<worker>.json``
when its session ends; ``summed`` adds them up. ``tier_time.py`` loads it through
``PYTEST_PLUGINS``, so the tier's command stays the README's. A measurement, not a test: it
changes nothing a test sees. The tests' own ``zone`` processes are not counted.
"""

from __future__ import annotations

import collections
import json
import os
import time
from pathlib import Path

# JAX's duration events (``jax.monitoring``), by what they time. A cache hit's reading is inside
# its compile event, and is also reported alone.
EVENTS = {"/jax/core/compile/jaxpr_trace_duration": "trace",
          "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
          "/jax/core/compile/backend_compile_duration": "compile or read the cache",
          "/jax/compilation_cache/cache_retrieval_time_sec": "of which read the cache"}
DIRECTORY = "ZONE_JAX_TIME_DIR"
# An event this long is a loop's update or chunk, not an eager operation's program: the large
# ones are summed apart too, to tell the two costs apart.
LARGE_SECONDS = 1.0

_seconds: collections.Counter = collections.Counter()
_counts: collections.Counter = collections.Counter()
# Pytest imports the plugin as its session starts.
_STARTED = time.perf_counter()


def large(kind: str) -> str:
    """The name of ``kind``'s events over ``LARGE_SECONDS``."""
    return f"{kind}, over a second"


def _record(event: str, duration: float, **_) -> None:
    if event in EVENTS:
        name = EVENTS[event]
        for kind in [name, large(name)] if duration > LARGE_SECONDS else [name]:
            _seconds[kind] += duration
            _counts[kind] += 1


def pytest_configure(config) -> None:
    import jax   # here, not above: tier_time.py imports ``summed`` and needs no jax

    jax.monitoring.register_event_duration_secs_listener(_record)


def pytest_sessionfinish(session) -> None:
    directory = os.environ.get(DIRECTORY)
    if directory:
        worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
        (Path(directory) / f"{worker}.json").write_text(
            json.dumps({"seconds": _seconds, "counts": _counts,
                        "session": time.perf_counter() - _STARTED}))


def summed(directory: Path) -> tuple[dict[str, tuple[float, int]], float]:
    """Each kind of JAX time summed over the processes' files in ``directory``, {kind: (seconds,
    events)}, each kind's events over ``LARGE_SECONDS`` again on their own, and the seconds the
    processes that ran tests spent in their sessions (the workers', or the main process's where
    there were none)."""
    seconds, counts, sessions = collections.Counter(), collections.Counter(), {}
    for path in sorted(directory.glob("*.json")):
        sums = json.loads(path.read_text())
        seconds.update(sums["seconds"])
        counts.update(sums["counts"])
        sessions[path.stem] = sums["session"]
    testing = [s for worker, s in sessions.items() if worker != "main"] or list(sessions.values())
    kinds = [name for kind in EVENTS.values() for name in (kind, large(kind))]
    return ({kind: (seconds[kind], counts[kind]) for kind in kinds if kind in counts},
            sum(testing))
