"""Run configuration: typed dataclasses whose defaults are the paper's setting, and presets.

``paper`` is the experiment the paper ran (ucl-dark/paired unchanged: its hyperparameters, 15x15
mazes, 32 levels x 256 steps per update, about 250M student steps): the defaults, plus the
reference's per-algorithm settings (``REFERENCE_ALGO_SETTINGS``: DR's students train with entropy
0.1) and per goal world (``REFERENCE_WORLD_SETTINGS``: the ants'). ``cpu`` is a smaller setting
in which a student visibly learns on a 2-core machine within 15 minutes; ``PRESETS`` says what
it changes. ``preset(name, algo, world)`` builds either. The settings themselves are data in
``zone.run.presets``; this module holds the types and the functions that apply them.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal, Optional

import tyro

from zone.envs import catalog
from zone.learners.ppo import PPOConfig
from zone.learners.sac import SACConfig
from zone.learners.trpo import TRPOConfig
from zone.nets.maze import StudentConfig
from zone.run import validate
from zone.run.presets import (PRESET_ALGO_SETTINGS, PRESET_ALGOS, PRESET_WORLD_SETTINGS,
                              PRESETS, REFERENCE_ALGO_SETTINGS, REFERENCE_WORLD_SETTINGS)
from zone.teachers.domain_gan import DomainGANConfig
from zone.teachers.dr import DRConfig
from zone.teachers.goal_sac import GoalTeacherConfig
from zone.teachers.goalgan import GoalGANConfig
from zone.teachers.paired import PAIREDConfig
from zone.teachers.plr import PLRConfig
from zone.teachers.sfl import SFLConfig
from zone.teachers.registry import ALGOS, entry as teacher_entry
from zone import zpd
from zone.zpd import RejectConfig

# The held-out mazes the PAIRED papers report (dcd's results files), plus FourRooms.
PAPER_EVAL_MAZES = ("FourRooms", "SixteenRooms", "Labyrinth", "Labyrinth2", "Maze", "Maze2")


@dataclass(frozen=True)
class MazeConfig:
    """The training world: interior size (15x15 with the border) and the episode limit."""

    height: int = 13
    width: int = 13
    max_steps: int = 250
    view_size: int = 5


@dataclass(frozen=True)
class EvalConfig:
    """Held-out evaluation: which maze families, episodes per family, how often (in updates)."""

    mazes: Annotated[tuple[str, ...], tyro.conf.arg(aliases=("--eval-mazes",))] = PAPER_EVAL_MAZES
    episodes: Annotated[int, tyro.conf.arg(aliases=("--eval-episodes",))] = 100
    """episodes per maze (the reference: 10, the first 10 to finish over 4 parallel copies)"""
    every: int = 250
    """updates between evaluations (the reference's test_interval)"""
    greedy: bool = False
    """argmax actions (the reference samples, as zone does by default)"""
    start_direction: Literal["random", "maze"] = "random"
    """the maze's start direction on the held-out mazes: drawn at random (the PAIRED line's
    protocol), or the one the maze records (JaxUED's prefabs: east, LabyrinthFlipped west)"""
    max_steps: Optional[int] = None
    """the held-out mazes' episode limit (None: each maze's own, 2 * side**2 as the PAIRED line
    sets it; JaxUED evaluates at its training limit, 250)"""


@dataclass(frozen=True)
class GradConfig:
    """GRAD: how the teacher's reward combines with the protagonist's per-task gradient norm g:
    ``add`` is regret + weight * g (sparse rewards, the maze), ``multiply`` is regret * g (dense
    rewards). ``log_norms`` computes the norms for the diagnostics where GRAD does not need them:
    ``auto`` does for PAIRED and GRAD-only (about 3% of an update) and not for the teachers
    without a network of their own, DR and the replay teachers (about 30% of DR's update,
    measured at the paper configuration)."""

    mode: Literal["add", "multiply"] = "add"
    weight: float = 1.0
    signal: Literal["task", "update"] = "task"
    """g: each task's gradient norm at the parameters before the update (the paper's), or the
    norm of the protagonist's actual parameter change in the update, ||delta theta||, one value
    for the whole batch (PAIRED and GRAD-only on the maze)"""
    log_norms: Literal["auto", "on", "off"] = "auto"


# The goal worlds and the goal domains (``zone.envs.catalog``).
GOAL_WORLDS = catalog.GOAL_WORLDS
DOMAIN_WORLDS = catalog.GOAL_DOMAINS
WORLDS = catalog.WORLDS


@dataclass(frozen=True)
class DomainsConfig:
    """The rounds on a goal domain (``zone.curricula.off_policy_goals``): CuSP's settings."""

    horizon: Optional[int] = None
    """the episodes' length, training and evaluation (None: the domain's, 1000 for the point
    mass, 999 for the MuJoCo domains)"""
    backend: Literal["native", "mjx"] = "native"
    """the MuJoCo domains' physics: native MuJoCo on the host (CPU) or MJX compiled with the
    loop (GPU; the walker only)"""
    difficulty: Literal["success", "return"] = "success"
    """REJECT's measure (Appendix E): a goal is in the zone when the protagonist's success (or
    discounted return) is below the antagonist's"""
    utility: Literal["return", "success"] = "return"
    """U in regret = U_antagonist - U_protagonist: the discounted dense return (the reference's)
    or success (Appendix E)"""
    eval_episodes: int = 10
    """evaluation episodes per test case (the reference's num_eval_episodes)"""
    eval_greedy: bool = True
    """evaluate with the deterministic action tanh(mean) (the reference's)"""
    gan_evaluations: int = 3
    """Goal GAN: episodes per evaluation round of a goal (the paper's 3; the reference's code 1)"""
    gan_retrain_every: int = 500
    """Goal GAN: rounds between training rounds (the student on the list, the GAN retrained)"""
    gan_pretrain_states: int = 100_000
    """Goal GAN: the first policy's states the GAN is pretrained on"""


@dataclass(frozen=True)
class GoalsConfig:
    """Goal GAN's outer loop and its student (rllab-curriculum's point-maze settings)."""

    batch_steps: int = 20_000
    """student steps per learner step (rllab's pg_batch_size): batch_steps / horizon
    environments of one episode length each"""
    horizon: Optional[int] = None
    """the training episodes' length (None: the world's, 200 in the U-maze, 500 in the spiral)"""
    student_iterations: int = 5
    """learner steps per proposal (the reference's inner_iters)"""
    learner: Literal["trpo", "ppo"] = "trpo"
    """the student's learning rule: rllab's TRPO with a baseline, or the shared PPO with a
    Gaussian policy and a critic"""
    baseline: Literal["linear", "mlp"] = "linear"
    """TRPO's baseline: rllab's linear feature baseline (point maze, maze Ant) or its Gaussian
    MLP baseline (free Ant)"""
    backend: Literal["native", "mjx"] = "native"
    """the ants' physics: native MuJoCo stepped on the host (CPU) or MJX compiled with the loop
    (GPU)"""
    learn_std: bool = False
    """learn the policy's standard deviation (the point maze fixes it at 1; the ants learn it)"""
    labels: Literal["paths", "rollouts"] = "paths"
    """how goals are labelled without REJECT: from the training episodes (the point maze's
    rule) or from label_episodes extra episodes per goal (the ants' rule)"""
    label_episodes: int = 3
    score_episodes: int = 3
    """REJECT: episodes per proposed goal that score it before the student trains"""
    pretrain_states: int = 10_000
    on_policy_states: int = 10_000
    """states of the student's episodes on uniform goals added to the buffer each update"""
    only_feasible: bool = True
    wall_contacts: bool = True
    """the point's contacts with the walls (the reference: MuJoCo's) besides the step-undo rule"""
    eval_episodes: int = 2
    """coverage: episodes per grid goal (the reference's n_traj)"""
    eval_horizon: int = 400
    """coverage: the evaluation episodes' length (hard-coded in the reference)"""


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run."""

    algo: Literal[ALGOS] = "dr"
    """the teacher: domain randomisation, PAIRED, PAIRED's teacher paid the protagonist's
    per-task gradient norm alone (GRAD-only), Goal GAN, or a replay teacher: PLR, Robust PLR,
    ACCEL, SFL"""
    zone: Literal["none", "reject", "grad", "reject+grad"] = "none"
    """ZONE techniques: reject trains the protagonist (and the teacher) only on tasks in the
    zone (regret > 0 with an antagonist, else success rate in [reject.success_min,
    reject.success_max]); grad adds the per-task gradient norm to PAIRED's reward"""
    world: Literal[WORLDS] = "maze"
    """the students' world: the MiniGrid maze (dr, paired, grad-only) or one of Goal GAN's
    (goalgan): a point-mass maze, the free Ant, the Ant in the U-maze"""
    seed: int = 0
    total_steps: int = 250_000_000
    """student transitions to collect (every collected one counts)"""
    num_levels: int = 32
    """K: levels proposed per update, one parallel environment each"""
    maze: MazeConfig = field(default_factory=MazeConfig)
    student: StudentConfig = field(default_factory=StudentConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    dr: DRConfig = field(default_factory=DRConfig)
    paired: PAIREDConfig = field(default_factory=PAIREDConfig)
    plr: PLRConfig = field(default_factory=PLRConfig)
    """PLR, Robust PLR and ACCEL: the level buffer (JaxUED's settings)"""
    sfl: SFLConfig = field(default_factory=SFLConfig)
    """SFL: the learnability sampling (its reference's settings)"""
    reject: RejectConfig = field(default_factory=RejectConfig)
    grad: GradConfig = field(default_factory=GradConfig)
    goals: GoalsConfig = field(default_factory=GoalsConfig)
    gan: GoalGANConfig = field(default_factory=GoalGANConfig)
    trpo: TRPOConfig = field(default_factory=TRPOConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    domains: DomainsConfig = field(default_factory=DomainsConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    """the SAC students of the goal domains"""
    goal_teacher: GoalTeacherConfig = field(default_factory=GoalTeacherConfig)
    """PAIRED's goal-emitting SAC teacher on the goal domains"""
    domain_gan: DomainGANConfig = field(default_factory=DomainGANConfig)
    """Goal GAN's GAN and goal list on the goal domains (CuSP's)"""
    rounds: Optional[int] = None
    """updates (teacher rounds) to train; None: as many as total_steps needs at an update's
    full length (a goal domain's rounds end early when goals are reached, so its presets set
    rounds)"""
    updates_per_chunk: int = 1
    """updates compiled into one program between two returns to Python (more than one runs them
    in a lax.scan, which XLA's CPU backend runs 1.5-2.5x slower than single updates here)"""
    checkpoint_every: int = 100
    """updates between checkpoints (rounded up to whole chunks)"""
    images_every: int = 500
    """updates between saved images of training levels"""
    tensorboard: bool = True
    wandb: bool = False
    """also log to Weights & Biases (WANDB_MODE=offline logs to the run directory without a
    network; needs the wandb extra: pip install -e ".[wandb]")"""
    wandb_project: str = "zone"

    def __post_init__(self):
        validate.check(self)
        worlds = teacher_entry(self.algo).worlds
        # A maze teacher proposes levels for every world of the maze's family.
        in_family = "maze" in worlds and self.world in catalog.MAZE
        if self.world not in worlds and not in_family:
            named = ", ".join(worlds[:-1]) + (" or " if len(worlds) > 1 else "") + worlds[-1]
            raise ValueError(f"--algo {self.algo} runs on --world {named}, "
                             f"not {self.world}")
        allowed = teacher_entry(self.algo).zones
        if self.zone not in allowed:
            raise ValueError(f"--zone {self.zone} does not apply to --algo {self.algo} "
                             f"({teacher_entry(self.algo).why_not}); "
                             f"choose one of {', '.join(allowed)}")
        inactive = zpd.inactive_settings(self.reject, self.loop, self.uses_reject)
        if inactive:
            raise ValueError(inactive[0])
        if self.reject.criterion == "regret" and not self.has_antagonist:
            raise ValueError("--reject.criterion regret needs an antagonist (--algo paired or grad-only)")
        if self.grad.signal == "update" and not (self.has_antagonist and self.loop == "on_policy"
                                                 and self.uses_grad):
            raise ValueError("--grad.signal update applies to GRAD with PAIRED's teacher on the "
                             "maze (--algo paired --zone grad|reject+grad, or --algo grad-only)")
        if self.dr.continue_episodes and not (self.algo == "dr" and self.dr.new_level_per_episode):
            raise ValueError("--dr.continue-episodes carries DR's episodes across updates: it "
                             "needs --algo dr and --dr.new-level-per-episode (JaxUED's DR)")
        if self.ppo.lr_schedule == "linear" and self.loop != "on_policy":
            # The schedule counts one PPO update per update of the run; a goal list's round
            # holds several (--goals.student-iterations), which would anneal past zero.
            raise ValueError("--ppo.lr-schedule linear anneals over the maze's updates (one PPO "
                             "update each); the goal worlds' rounds are not counted that way")
        if self.dr.continue_episodes and self.logs_grad_norms:
            # The per-task norms would replay each rollout from a zero LSTM state, not the
            # carried one the student trains from: numbers that measure another batch.
            raise ValueError("--grad.log-norms on replays each task from the start of its "
                             "episode, which --dr.continue-episodes does not keep: use one or "
                             "the other")
        if self.uses_reject and self.criterion is None:
            raise ValueError("--zone reject scores each level by the episodes played on it, but with "
                             "--dr.new-level-per-episode every episode is on a new level; add "
                             "--dr.no-new-level-per-episode (dcd's DR: one level per rollout)")

    @property
    def loop(self) -> str:
        """The kind of loop that trains this run: a ``zone.curricula`` module's name."""
        if self.is_goal_world:
            return "goal_lists"
        if self.is_domain_world:
            # PAIRED's pair of students learns off-policy; Goal GAN's one student in rounds.
            return "off_policy_goals" if self.has_antagonist else "goal_rounds"
        return "on_policy"

    @property
    def has_antagonist(self) -> bool:
        return teacher_entry(self.algo).antagonist

    @property
    def criterion(self) -> str | None:
        """The difficulty criterion this run evaluates (REJECT on or not): regret, success or
        return; None for DR with a new level per episode, where no level is played twice."""
        if self.algo == "dr" and self.dr.new_level_per_episode:
            return None
        if self.is_goal_world:
            return "success"
        if self.is_domain_world:
            return self.domains.difficulty if self.has_antagonist else "success"
        if self.reject.criterion != "auto":
            return self.reject.criterion
        return "regret" if self.has_antagonist else "success"

    @property
    def is_goal_world(self) -> bool:
        return self.world in GOAL_WORLDS

    @property
    def is_domain_world(self) -> bool:
        return self.world in DOMAIN_WORLDS

    @property
    def variant(self) -> str:
        """The run's name in the paper's terms: paired, paired+reject+grad, dr+reject, ..."""
        return self.algo if self.zone == "none" else f"{self.algo}+{self.zone}"

    @property
    def uses_reject(self) -> bool:
        return "reject" in self.zone

    @property
    def uses_grad(self) -> bool:
        return "grad" in self.zone or teacher_entry(self.algo).grad_mode is not None

    @property
    def logs_grad_norms(self) -> bool:
        """Whether the per-task gradient norms are computed (and logged) in this run."""
        if self.uses_grad or self.grad.log_norms == "on":
            return True
        return self.grad.log_norms == "auto" and teacher_entry(self.algo).log_norms


def parse_seeds(text) -> tuple[int, ...]:
    """Seeds from ``a:b`` (a to b - 1), ``a,b,c``, or a list of ints; anything else stops with
    what was expected."""
    try:
        if isinstance(text, (list, tuple)):
            seeds = tuple(int(s) for s in text)
        elif ":" in str(text):
            low, high = (int(v) for v in str(text).split(":"))
            seeds = tuple(range(low, high))
        else:
            seeds = tuple(int(v) for v in str(text).split(","))
    except ValueError:
        raise ValueError(f"seeds {text!r}: expected START:STOP (e.g. 0:10) or a list "
                         f"(e.g. 0,3,7)") from None
    if not seeds:
        raise ValueError(f"seeds {text!r} names no seed")
    return seeds


def replace_nested(config, overrides: dict):
    """A copy of a (nested) dataclass with the fields in ``overrides`` replaced."""
    changes = {}
    for name, value in overrides.items():
        if not any(f.name == name for f in dataclasses.fields(config)):
            raise ValueError(f"{type(config).__name__} has no field {name!r}")
        current = getattr(config, name)
        changes[name] = (replace_nested(current, value)
                         if dataclasses.is_dataclass(current) and isinstance(value, dict) else value)
    return dataclasses.replace(config, **changes)


def preset_changes(name: str, algo: str = "dr", world: Optional[str] = None) -> dict:
    """The overrides of the defaults that preset ``name`` makes for ``algo``: the reference's
    settings for the algorithm, then the preset's own; with a ``world``, the reference's settings
    for it and the preset's for it after those (a later one wins)."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}")
    if algo not in PRESET_ALGOS.get(name, (algo,)):
        raise ValueError(f"--preset {name} is written for --algo {', '.join(PRESET_ALGOS[name])}, "
                         f"not {algo}")
    world_changes = {} if world is None else merge(
        {"world": world}, REFERENCE_WORLD_SETTINGS.get(world, {}),
        PRESET_WORLD_SETTINGS.get((name, world), {}))
    return merge({"algo": algo}, REFERENCE_ALGO_SETTINGS.get(algo, {}), PRESETS[name],
                 PRESET_ALGO_SETTINGS.get((name, algo), {}), world_changes)


def preset(name: str, algo: str = "dr", world: Optional[str] = None) -> TrainConfig:
    """The config of preset ``name`` for ``algo`` (dr, paired, grad-only or goalgan), on
    ``world`` where given (else the algorithm's own)."""
    return replace_nested(TrainConfig(), preset_changes(name, algo, world))


def merge(*dicts: dict) -> dict:
    """Nested dicts merged left to right (a later value wins; dicts merge key by key)."""
    out: dict = {}
    for extra in dicts:
        for key, value in extra.items():
            out[key] = (merge(out[key], value)
                        if isinstance(value, dict) and isinstance(out.get(key), dict) else value)
    return out


def to_dict(config) -> dict:
    return dataclasses.asdict(config)


def from_dict(data: dict, source: str = "config") -> TrainConfig:
    """Rebuilds a TrainConfig from ``to_dict`` output; a bad field stops with its name."""
    try:
        return replace_nested(TrainConfig(), _tuples(data))
    except (TypeError, ValueError) as err:
        raise ValueError(f"{source}: {err}") from None


def with_defaults(data: dict) -> dict:
    """A saved config completed with the defaults of the fields it lacks (those added to zone
    after it was written, whose defaults keep what such a run computed); unchanged if it does
    not parse, so that the comparison names what differs."""
    try:
        return to_dict(from_dict(data))
    except ValueError:
        return data


def _tuples(data):
    if isinstance(data, dict):
        return {k: _tuples(v) for k, v in data.items()}
    if isinstance(data, list):
        return tuple(_tuples(v) for v in data)
    return data


def save(config: TrainConfig, path: Path) -> None:
    from zone.run.files import write_atomic
    write_atomic(path, json.dumps(to_dict(config), indent=2, sort_keys=True).encode())


def load(path: Path) -> TrainConfig:
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"cannot read config {path}: {err}") from None
    return from_dict(data, str(path))
