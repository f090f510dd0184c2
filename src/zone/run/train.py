"""The training driver: chunks of compiled updates, with logging, evaluation and checkpoints
between them, and resume from the last checkpoint.

Everything a run computes depends only on its config (the seed included), never on when it
was interrupted: the chunk boundaries, evaluation keys and checkpoint points are fixed by the
update count, so a resumed run writes the same ``metrics.jsonl`` as one never stopped.

What keeps a run from being lost: one writer per run directory (``zone.run.lock``); the last two
checkpoints, the older one used when the latest is damaged; the metrics cut back to the
checkpoint on resume; a stop at the first non-finite parameter, keeping the last good checkpoint;
SIGINT or SIGTERM answered by a checkpoint at the end of the current chunk.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from zone.run import config as config_lib
from zone.run.config import TrainConfig
from zone.run.files import (CHECKPOINT_NAME, CONFIG_NAME, CheckpointError, save_checkpoint,
                            write_atomic)
from zone.run.guards import (NonFiniteError, RunInterrupted, StopOnSignal, finite_leaves,
                             float_leaf_paths, nonfinite_error)
from zone.run.lock import FolderLock
from zone.run.loops import (EVAL_STREAM, build_curriculum, kind, schedule_lengths, updates_for,
                            with_schedule_lengths)
from zone.run.seed_run import RESUMABLE_CHANGES, SeedRun, seed_dir

TIMING_FIELDS = ("sps", "time")

# Names a user may import from here: the factory's and the guards' (their homes are
# ``zone.run.loops`` and ``zone.run.guards``), the seed folders'.
__all__ = ["Trainer", "build_curriculum", "updates_for", "seed_dir", "NonFiniteError",
           "RunInterrupted", "RESUMABLE_CHANGES", "TIMING_FIELDS", "finite_leaves",
           "forget_programs"]


# The loops this process has built, by config, each with its compiled programs, so that Trainers
# of one config (a sweep's seeds run one after another, a run and its resume, a test's reference
# run and the runs it checks) trace and compile them once. A loop is built from its config with the
# seed set to 0 (the seed draws only the initial state, never a program) and the fields a resumed
# run may change at their defaults (RESUMABLE_CHANGES: the run's length and its loggers), so a
# run resumed to go further reuses its programs. The run's length is read first where a loop
# needs it (a linear learning-rate schedule annealed over the run's updates). The last
# KEPT_LOOPS configs used are kept.
_LOOPS: dict[str, tuple[object, dict]] = {}
KEPT_LOOPS = 4
_DEFAULTS = TrainConfig()


def _shared_loop(config: TrainConfig) -> tuple[object, dict]:
    """``config``'s loop and the dict of its compiled programs, built once per process."""
    program_config = dataclasses.replace(with_schedule_lengths(config), seed=0, **{
        name: getattr(_DEFAULTS, name) for name in RESUMABLE_CHANGES})
    key = json.dumps(config_lib.to_dict(program_config), sort_keys=True, default=str)
    entry = _LOOPS.pop(key, None) or (build_curriculum(program_config), {})
    _LOOPS[key] = entry
    for old in list(_LOOPS)[:-KEPT_LOOPS]:
        del _LOOPS[old]
    return entry


def forget_programs() -> None:
    """Lets go of the loops and compiled programs this process keeps for its next Trainers."""
    _LOOPS.clear()


def _every_chunks(updates: int, chunk: int) -> int:
    return max(1, math.ceil(updates / chunk))



class Trainer:
    """Runs (or resumes) a training run in ``run_dir``.

    With ``seeds`` the seeds train together in one compiled program (``vmap`` over a leading
    seed axis of the whole state), each in its own ``run_dir/seed_<n>`` laid out as a
    single-seed run; ``config.seed`` is then replaced by each seed. Nothing in an update mixes
    seeds: a seed's numbers are bitwise the same whichever seeds share its program. They are not
    bitwise those of the seed trained alone (the batched program rounds differently, and
    training amplifies it: ``benchmarks/seeds_alongside.py``).
    """

    def __init__(self, config: TrainConfig, run_dir: Path, resume: bool = False,
                 progress: bool = True, seeds: tuple[int, ...] | None = None,
                 allow_nonfinite: bool = False, handle_signals: bool = False):
        self.config, self.run_dir, self.progress = config, Path(run_dir), progress
        self.allow_nonfinite, self.handle_signals = allow_nonfinite, handle_signals
        self.batched = seeds is not None
        if self.batched:
            if not seeds or len(set(seeds)) != len(seeds):
                raise ValueError(f"--seeds needs distinct seeds, got {list(seeds)}")
            self.runs = [SeedRun(dataclasses.replace(config, seed=s), seed_dir(run_dir, s))
                         for s in seeds]
        else:
            self.runs = [SeedRun(config, run_dir)]
        self.kind = kind(config)
        self.curriculum, self._compiled = _shared_loop(config)
        self.num_updates = updates_for(config, self.curriculum)
        self.chunk = min(config.updates_per_chunk, self.num_updates)
        self._locks = [FolderLock(run.run_dir, "zone train") for run in self.runs]
        try:
            for lock in self._locks:
                lock.acquire()
            self.state, self.start_update = self._initial_state(resume)
        except BaseException:
            self._close_after_failure()
            raise
        self._state_paths = float_leaf_paths(self.state)

    def close(self) -> None:
        """Closes the loggers and lets the run directories go (``run`` does at its end);
        idempotent. The directories are let go even where a logger fails to close."""
        try:
            for run in self.runs:
                run.close()
        finally:
            for lock in self._locks:
                lock.release()

    def _close_after_failure(self) -> None:
        """``close`` while an error is on its way up. That error is the one to report: on a full
        disk closing the loggers fails too (tensorboard's last flush, naming no file), and its
        error would take the first one's place."""
        with contextlib.suppress(Exception):
            self.close()

    @property
    def seeds(self) -> list[int]:
        return [run.config.seed for run in self.runs]

    def seed_state(self, i: int):
        """The state of the i-th seed."""
        return jax.tree_util.tree_map(lambda x: x[i], self.state) if self.batched else self.state

    # -- set-up -------------------------------------------------------------------------------

    def _initial_state(self, resume: bool) -> tuple[object, int]:
        # Eager, not jitted: a jitted initialisation holds the orthogonal kernels' host QR
        # callbacks, which JAX never writes to its persistent cache, so every run compiled it
        # anew (16 s for the tiny PAIRED of the tests on a busy 2-core machine); eager, each
        # operation's small program is cached. Its numbers are bit-for-bit the jitted ones, and
        # its peak memory is lower (the paper's PAIRED: 1.55 GB against 1.90 GB).
        if resume:
            self._say_if_the_schedule_moved()
        init = self.curriculum.init
        started = [run.start(init(jax.random.PRNGKey(run.config.seed)), resume) for run in self.runs]
        updates = {update for _, update in started}
        if len(updates) > 1:
            at = ", ".join(f"seed {run.config.seed} at update {u}"
                           for run, (_, u) in zip(self.runs, started))
            raise CheckpointError(f"{self.run_dir}: the seeds' checkpoints disagree ({at}); resume "
                                  f"each seed_<n> directory on its own")
        if not self.batched:
            return started[0][0], started[0][1]
        return (jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *(s for s, _ in started)),
                updates.pop())

    def _say_if_the_schedule_moved(self) -> None:
        """One line where a run resumed at another length has a learning rate annealed over the
        run's length: its updates from here follow the new length's schedule, those before it
        the old one's, so it matches no uninterrupted run of either length. Read before the
        seeds' ``start`` writes the new config over the saved one."""
        try:
            before = schedule_lengths(config_lib.load(self.runs[0].run_dir / CONFIG_NAME))
        except ValueError:   # a folder copied without its config: nothing to compare
            return
        now = schedule_lengths(self.config)
        if before != now:
            print(f"zone: warning: {self.run_dir}: the learning rate now anneals over {max(now)} "
                  f"updates, where this run's first updates annealed over {max(before)}: it will "
                  f"match no uninterrupted run (--ppo.anneal-updates keeps one schedule)",
                  file=sys.stderr)

    # -- the loop -----------------------------------------------------------------------------

    def run(self) -> dict:
        """Trains to ``total_steps``; returns the last held-out evaluation (of the first seed)."""
        try:
            for lock in self._locks:
                lock.acquire()
            with StopOnSignal(self.handle_signals) as stop:
                result = self._train(stop)
        except BaseException:
            self._close_after_failure()
            raise
        self.close()
        return result

    def _train(self, stop: "StopOnSignal") -> dict:
        config, steps_per_update = self.config, self.curriculum.steps_per_update
        eval_chunks = _every_chunks(config.eval.every, self.chunk)
        checkpoint_chunks = _every_chunks(config.checkpoint_every, self.chunk)
        image_chunks = _every_chunks(config.images_every, self.chunk)
        for run in self.runs:
            run.open_loggers(self.start_update * steps_per_update)
        last_eval: list[dict] = [{} for _ in self.runs]
        update = self.start_update
        with _Progress(self.progress, self.num_updates * steps_per_update * len(self.runs),
                       update * steps_per_update * len(self.runs)) as bar:
            while update < self.num_updates:
                length = min(self.chunk, self.num_updates - update)
                refresh_metrics, refresh_seconds = self._refresh(update)
                chunk_fn = self._compile(length)
                steps_before = self._steps_so_far()
                # A refresh's scoring is the teacher's compute: it counts in the chunk's time.
                started = time.perf_counter() - refresh_seconds
                state, metrics, levels, finite = chunk_fn(self.state)
                metrics, levels, finite = jax.device_get((metrics, levels, finite))
                elapsed = time.perf_counter() - started
                if not self.allow_nonfinite and not finite.all():
                    # The chunk's rows and state are dropped: the files end at the last good chunk.
                    raise nonfinite_error(finite, metrics, self._state_paths, update, length,
                                          self.seeds if self.batched else None, self.run_dir)
                self.state = state
                # A domain's rounds report the steps they took; the others take a fixed number.
                counted = metrics.pop("env_steps", None)
                chunk_steps = (length * steps_per_update * len(self.runs) if counted is None
                               else float(np.sum(counted[..., -1] - steps_before)))
                sps = chunk_steps / elapsed
                first = update
                update += length
                chunk_index = update // self.chunk
                final = update >= self.num_updates
                checkpoint_now = final or chunk_index % checkpoint_chunks == 0
                for i, run in enumerate(self.runs):
                    seed_metrics = ({k: v[i] for k, v in metrics.items()} if self.batched
                                    else metrics)
                    steps = ([(first + j + 1) * steps_per_update for j in range(length)]
                             if counted is None else
                             [int(v) for v in (counted[i] if self.batched else counted)])
                    rows = [{"update": first + j + 1, "env_steps": steps[j],
                             "sps": sps, "time": elapsed / length,
                             **{k: float(v[j]) for k, v in seed_metrics.items()}}
                            for j in range(length)]
                    rows[0].update({k: float(v[i] if self.batched else v)
                                    for k, v in refresh_metrics.items()})
                    if final or chunk_index % eval_chunks == 0:
                        last_eval[i] = self.evaluate(update, i)
                        rows[-1].update(last_eval[i])
                    seed_levels = (jax.tree_util.tree_map(lambda x: x[i], levels)
                                   if self.batched else levels)
                    if self.kind.task_rows is not None:
                        run.goals.append(self.kind.task_rows(seed_levels, first))
                    if final or chunk_index % image_chunks == 0:
                        self.kind.draw_tasks(run, seed_levels, update)
                    run.write(rows)
                    if checkpoint_now or stop.signal_name:
                        save_checkpoint(run.run_dir / CHECKPOINT_NAME, self.seed_state(i), update,
                                        config_lib.to_dict(run.config))
                bar.advance(length * steps_per_update * len(self.runs), sps)
                if stop.signal_name and not final:
                    self.start_update = update
                    raise RunInterrupted(stop.signal_name, stop.signal_number, update,
                                         self.num_updates, self.run_dir)
        self.start_update = update
        return last_eval[0]

    @property
    def steps_taken(self) -> int:
        """The (first seed's) protagonist steps the run has taken so far: counted where the
        rounds end early (the goal domains), the full updates' steps elsewhere."""
        counted = self._steps_so_far()
        if counted is None:
            return self.start_update * self.curriculum.steps_per_update
        return int(np.ravel(counted)[0])

    def _steps_so_far(self):
        """The protagonists' steps so far where the curriculum counts them (a goal domain's
        rounds), per seed; None elsewhere."""
        steps = getattr(self.state, "steps_played", None)
        return None if steps is None else np.asarray(steps)

    def _refresh(self, update: int) -> tuple[dict, float]:
        """A teacher's own scoring of candidate tasks before ``update``, every ``refresh_every``
        updates (SFL's learnability set; ``Curriculum.refresh``). The state saved after a chunk
        holds the last refresh, so a run resumed at a refresh's update runs it again from the
        same key. Returns its metrics (none when it is not due) and its seconds, compilation
        excluded."""
        every = getattr(self.curriculum, "refresh_every", None)
        if not every or update % every:
            return {}, 0.0
        curriculum, batched = self.curriculum, self.batched
        refresh = self._program("refresh", lambda: (
            jax.vmap(curriculum.refresh) if batched else curriculum.refresh))
        started = time.perf_counter()
        self.state, metrics = refresh(self.state)
        metrics = jax.device_get(metrics)
        return metrics, time.perf_counter() - started

    def _compile(self, length: int):
        """The compiled chunk of ``length`` updates (compiled once, so ``sps`` excludes it),
        returning (state, metrics, tasks, whether each float array of the state is finite)."""
        curriculum, batched = self.curriculum, self.batched

        def build():
            def chunk(state):
                state, metrics, tasks = curriculum.run(state, num_updates=length)
                return state, metrics, tasks, finite_leaves(state)
            return jax.vmap(chunk) if batched else chunk

        return self._program(("chunk", length), build)

    def _program(self, name, build):
        """``build()`` compiled for the state, kept with the loop for its other Trainers."""
        # Keyed by the loop itself too (a test may wrap the trainer's loop after construction);
        # the entry holds that loop, so its id is not reused while the entry lives.
        key = (id(self.curriculum), len(self.runs) if self.batched else None, name)
        if key not in self._compiled:
            self._compiled[key] = (self.curriculum,
                                   jax.jit(build()).lower(self.state).compile())
        return self._compiled[key][1]

    def evaluate(self, update: int, i: int = 0) -> dict:
        """Held-out evaluation of the i-th seed's protagonist (the loop kind's: solve rates on
        the held-out mazes, a goal world's coverage of its grid of goals, a goal domain's test
        cases). A goal world's per-goal success is also saved as
        ``images/coverage_<update>.json`` for the report's heat map."""
        run = self.runs[i]
        key = jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(run.config.seed),
                                                    EVAL_STREAM), update)
        held_out = self.kind.evaluate(key, run.config, self.curriculum,
                                      self.seed_state(i).protagonist)
        if held_out.record is not None:
            write_atomic(run.run_dir / "images" / f"coverage_{update:07d}.json",
                         json.dumps({"update": update, **held_out.record}).encode())
        return held_out.metrics

    def save_gifs(self) -> list[Path]:
        """The final student at work, for each seed (``zone.run.pictures``: a GIF per evaluation
        maze, a goal world's paths towards a few goals of its coverage grid)."""
        return [path for i, run in enumerate(self.runs)
                for path in self.kind.final_pictures(run, self.curriculum,
                                                     self.seed_state(i).protagonist)]


class _Progress:
    """A rich progress bar over student steps with SPS and ETA (silent when disabled)."""

    def __init__(self, enabled: bool, total: int, completed: int):
        self.enabled, self.total, self.completed = enabled, total, completed

    def __enter__(self):
        if self.enabled:
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                                       TimeElapsedColumn, TimeRemainingColumn)
            self.bar = Progress(TextColumn("steps"), BarColumn(), MofNCompleteColumn(),
                                TextColumn("{task.fields[sps]:>8} sps"), TimeElapsedColumn(),
                                TextColumn("eta"), TimeRemainingColumn())
            self.bar.__enter__()
            self.task = self.bar.add_task("train", total=self.total, completed=self.completed, sps="-")
        return self

    def advance(self, steps: int, sps: float):
        if self.enabled:
            self.bar.update(self.task, advance=steps, sps=f"{sps:,.0f}")

    def __exit__(self, *exc):
        if self.enabled:
            self.bar.__exit__(*exc)
