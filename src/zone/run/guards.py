"""What stops a run cleanly instead of losing it: a stop at the first non-finite number of the
training state (checked inside the compiled chunk, one reduction per array), and SIGINT or SIGTERM
answered at the end of the current chunk with a checkpoint."""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np


class NonFiniteError(ValueError):
    """A chunk left a NaN or an infinity in the training state; the message names where."""


class RunInterrupted(Exception):
    """The run stopped at a chunk's end on SIGINT or SIGTERM, with a checkpoint written."""

    def __init__(self, signal_name: str, signal_number: int, update: int, num_updates: int,
                 run_dir: Path):
        super().__init__(f"stopped by {signal_name} after update {update} of {num_updates}, "
                         f"with a checkpoint in {run_dir}")
        self.signal_number, self.update = signal_number, update


def _is_float(x) -> bool:
    return jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating)


def finite_leaves(state) -> jax.Array:
    """Whether each floating-point array of ``state`` is finite, (n_float_leaves,) bool: one
    reduction per array inside the compiled chunk, read back with the metrics."""
    leaves = [x for x in jax.tree_util.tree_leaves(state) if _is_float(x)]
    return jnp.stack([jnp.isfinite(x).all() for x in leaves])


def float_leaf_paths(state) -> list[str]:
    """The names of the floating-point arrays of ``state``, in ``finite_leaves``' order
    (``protagonist.params['params']['lstm']...``)."""
    flat = jax.tree_util.tree_flatten_with_path(state)[0]
    return [jax.tree_util.keystr(path).lstrip(".") for path, x in flat if _is_float(x)]


def nonfinite_error(finite: np.ndarray, metrics: dict, paths: list[str], update: int,
                    length: int, seeds: list[int] | None, run_dir: Path) -> NonFiniteError:
    """The error that stops a run at a chunk whose state is not finite, naming the update(s),
    the seed (``seeds``: a several-seed run's, ``finite`` then (seeds, leaves)), the first
    non-finite quantity of the state (``paths``, ``float_leaf_paths``' names) and the infinite
    losses and gradient norms."""
    seed_index, leaf = ((np.argwhere(~finite)[0]) if seeds is not None
                        else (None, int(np.argmin(finite))))
    where = f"update {update + 1}" if length == 1 else f"updates {update + 1}-{update + length}"
    seed = "" if seed_index is None else f" (seed {seeds[seed_index]})"
    bad = [k for k, v in metrics.items()
           if ("loss" in k or "grad_norm" in k) and np.isinf(np.asarray(v)).any()]
    extra = f"; infinite metrics: {', '.join(bad[:3])}" if bad else ""
    return NonFiniteError(f"{where}{seed}: {paths[leaf]} is not finite{extra}. The run stopped "
                          f"with its last good checkpoint in {run_dir} (--allow-nonfinite "
                          f"trains on)")


class StopOnSignal:
    """While enabled (and on the main thread, the only one Python delivers signals to), SIGINT
    and SIGTERM ask the training loop to stop at the end of the current chunk, after writing a
    checkpoint. The first signal is answered with a message and restores the default handlers,
    so a second one stops the process at once."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, enabled: bool):
        self.enabled = enabled and threading.current_thread() is threading.main_thread()
        self.signal_name: str | None = None
        self.signal_number = 0
        self._previous: dict = {}

    def _handle(self, number, frame) -> None:
        self.signal_name, self.signal_number = signal.Signals(number).name, number
        for sig in self.SIGNALS:
            signal.signal(sig, signal.SIG_DFL)
        print(f"\nzone: {self.signal_name}: finishing this chunk and writing a checkpoint "
              f"(a second signal stops at once)", file=sys.stderr, flush=True)

    def __enter__(self) -> "StopOnSignal":
        if self.enabled:
            self._previous = {sig: signal.signal(sig, self._handle) for sig in self.SIGNALS}
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
