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

import dataclasses
import json
import math
import signal
import sys
import threading
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from zone.curricula.on_policy import Curriculum, CurriculumState, ZoneSettings
from zone.envs.maze.env import Maze
from zone.envs.maze.render import gif_bytes, level_grid, png_bytes, render_state
from zone.evaluate import domain_evaluation, episode_states, evaluate, goal_success_rates
from zone.envs.maze import prefabs
from zone.nets.maze import make_student
from zone.run import config as config_lib
from zone.run.config import TrainConfig
from zone.run.files import (CHECKPOINT_NAME, CONFIG_NAME, GOALS_NAME, METRICS_NAME, RUN_INFO_NAME,
                            CheckpointError, MetricsLog, checkpoint_candidates, file_error,
                            finite_only, load_latest_checkpoint, remove_stale_temporaries,
                            run_info, save_checkpoint, write_atomic)
from zone.run.lock import FolderLock
from zone.teachers.registry import entry as teacher_entry
from zone import zpd
from zone.zpd import RejectConfig

# Config fields a resumed run may change without changing what it computes up to that point.
RESUMABLE_CHANGES = ("total_steps", "rounds", "tensorboard", "wandb", "wandb_project")
EVAL_STREAM, GIF_STREAM = 1, 2
TRAJECTORY_GOALS = 6   # goals of the coverage grid whose final paths a goal run draws
TIMING_FIELDS = ("sps", "time")


def build_curriculum(config: TrainConfig):
    """The curriculum a config describes: its world, teacher, students and ZONE techniques
    (of ``zone.curricula``: ``on_policy.Curriculum`` on the maze, ``goal_lists.GoalCurriculum``
    on a goal world, the ``off_policy_goals`` or ``goal_rounds`` loop on a goal domain)."""
    if config.loop == "goal_lists":
        return build_goal_curriculum(config)
    if config.loop in ("off_policy_goals", "goal_rounds"):
        return build_domain_curriculum(config)
    maze = config.maze
    env = Maze(max_steps=maze.max_steps, view_size=maze.view_size)
    teacher_info = teacher_entry(config.algo)
    teacher = teacher_info.build(config)
    reject = config.reject
    criterion = config.criterion
    settings = ZoneSettings(
        criterion=_criterion(criterion, reject) if criterion else None,
        reject=config.uses_reject, train_when_all_rejected=reject.train_when_all_rejected,
        filter_antagonist=reject.filter_antagonist, filter_teacher=reject.filter_teacher,
        grad_norms=config.logs_grad_norms, grad_weight=config.grad.weight,
        grad_signal=config.grad.signal)
    if config.uses_grad:
        mode = teacher_info.grad_mode or config.grad.mode
        settings = dataclasses.replace(settings, grad_mode=mode)
    return Curriculum(env, teacher, make_student(config.student), config.ppo, config.num_levels,
                      antagonist=teacher_info.antagonist, zone=settings,
                      clip_regret=config.paired.clip_regret,
                      new_level_per_episode=getattr(teacher, "new_level_per_episode", False))


def goal_world(config: TrainConfig, max_steps: int | None = None):
    """The world of a goal-world config (``zone.envs.goals.worlds``), with episodes of its
    horizon unless ``max_steps``."""
    from zone.envs.goals import worlds
    return worlds.make(config.world, max_steps, backend=config.goals.backend,
                       wall_contacts=config.goals.wall_contacts)


def student_baseline(config: TrainConfig, world):
    """TRPO's baseline for a goal world's student (``GoalsConfig.baseline``)."""
    obs_dim = world.observation_space.shape[0]
    if config.goals.baseline == "mlp":
        from zone.learners.mlp_baseline import GaussianMLPBaseline
        return GaussianMLPBaseline(obs_dim)
    from zone.learners.baselines import LinearBaseline
    return LinearBaseline(obs_dim)


def coverage_grid(key, config: TrainConfig, curriculum, params, episodes: int | None = None,
                  greedy: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """A goal run's coverage evaluation: (grid goals (N, 2), each one's success rate (N,)) over
    ``episodes`` (the config's by default) episodes of the evaluation's length; the mean of the
    rates is ``eval/coverage``."""
    world = goal_world(config, config.goals.eval_horizon)
    goals = world.coverage_goals()
    rates = goal_success_rates(key, params, curriculum.net.apply, curriculum.net.initial_carry,
                               world, goals, episodes or config.goals.eval_episodes, greedy)
    return np.asarray(goals), np.asarray(rates)


def build_goal_curriculum(config: TrainConfig):
    """Goal GAN's outer loop on a goal world, with a TRPO (or PPO) student."""
    from zone.curricula.goal_lists import GoalCurriculum, GoalLoopSettings
    from zone.learners.trpo import TRPOLearner
    from zone.nets.mlp import GaussianMLPPolicy
    from zone.learners.ppo import PPOLearner

    goals = config.goals
    world = goal_world(config, goals.horizon)
    uses_ppo = goals.learner == "ppo"
    net = GaussianMLPPolicy(world.action_space.shape[0], learn_std=goals.learn_std,
                            critic=uses_ppo)
    learner = (PPOLearner(net.apply, config.ppo) if uses_ppo
               else TRPOLearner(net.apply, config.trpo, student_baseline(config, world)))
    settings = GoalLoopSettings(
        student_iterations=goals.student_iterations, labels=goals.labels,
        label_episodes=goals.label_episodes, reject=config.uses_reject,
        score_episodes=goals.score_episodes,
        train_when_all_rejected=config.reject.train_when_all_rejected,
        only_feasible=goals.only_feasible, pretrain_states=goals.pretrain_states,
        on_policy_states=goals.on_policy_states,
        success_band=(config.reject.success_min, config.reject.success_max))
    num_envs = max(1, goals.batch_steps // world.max_steps)
    return GoalCurriculum(world, teacher_entry(config.algo).build(config), net, learner,
                          num_envs, settings)


def domain_world(config: TrainConfig):
    """The goal domain of a domain config (``zone.envs.domains.worlds``)."""
    from zone.envs.domains import worlds
    return worlds.make(config.world, config.domains.horizon, config.domains.backend)


def build_domain_curriculum(config: TrainConfig):
    """PAIRED (or GRAD-only) with SAC students on a goal domain
    (``zone.curricula.off_policy_goals``), or Goal GAN with a SAC student
    (``zone.curricula.goal_rounds``)."""
    from zone.curricula.off_policy_goals import DomainCurriculum, DomainLoopSettings
    from zone.learners.sac import SAC

    world = domain_world(config)
    sac = SAC(world.observation_space.shape[0], world.action_space.shape[0], config.sac)
    if config.loop == "goal_rounds":
        from zone.curricula.goal_rounds import DomainGANLoopSettings, DomainGoalGAN
        domains = config.domains
        settings = DomainGANLoopSettings(
            evaluations=domains.gan_evaluations, retrain_every=domains.gan_retrain_every,
            pretrain_states=domains.gan_pretrain_states, reject=config.uses_reject,
            train_when_all_rejected=config.reject.train_when_all_rejected,
            success_band=(config.reject.success_min, config.reject.success_max))
        return DomainGoalGAN(world, teacher_entry(config.algo).build(config), sac, settings)
    teacher_info = teacher_entry(config.algo)
    grad_mode = None
    if config.uses_grad:
        grad_mode = teacher_info.grad_mode or config.grad.mode
    settings = DomainLoopSettings(
        num_goals=config.num_levels, reject=config.uses_reject,
        difficulty=config.domains.difficulty, utility=config.domains.utility,
        grad_mode=grad_mode, grad_weight=config.grad.weight, grad_norms=config.logs_grad_norms,
        filter_teacher=config.reject.filter_teacher,
        train_when_all_rejected=config.reject.train_when_all_rejected)
    return DomainCurriculum(world, teacher_info.build(config), sac, settings)


def _criterion(name: str, reject: RejectConfig):
    """The difficulty criterion ``name`` as a function of the task scores."""
    if name == "regret":
        return lambda scores: zpd.positive_regret(scores.regret)
    if name == "success":
        low, high = reject.success_min, reject.success_max
        return lambda scores: zpd.in_range(scores.protagonist.solve_rate, low, high)
    low, high = reject.return_min, reject.return_max
    return lambda scores: zpd.in_range(scores.protagonist.mean_return, low, high)


def updates_for(config: TrainConfig) -> int:
    """The number of updates a run of ``config`` trains: ``rounds``, or total_steps rounded up
    to updates."""
    if config.rounds is not None:
        return config.rounds
    if config.is_domain_world:
        return math.ceil(config.total_steps / (config.num_levels * domain_world(config).max_steps))
    per_update = (build_goal_curriculum(config).steps_per_update if config.is_goal_world
                  else config.num_levels * config.ppo.num_steps)
    return math.ceil(config.total_steps / per_update)


def domain_goal_rows(snapshots, first: int) -> list[dict]:
    """One ``goals.jsonl`` row per round of a chunk of goal-domain rounds (``DomainSnapshot``
    with a leading axis over the chunk's rounds, the first of which follows update ``first``)."""
    goals, accept, regret = (np.asarray(x) for x in (snapshots.goals, snapshots.accept,
                                                    snapshots.regret))
    return [{"update": first + j + 1, "goals": goals[j].tolist(),
             "accept": accept[j].tolist(), "regret": regret[j].tolist()}
            for j in range(goals.shape[0])]


def _every_chunks(updates: int, chunk: int) -> int:
    return max(1, math.ceil(updates / chunk))


def seed_dir(run_dir: Path, seed: int) -> Path:
    """Where seed ``seed`` of a several-seed run lives."""
    return Path(run_dir) / f"seed_{seed}"


class _SeedRun:
    """One seed's share of a run: its config, directory, metrics log and tensorboard writer.
    Its directory is laid out exactly as a single-seed run's."""

    def __init__(self, config: TrainConfig, run_dir: Path):
        self.config, self.run_dir = config, Path(run_dir)
        self.log = MetricsLog(self.run_dir / METRICS_NAME)
        # A goal domain's proposed goals, every round (the pictures and the report draw them).
        self.goals = MetricsLog(self.run_dir / GOALS_NAME)
        self.writer = None
        self.wandb = None

    def start(self, fresh: CurriculumState, resume: bool) -> tuple[CurriculumState, int]:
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
        """Closes the loggers (idempotent)."""
        if self.writer is not None:
            self.writer.close()
        if self.wandb is not None:
            self.wandb.finish()
        self.writer = self.wandb = None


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
            self.runs = [_SeedRun(dataclasses.replace(config, seed=s), seed_dir(run_dir, s))
                         for s in seeds]
        else:
            self.runs = [_SeedRun(config, run_dir)]
        self.curriculum = build_curriculum(config)
        self.num_updates = updates_for(config)
        self.chunk = min(config.updates_per_chunk, self.num_updates)
        self._compiled: dict[int | str, object] = {}
        self._locks = [FolderLock(run.run_dir, "zone train") for run in self.runs]
        try:
            for lock in self._locks:
                lock.acquire()
            self.state, self.start_update = self._initial_state(resume)
        except BaseException:
            self.close()
            raise
        self._state_paths = _float_leaf_paths(self.state, self.batched)

    def close(self) -> None:
        """Closes the loggers and lets the run directories go (``run`` does at its end);
        idempotent."""
        for run in self.runs:
            run.close()
        for lock in self._locks:
            lock.release()

    @property
    def seeds(self) -> list[int]:
        return [run.config.seed for run in self.runs]

    def seed_state(self, i: int) -> CurriculumState:
        """The state of the i-th seed."""
        return jax.tree_util.tree_map(lambda x: x[i], self.state) if self.batched else self.state

    # -- set-up -------------------------------------------------------------------------------

    def _initial_state(self, resume: bool) -> tuple[CurriculumState, int]:
        # Eager, not jitted: a jitted initialisation holds the orthogonal kernels' host QR
        # callbacks, which JAX never writes to its persistent cache, so every run compiled it
        # anew (16 s for the tiny PAIRED of the tests on a busy 2-core machine); eager, each
        # operation's small program is cached. Its numbers are bit-for-bit the jitted ones, and
        # its peak memory is lower (the paper's PAIRED: 1.55 GB against 1.90 GB).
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
        # Stacked leaf by leaf under the first seed's structure: each eager initialisation
        # builds its own optimiser, whose functions (pytree metadata) then differ between seeds.
        leaves = [jax.tree_util.tree_leaves(state) for state, _ in started]
        stacked = [jnp.stack(xs) for xs in zip(*leaves)]
        return (jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(started[0][0]), stacked),
                updates.pop())

    # -- the loop -----------------------------------------------------------------------------

    def run(self) -> dict:
        """Trains to ``total_steps``; returns the last held-out evaluation (of the first seed)."""
        try:
            for lock in self._locks:
                lock.acquire()
            with _StopOnSignal(self.handle_signals) as stop:
                return self._train(stop)
        finally:
            self.close()

    def _train(self, stop: "_StopOnSignal") -> dict:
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
                    self._stop_nonfinite(finite, metrics, update, length)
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
                    if config.is_domain_world:
                        run.goals.append(domain_goal_rows(seed_levels, first))
                    if final or chunk_index % image_chunks == 0:
                        self._save_tasks(seed_levels, run, update)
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

    def _stop_nonfinite(self, finite: np.ndarray, metrics: dict, update: int, length: int):
        """Stops the run at a chunk whose state is not finite, naming the update(s), the first
        non-finite quantity of the state and the non-finite losses and gradient norms; the
        chunk's rows and state are dropped, so the run's files end at the last good chunk."""
        seed_index, leaf = ((np.argwhere(~finite)[0]) if self.batched
                            else (None, int(np.argmin(finite))))
        where = f"update {update + 1}" if length == 1 else f"updates {update + 1}-{update + length}"
        seed = "" if seed_index is None else f" (seed {self.seeds[seed_index]})"
        bad = [k for k, v in metrics.items()
               if ("loss" in k or "grad_norm" in k) and np.isinf(np.asarray(v)).any()]
        extra = f"; infinite metrics: {', '.join(bad[:3])}" if bad else ""
        raise NonFiniteError(f"{where}{seed}: {self._state_paths[leaf]} is not finite{extra}. "
                             f"The run stopped with its last good checkpoint in {self.run_dir} "
                             f"(--allow-nonfinite trains on)")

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
        if "refresh" not in self._compiled:
            refresh = jax.vmap(self.curriculum.refresh) if self.batched else self.curriculum.refresh
            self._compiled["refresh"] = jax.jit(refresh).lower(self.state).compile()
        started = time.perf_counter()
        self.state, metrics = self._compiled["refresh"](self.state)
        metrics = jax.device_get(metrics)
        return metrics, time.perf_counter() - started

    def _compile(self, length: int):
        """The compiled chunk of ``length`` updates (compiled once, so ``sps`` excludes it),
        returning (state, metrics, tasks, whether each float array of the state is finite)."""
        if length not in self._compiled:
            def chunk(state):
                state, metrics, tasks = self.curriculum.run(state, num_updates=length)
                return state, metrics, tasks, finite_leaves(state)
            if self.batched:
                chunk = jax.vmap(chunk)
            self._compiled[length] = jax.jit(chunk).lower(self.state).compile()
        return self._compiled[length]

    def evaluate(self, update: int, i: int = 0) -> dict:
        """Held-out evaluation of the i-th seed's protagonist: solve rates on the held-out mazes,
        or on a goal world the coverage of its grid of goals (each goal's success also saved as
        ``images/coverage_<update>.json`` for the report's heat map)."""
        config, protagonist = self.runs[i].config, self.seed_state(i).protagonist
        key = jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(config.seed),
                                                    EVAL_STREAM), update)
        if config.is_goal_world:
            return self._coverage(key, update, i)
        if config.is_domain_world:
            return domain_evaluation(key, protagonist.actor_params,
                                     self.curriculum.sac.evaluation_apply, self.curriculum.env,
                                     config.domains.eval_episodes, config.domains.eval_greedy)
        return evaluate(key, protagonist.params, protagonist.apply_fn,
                        self.curriculum.net.initial_carry, config.maze.view_size,
                        config.eval.mazes, config.eval.episodes, config.eval.greedy)

    def _save_tasks(self, tasks, run: _SeedRun, update: int) -> None:
        """A picture of an update's tasks: the maze levels, the goals coloured by label, or a
        goal domain's goals of the rounds since the last picture."""
        if run.config.is_domain_world:
            from zone.envs.domains import worlds
            from zone.envs.domains.render import domain_goals_png
            since = update - run.config.images_every
            rows = [row for row in run.goals.read() if row["update"] > since]
            goals = np.concatenate([np.asarray(row["goals"]) for row in rows])
            accept = np.concatenate([np.asarray(row["accept"]) for row in rows])
            write_atomic(run.run_dir / "images" / f"goals_{update:07d}.png",
                         domain_goals_png(worlds.scene(run.config.world), goals, accept,
                                          f"rounds {max(since, 0) + 1}-{update}"))
            return
        if not run.config.is_goal_world:
            write_atomic(run.run_dir / "images" / f"levels_{update:07d}.png",
                         png_bytes(level_grid(tasks)))
            return
        from zone.envs.goals import worlds
        from zone.envs.goals.render import goal_map_png
        write_atomic(run.run_dir / "images" / f"goals_{update:07d}.png",
                     goal_map_png(worlds.scene(run.config.world), tasks.goals, tasks.labels,
                                  tasks.valid, f"update {update}"))

    def _save_trajectories(self, i: int, run: _SeedRun) -> Path:
        import matplotlib.pyplot as plt

        from zone.envs.goals import worlds
        from zone.envs.goals import render as goal_figures

        config, student = run.config, self.seed_state(i).protagonist
        world = goal_world(config, config.goals.eval_horizon)
        grid = world.coverage_goals()
        picks = grid[np.linspace(0, len(grid) - 1, TRAJECTORY_GOALS).astype(int)]
        net, params = self.curriculum.net, self.curriculum.learner.params(student)
        base = jax.random.fold_in(jax.random.PRNGKey(config.seed), GIF_STREAM)
        paths = []
        for j, goal in enumerate(picks):
            states = episode_states(jax.random.fold_in(base, j), params, net.apply,
                                    net.initial_carry(1), world, jnp.asarray(goal, jnp.float32),
                                    config.eval.greedy)
            paths.append(np.stack([world.position(s) for s in states]))
        fig, ax = plt.subplots(figsize=(3.2, 3.2))
        goal_figures.draw_trajectories(ax, worlds.scene(config.world), paths, picks, world.eps)
        path = run.run_dir / "images" / "final_trajectories.png"
        write_atomic(path, goal_figures.figure_png(fig))
        return path

    def _coverage(self, key, update: int, i: int) -> dict:
        config, student = self.runs[i].config, self.seed_state(i).protagonist
        goals, rates = coverage_grid(key, config, self.curriculum,
                                     self.curriculum.learner.params(student))
        record = {"update": update, "goals": goals.tolist(), "success": rates.tolist()}
        write_atomic(self.runs[i].run_dir / "images" / f"coverage_{update:07d}.json",
                     json.dumps(record).encode())
        return {"eval/coverage": float(rates.mean())}

    def save_gifs(self) -> list[Path]:
        """A GIF of each seed's final student playing one episode on each evaluation maze (on a
        goal world, a picture of its paths towards a few goals of the coverage grid)."""
        if self.config.is_goal_world:
            return [self._save_trajectories(i, run) for i, run in enumerate(self.runs)]
        if self.config.is_domain_world:
            return []
        paths = []
        for i, run in enumerate(self.runs):
            config, protagonist = run.config, self.seed_state(i).protagonist
            base = jax.random.fold_in(jax.random.PRNGKey(config.seed), GIF_STREAM)
            for j, name in enumerate(config.eval.mazes):
                family = prefabs.get(name)
                level_key, play_key = jax.random.split(jax.random.fold_in(base, j))
                level = jax.jit(family.sample)(level_key)
                world = Maze(max_steps=family.max_steps, view_size=config.maze.view_size)
                states = episode_states(play_key, protagonist.params, protagonist.apply_fn,
                                        self.curriculum.net.initial_carry(1), world, level,
                                        config.eval.greedy)
                frames = [render_state(jax.device_get(s)) for s in states]
                path = run.run_dir / "images" / f"final_{name}.gif"
                write_atomic(path, gif_bytes(frames))
                paths.append(path)
        return paths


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


def _float_leaf_paths(state, batched: bool) -> list[str]:
    """The names of the floating-point arrays of ``state``, in ``finite_leaves``' order
    (``protagonist.params['params']['lstm']...``)."""
    flat = jax.tree_util.tree_flatten_with_path(state)[0]
    return [jax.tree_util.keystr(path).lstrip(".") for path, x in flat if _is_float(x)]


class _StopOnSignal:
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

    def __enter__(self) -> "_StopOnSignal":
        if self.enabled:
            self._previous = {sig: signal.signal(sig, self._handle) for sig in self.SIGNALS}
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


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
