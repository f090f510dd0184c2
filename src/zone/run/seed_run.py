"""One seed's run folder: its config, ``metrics.jsonl`` (and a goal domain's ``goals.jsonl``),
its checkpoints, and its tensorboard and W&B loggers. A several-seed run keeps one per seed in
``seed_<n>/``, each laid out exactly as a single-seed run's folder (``docs/architecture.md``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from zone.run import config as config_lib
from zone.run.config import TrainConfig
from zone.run.files import (CONFIG_NAME, GOALS_NAME, METRICS_NAME, RUN_INFO_NAME, CheckpointError,
                            MetricsLog, checkpoint_candidates, file_error, finite_only,
                            load_latest_checkpoint, remove_stale_temporaries, run_info,
                            write_atomic)

# Config fields a resumed run may change without changing what it computes up to that point.
RESUMABLE_CHANGES = ("total_steps", "rounds", "tensorboard", "wandb", "wandb_project")


def seed_dir(run_dir: Path, seed: int) -> Path:
    """Where seed ``seed`` of a several-seed run lives."""
    return Path(run_dir) / f"seed_{seed}"


class SeedRun:
    """One seed's share of a run: its config, directory, metrics log and tensorboard writer.
    Its directory is laid out exactly as a single-seed run's."""

    def __init__(self, config: TrainConfig, run_dir: Path):
        self.config, self.run_dir = config, Path(run_dir)
        self.log = MetricsLog(self.run_dir / METRICS_NAME)
        # A goal domain's proposed goals, every round (the pictures and the report draw them).
        self.goals = MetricsLog(self.run_dir / GOALS_NAME)
        self.writer = None
        self.wandb = None

    def start(self, fresh, resume: bool) -> tuple[object, int]:
        """The state to continue from (a checkpoint's, or ``fresh``) and its update count."""
        run_dir = self.run_dir
        config_dict = config_lib.to_dict(self.config)
        remove_stale_temporaries(run_dir)   # a killed writer's half-written files
        loaded = (load_latest_checkpoint(run_dir, fresh, config_dict, RESUMABLE_CHANGES,
                                         upgrade=config_lib.with_defaults) if resume else None)
        if loaded is not None:
            state, update = loaded
            (run_dir / "images").mkdir(exist_ok=True)   # a folder copied without its pictures
            self.log.truncate_after(update)
            self.goals.truncate_after(update)
            config_lib.save(self.config, run_dir / CONFIG_NAME)
            return state, update
        if not resume and (checkpoint_candidates(run_dir) or self.log.path.exists()):
            raise CheckpointError(f"{run_dir} already holds a run: pass --resume to continue it, "
                                  f"or choose another --run-dir")
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "images").mkdir(exist_ok=True)
        self.log.truncate_after(0)
        self.goals.truncate_after(0)
        config_lib.save(self.config, run_dir / CONFIG_NAME)
        write_atomic(run_dir / RUN_INFO_NAME,
                     json.dumps(run_info(self.config.variant), indent=2).encode())
        return fresh, 0

    def open_loggers(self, start_step: int) -> None:
        """tensorboard (``tb/``) and, with ``--wandb``, a W&B run that a resumed run continues."""
        if self.config.tensorboard:
            from tensorboardX import SummaryWriter
            self.writer = SummaryWriter(str(self.run_dir / "tb"), purge_step=start_step or None)
        if self.config.wandb:
            import hashlib

            import wandb

            run_id = hashlib.sha256(str(self.run_dir.resolve()).encode()).hexdigest()[:16]
            self.wandb = wandb.init(
                project=self.config.wandb_project, id=run_id, resume="allow", dir=str(self.run_dir),
                name=f"{self.config.variant}-seed{self.config.seed}", group=self.config.variant,
                config=config_lib.to_dict(self.config), reinit="create_new")

    def write(self, rows: list[dict]) -> None:
        self.log.append(rows)
        if self.writer is not None:
            try:
                for row in rows:
                    for k, v in row.items():
                        if k != "update" and v is not None and np.isfinite(v):
                            self.writer.add_scalar(k, v, row["env_steps"])
                self.writer.flush()
            except OSError as err:
                self.writer = None  # closing it would write again
                raise file_error(err, self.run_dir / "tb") from None
        if self.wandb is not None:
            for row in rows:
                self.wandb.log(finite_only(row), step=row["update"])

    def close(self) -> None:
        """Closes the loggers (idempotent); a failed last write of tensorboard's raises
        RunFileError naming ``tb/``."""
        writer, wandb_run, self.writer, self.wandb = self.writer, self.wandb, None, None
        try:
            if writer is not None:
                writer.close()
        except OSError as err:
            raise file_error(err, self.run_dir / "tb") from None
        finally:
            if wandb_run is not None:
                wandb_run.finish()
