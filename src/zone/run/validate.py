"""Every value of a ``TrainConfig`` checked where it is made: its type, its range, and the
sizes that must fit together. ``TrainConfig.__post_init__`` calls ``check``, so a config from
the command line, a sweep spec or a saved ``config.json`` that does not hold stops with one line
naming the flag and what it allows.

Each numeric field's range is found by ``rule_for(path)`` from ``RULES`` (glob patterns over the
dotted field path; the first match wins). A numeric field that no pattern matches is a mistake in
zone, not in the input: ``check`` names it, and the tests walk every field.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass
from fnmatch import fnmatchcase
from typing import Any, Literal, Union

from zone.envs import catalog


@dataclass(frozen=True)
class Range:
    """An interval of allowed numbers (open or closed at each end, unbounded where None)."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False

    def __contains__(self, value: float) -> bool:
        if not math.isfinite(value):
            return False
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        if self.high is not None and (value >= self.high if self.high_open else value > self.high):
            return False
        return True

    def describe(self) -> str:
        if self.low is not None and self.high is not None:
            return (f"in {'(' if self.low_open else '['}{_number(self.low)}, "
                    f"{_number(self.high)}{')' if self.high_open else ']'}")
        if self.low is not None:
            return f"{'>' if self.low_open else '>='} {_number(self.low)}"
        if self.high is not None:
            return f"{'<' if self.high_open else '<='} {_number(self.high)}"
        return "a finite number"


def _number(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else str(x)


POSITIVE = Range(0, None, low_open=True)
NON_NEGATIVE = Range(0)
COUNT = Range(1)                          # an integer count of at least one
FINITE = Range()
DISCOUNT = Range(0, 1, low_open=True)     # a discount or a GAE lambda: (0, 1]
PROBABILITY = Range(0, 1)
DECAY = Range(0, 1, high_open=True)       # a moving average's decay, a leak: [0, 1)
MAZE_SIDE = Range(3)                      # the interior of a maze, in cells

# Field path (glob) -> allowed range; the first pattern that matches wins.
RULES: tuple[tuple[str, Range], ...] = (
    ("seed", NON_NEGATIVE),
    ("maze.height", MAZE_SIDE), ("maze.width", MAZE_SIDE), ("maze.view_size", Range(3)),
    ("*num_walls", NON_NEGATIVE),
    ("*learning_rate", POSITIVE), ("*_lr", POSITIVE), ("*_eps", POSITIVE),
    ("*max_grad_norm", POSITIVE), ("*max_kl", POSITIVE), ("*init_temperature", POSITIVE),
    ("*gamma", DISCOUNT), ("*gae_lambda", DISCOUNT), ("*tau", DISCOUNT),
    ("*backtrack_ratio", Range(0, 1, low_open=True, high_open=True)),
    ("*adam_b1", DECAY), ("*adam_b2", DECAY), ("*rmsprop_decay", DECAY),
    ("*discriminator_leak", DECAY),
    ("reject.success_*", PROBABILITY), ("reject.return_*", PROBABILITY),
    ("*value_coef", NON_NEGATIVE), ("*entropy_coef", NON_NEGATIVE), ("grad.weight", NON_NEGATIVE),
    ("*cg_damping", NON_NEGATIVE), ("*goal_noise", NON_NEGATIVE), ("*buffer_distance", NON_NEGATIVE),
    ("*rmsprop_initial_scale", NON_NEGATIVE),
    ("*pretrain_states", NON_NEGATIVE), ("*on_policy_states", NON_NEGATIVE),
    ("*num_seed_steps", NON_NEGATIVE), ("*anneal_updates", NON_NEGATIVE), ("*old_goals", NON_NEGATIVE), ("*num_old_goals", NON_NEGATIVE),
    ("*_target", FINITE), ("*target_entropy", FINITE), ("*log_std_*", FINITE), ("*bias_init", FINITE),
    ("*clip_eps", POSITIVE),
    ("plr.replay_prob", PROBABILITY), ("plr.min_fill", PROBABILITY),
    ("plr.staleness_coef", PROBABILITY), ("plr.temperature", POSITIVE),
    ("plr.num_edits", NON_NEGATIVE), ("sfl.buffer_share", PROBABILITY),
    # Sizes, counts, lengths and intervals: at least one.
    *((pattern, COUNT) for pattern in (
        "total_steps", "num_levels", "rounds", "updates_per_chunk", "checkpoint_every",
        "images_every", "maze.max_steps", "eval.episodes", "eval.every", "eval.max_steps",
        "*conv_filters", "*direction_embedding", "*lstm_size", "*head_size", "*time_embedding",
        "*noise_dim", "*hidden", "*num_steps", "*epochs", "*minibatches", "*batch_steps",
        "*batch_size", "*horizon", "*student_iterations", "*_episodes", "*gan_iterations",
        "*new_goals", "*first_goals", "*fifo_size", "*capacity", "*cg_iters", "*max_backtracks",
        "*gan_evaluations", "*gan_retrain_every", "*gan_pretrain_states", "*_every",
        "*updates_per_round", "sfl.candidates", "sfl.rollout_steps", "sfl.buffer_size")),
)


def rule_for(path: str) -> Range:
    """The allowed range of the numeric field at ``path`` (``ppo.learning_rate``)."""
    for pattern, rule in RULES:
        if fnmatchcase(path, pattern):
            return rule
    raise LookupError(f"zone.run.validate.RULES gives no range for the field {path}")


def flag(path: str) -> str:
    """The command-line flag of a field: ``ppo.learning_rate`` -> ``--ppo.learning-rate``."""
    return "--" + path.replace("_", "-")


class ConfigValueError(ValueError):
    """A config value out of its type or range; the message is one line naming the flag."""


def fields(cls, prefix: str = ""):
    """(dotted path, type) of every leaf field of the config dataclass ``cls``."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        kind = hints[f.name]
        if dataclasses.is_dataclass(kind):
            yield from fields(kind, f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}", kind


def check(config) -> None:
    """Checks every leaf field of ``config`` against its type and range, then the sizes that
    must fit together; raises ConfigValueError naming the first value that does not hold."""
    for path, kind in fields(type(config)):
        value = config
        for part in path.split("."):
            value = getattr(value, part)
        _check_value(path, kind, value)
    _check_sizes(config)


def _check_value(path: str, kind, value) -> None:
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin is Union:  # Optional[X]
        if value is None:
            return
        kind = next(a for a in args if a is not type(None))
        origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin is Literal:
        choices = _choices(path, args)
        if value not in choices:
            _fail(path, f"must be one of {', '.join(map(str, choices))}", value)
    elif origin is tuple:
        if not isinstance(value, (tuple, list)) or not value:
            _fail(path, "needs at least one value", value)
        for item in value:
            _check_scalar(path, args[0], item)
    else:
        _check_scalar(path, kind, value)


def _choices(path: str, declared: tuple) -> tuple:
    """The allowed values of a choice field: the teacher table's algorithms for ``algo`` (a
    teacher added to ``zone.teachers.registry`` is one entry, not an edit here), else the
    declared ones."""
    if path == "algo":
        from zone.teachers import registry
        return tuple(registry.TEACHERS)
    return declared


def _check_scalar(path: str, kind, value) -> None:
    if kind is bool:
        if not isinstance(value, bool):
            _fail(path, "must be true or false", value)
    elif kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            _fail(path, f"must be a whole number {rule_for(path).describe()}", value)
        if value not in rule_for(path):
            _fail(path, f"must be {rule_for(path).describe()}", value)
    elif kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            _fail(path, f"must be a number {rule_for(path).describe()}", value)
        if value not in rule_for(path):
            _fail(path, f"must be {rule_for(path).describe()}", value)
    elif kind is str:
        if not isinstance(value, str) or not value.strip():
            _fail(path, "must be a non-empty text", value)
    else:
        raise TypeError(f"zone.run.validate has no check for {path} of type {kind}")


def _check_sizes(config) -> None:
    """The values that must fit together (and the maze names that must exist)."""
    from zone.envs.maze import prefabs

    maze = config.maze
    if maze.view_size % 2 == 0:
        _fail("maze.view_size", "must be odd (the agent sees as far left as right)",
              maze.view_size)
    if config.world in catalog.MAZE:
        # The teacher in use: PAIRED's (and GRAD-only's) adversary, or DR's random walls (which
        # the replay teachers draw their new levels with).
        teacher = "paired" if config.has_antagonist else "dr"
        cells, walls = maze.height * maze.width, getattr(config, teacher).num_walls
        if walls > cells - 2:
            _fail(f"{teacher}.num_walls", f"must leave room for the agent and the goal in a "
                                          f"{maze.height}x{maze.width} maze (at most "
                                          f"{cells - 2})", walls)
        learners = ("ppo",) + (("paired.ppo",) if teacher == "paired" else ())
        for learner in learners:
            minibatches = field_at(config, learner).minibatches
            if config.num_levels % minibatches:
                _fail(f"{learner}.minibatches", f"must divide --num-levels {config.num_levels} "
                                                f"(minibatches split the levels)", minibatches)
    algo_check = ALGO_CHECKS.get(config.algo)
    if algo_check is not None:
        algo_check(config)
    for name in config.eval.mazes:
        try:
            prefabs.get(name)
        except ValueError as err:
            raise ConfigValueError(f"{flag('eval.mazes')}: {err}") from None
        try:
            prefabs.held_out(name, config.eval.start_direction)
        except ValueError as err:
            raise ConfigValueError(f"{flag('eval.start_direction')} maze: {err}") from None
    ordered = (("reject.success_min", "reject.success_max"), ("reject.return_min",
                                                              "reject.return_max"),
               ("sac.log_std_min", "sac.log_std_max"),
               ("goal_teacher.sac.log_std_min", "goal_teacher.sac.log_std_max"))
    for low, high in ordered:
        a, b = field_at(config, low), field_at(config, high)
        if a > b:
            _fail(low, f"must not exceed {flag(high)} {b}", a)
    for sac in ("sac", "goal_teacher.sac"):
        if field_at(config, f"{sac}.batch_size") > field_at(config, f"{sac}.replay_capacity"):
            _fail(f"{sac}.batch_size", f"must not exceed {flag(sac + '.replay_capacity')} "
                                       f"{field_at(config, sac + '.replay_capacity')}",
                  field_at(config, f"{sac}.batch_size"))
    gan = config.domain_gan
    if gan.new_goals + gan.old_goals > gan.first_goals:
        _fail("domain_gan.new_goals", f"plus {flag('domain_gan.old_goals')} ({gan.old_goals}) "
                                      f"must fit in {flag('domain_gan.first_goals')} "
                                      f"{gan.first_goals}", gan.new_goals)


def _check_sfl(config) -> None:
    """SFL's candidates split into its batches, its kept set fits among them, and its refreshes
    fall between chunks."""
    sfl = config.sfl
    if sfl.candidates % sfl.batch_size:
        _fail("sfl.batch_size", f"must divide {flag('sfl.candidates')} {sfl.candidates}",
              sfl.batch_size)
    if sfl.buffer_size > sfl.candidates:
        _fail("sfl.buffer_size", f"must not exceed {flag('sfl.candidates')} {sfl.candidates}",
              sfl.buffer_size)
    if sfl.refresh_every % config.updates_per_chunk:
        _fail("sfl.refresh_every", f"must be a multiple of --updates-per-chunk "
                                   f"{config.updates_per_chunk} (refreshes run between chunks)",
              sfl.refresh_every)


# The checks a teacher's own settings need, by --algo.
ALGO_CHECKS = {"sfl": _check_sfl}


def at_least(name: str, value, low: int) -> None:
    """For the other commands' options: ``value`` (None allowed) is a whole number >= ``low``."""
    if value is not None and (isinstance(value, bool) or value < low):
        raise ConfigValueError(f"{name} must be >= {low}, got {value!r}")


def field_at(config, path: str) -> Any:
    """The value at a dotted field path of a config (``paired.ppo.epochs``)."""
    for part in path.split("."):
        config = getattr(config, part)
    return config


def _fail(path: str, what: str, value) -> typing.NoReturn:
    raise ConfigValueError(f"{flag(path)} {what}, got {value!r}")
