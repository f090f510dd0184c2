"""The training driver: chunks of compiled updates, with logging, evaluation and checkpoints
between them, and resume from the last checkpoint.

Everything a run computes depends only on its config (the seed included), never on when it
was interrupted: the chunk boundaries, evaluation keys and checkpoint points are fixed by the
update count, so a resumed run writes the same ``metrics.jsonl`` as one never stopped.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path

import jax
import numpy as np

from zone.curriculum import Curriculum, CurriculumState, ZoneSettings
from zone.envs.maze.env import Maze
from zone.envs.maze.render import level_grid, save_gif, save_png, render_state
from zone.evaluate import episode_states, evaluate
from zone.envs.maze import prefabs
from zone.nets import make_student
from zone.run import config as config_lib
from zone.run.config import TrainConfig
from zone.run.files import (CHECKPOINT_NAME, CONFIG_NAME, METRICS_NAME, RUN_INFO_NAME,
                            CheckpointError, MetricsLog, load_checkpoint, run_info,
                            save_checkpoint, write_atomic)
from zone.teachers.dr import DomainRandomisation
from zone.teachers.paired import PAIREDTeacher
from zone import zpd
from zone.zpd import RejectConfig

# Config fields a resumed run may change without changing what it computes up to that point.
RESUMABLE_CHANGES = ("total_steps", "tensorboard")
EVAL_STREAM, GIF_STREAM = 1, 2
TIMING_FIELDS = ("sps", "time")


def build_curriculum(config: TrainConfig) -> Curriculum:
    """The curriculum a config describes: its world, teacher, students and ZONE techniques."""
    maze = config.maze
    env = Maze(max_steps=maze.max_steps, view_size=maze.view_size)
    paired = config.algo in ("paired", "grad-only")
    teacher = (PAIREDTeacher(maze.height, maze.width, config.paired) if paired
               else DomainRandomisation(maze.height, maze.width, config.dr))
    reject = config.reject
    settings = ZoneSettings(grad_norms=config.grad.log_norms, grad_weight=config.grad.weight)
    if config.uses_reject:
        criterion = reject.criterion if reject.criterion != "auto" else ("regret" if paired else "return")
        if criterion == "regret" and not paired:
            raise ValueError("--reject.criterion regret needs an antagonist (--algo paired or grad-only)")
        settings = dataclasses.replace(
            settings, criterion=_criterion(criterion, reject),
            train_when_all_rejected=reject.train_when_all_rejected,
            filter_antagonist=reject.filter_antagonist, filter_teacher=reject.filter_teacher)
    if config.uses_grad:
        mode = "grad_only" if config.algo == "grad-only" else config.grad.mode
        settings = dataclasses.replace(settings, grad_mode=mode)
    return Curriculum(env, teacher, make_student(config.student), config.ppo, config.num_levels,
                      antagonist=paired, zone=settings, clip_regret=config.paired.clip_regret)


def _criterion(name: str, reject: RejectConfig):
    if name == "regret":
        return lambda scores: zpd.positive_regret(scores.regret)
    low, high = reject.return_min, reject.return_max
    return lambda scores: zpd.return_in_range(scores.protagonist.mean_return, low, high)


def _every_chunks(updates: int, chunk: int) -> int:
    return max(1, math.ceil(updates / chunk))


class Trainer:
    """Runs (or resumes) one training run in ``run_dir``."""

    def __init__(self, config: TrainConfig, run_dir: Path, resume: bool = False,
                 progress: bool = True):
        self.config, self.run_dir, self.progress = config, Path(run_dir), progress
        self.curriculum = build_curriculum(config)
        self.num_updates = math.ceil(config.total_steps / self.curriculum.steps_per_update)
        self.chunk = min(config.updates_per_chunk, self.num_updates)
        self.log = MetricsLog(self.run_dir / METRICS_NAME)
        self._compiled: dict[int, object] = {}
        self.state, self.start_update = self._initial_state(resume)

    # -- set-up -------------------------------------------------------------------------------

    def _initial_state(self, resume: bool) -> tuple[CurriculumState, int]:
        run_dir, checkpoint = self.run_dir, self.run_dir / CHECKPOINT_NAME
        # Compiled, the initialisation holds no eager intermediates (PAIRED's teacher has 22M
        # weights: eager initialisation raised the run's peak memory by 0.4 GB).
        fresh = jax.jit(self.curriculum.init)(jax.random.PRNGKey(self.config.seed))
        config_dict = config_lib.to_dict(self.config)
        if resume and checkpoint.exists():
            state, update = load_checkpoint(checkpoint, fresh, config_dict, RESUMABLE_CHANGES)
            self.log.truncate_after(update)
            config_lib.save(self.config, run_dir / CONFIG_NAME)
            return state, update
        if not resume and (checkpoint.exists() or self.log.path.exists()):
            raise CheckpointError(f"{run_dir} already holds a run: pass --resume to continue it, "
                                  f"or choose another --run-dir")
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "images").mkdir(exist_ok=True)
        self.log.truncate_after(0)
        config_lib.save(self.config, run_dir / CONFIG_NAME)
        write_atomic(run_dir / RUN_INFO_NAME,
                     json.dumps(run_info(self.config.variant), indent=2).encode())
        return fresh, 0

    # -- the loop -----------------------------------------------------------------------------

    def run(self) -> dict:
        """Trains to ``total_steps``; returns the last held-out evaluation."""
        config, steps_per_update = self.config, self.curriculum.steps_per_update
        eval_chunks = _every_chunks(config.eval.every, self.chunk)
        checkpoint_chunks = _every_chunks(config.checkpoint_every, self.chunk)
        image_chunks = _every_chunks(config.images_every, self.chunk)
        writer = self._tensorboard()
        last_eval: dict = {}
        update = self.start_update
        with _Progress(self.progress, self.num_updates * steps_per_update,
                       update * steps_per_update) as bar:
            while update < self.num_updates:
                length = min(self.chunk, self.num_updates - update)
                chunk_fn = self._compile(length)
                started = time.perf_counter()
                self.state, metrics, levels = chunk_fn(self.state)
                metrics = jax.device_get(metrics)
                elapsed = time.perf_counter() - started
                sps = length * steps_per_update / elapsed
                rows = [{"update": update + i + 1, "env_steps": (update + i + 1) * steps_per_update,
                         "sps": sps, "time": elapsed / length,
                         **{k: float(v[i]) for k, v in metrics.items()}} for i in range(length)]
                update += length
                chunk_index = update // self.chunk
                final = update >= self.num_updates
                if final or chunk_index % eval_chunks == 0:
                    last_eval = self.evaluate(update)
                    rows[-1].update(last_eval)
                if final or chunk_index % image_chunks == 0:
                    save_png(level_grid(jax.device_get(levels)),
                             self.run_dir / "images" / f"levels_{update:07d}.png")
                self.log.append(rows)
                if writer is not None:
                    for row in rows:
                        for k, v in row.items():
                            if k != "update" and v is not None and np.isfinite(v):
                                writer.add_scalar(k, v, row["env_steps"])
                    writer.flush()
                if final or chunk_index % checkpoint_chunks == 0:
                    save_checkpoint(self.run_dir / CHECKPOINT_NAME, self.state, update,
                                    config_lib.to_dict(config))
                bar.advance(length * steps_per_update, sps)
        if writer is not None:
            writer.close()
        return last_eval

    def _compile(self, length: int):
        """The compiled chunk of ``length`` updates (compiled once, so ``sps`` excludes it)."""
        if length not in self._compiled:
            self._compiled[length] = jax.jit(self.curriculum.run, static_argnums=1).lower(
                self.state, length).compile()
        return self._compiled[length]

    def evaluate(self, update: int) -> dict:
        key = jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(self.config.seed),
                                                    EVAL_STREAM), update)
        return evaluate(key, self.state.protagonist.params, self.state.protagonist.apply_fn,
                        self.config.student.lstm_size, self.config.maze.view_size,
                        self.config.eval.mazes, self.config.eval.episodes, self.config.eval.greedy)

    def _tensorboard(self):
        if not self.config.tensorboard:
            return None
        from tensorboardX import SummaryWriter
        return SummaryWriter(str(self.run_dir / "tb"),
                             purge_step=self.start_update * self.curriculum.steps_per_update or None)

    def save_gifs(self) -> list[Path]:
        """A GIF of the current student playing one episode on each evaluation maze."""
        paths = []
        base = jax.random.fold_in(jax.random.PRNGKey(self.config.seed), GIF_STREAM)
        for i, name in enumerate(self.config.eval.mazes):
            family = prefabs.get(name)
            level_key, play_key = jax.random.split(jax.random.fold_in(base, i))
            level = jax.jit(family.sample)(level_key)
            states = episode_states(play_key, self.state.protagonist.params, self.state.protagonist.apply_fn,
                                    self.config.student.lstm_size, level, family.max_steps,
                                    self.config.maze.view_size, self.config.eval.greedy)
            frames = [render_state(jax.device_get(s)) for s in states]
            paths.append(save_gif(frames, self.run_dir / "images" / f"final_{name}.gif"))
        return paths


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
