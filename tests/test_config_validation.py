"""Every config value is validated where it is parsed (issue 11, item 1). The cases are
generated from the config dataclasses and their declared ranges, so a field added later is
covered without editing this file: out-of-range, wrong-type and empty values on the command
line, and the same in a sweep spec, each stop with one line (and exit status 2)."""

import math
import typing

import pytest

import zone.cli as cli
from zone.run import validate
from zone.run.config import TrainConfig, from_dict, preset, to_dict
from zone.run.validate import Range, flag, rule_for

FIELDS = list(validate.fields(TrainConfig))
# Each parse of the command line takes about 0.3 s here (tyro re-reads every config class's
# source for its help text on every call), so the command line gets one value per kind of
# mistake; every value reaches the same check (``TrainConfig.__post_init__``), and the
# sweep-spec test below takes all of them (the rest of each field's in the exhaustive tier).
CLI_VALUES_PER_KIND = 1
# The default tier parses the command line for the first field of each type (each type's parser
# and check once); the exhaustive tier for every field. Every field is refused in the default
# tier through the sweep spec's test, which reaches the same check without tyro.
FIRST_OF_EACH_TYPE = {next(p for p, k in FIELDS if repr(k) == repr(kind)) for _, kind in FIELDS}


def base_type(kind):
    """(the scalar type of a field, whether it is a tuple of them)."""
    if typing.get_origin(kind) is typing.Union:
        kind = next(a for a in typing.get_args(kind) if a is not type(None))
    if typing.get_origin(kind) is tuple:
        return typing.get_args(kind)[0], True
    return kind, False


def outside(rule: Range, kind) -> list:
    """Values just outside ``rule`` (and the non-finite ones, which no range holds)."""
    step = 1 if kind is int else 1e-3
    values = []
    if rule.low is not None:
        values.append(rule.low if rule.low_open else rule.low - step)
    if rule.high is not None:
        values.append(rule.high if rule.high_open else rule.high + step)
    if kind is float:
        values += [math.nan, math.inf]
    return values


def bad_values(path: str, kind) -> dict[str, list]:
    """What a user might type wrongly into this field, by kind of mistake: command-line text."""
    scalar, many = base_type(kind)
    cases = {"empty": [""]}
    if typing.get_origin(scalar) is typing.Literal:
        cases["out of range"] = ["not-a-choice"]
    elif scalar in (int, float):
        cases["out of range"] = [repr(v) if not isinstance(v, float) else str(v)
                                 for v in outside(rule_for(path), scalar)]
        cases["wrong type"] = ["abc"] + (["1.5"] if scalar is int else [])
    elif scalar is bool:
        cases["wrong type"] = ["maybe"]
    return cases


def test_every_numeric_field_declares_its_range():
    numeric = [path for path, kind in FIELDS if base_type(kind)[0] in (int, float)]
    assert len(numeric) > 100
    for path in numeric:
        rule_for(path)  # raises LookupError for a field without a range


def test_defaults_and_every_preset_pass():
    from zone.run.config import PRESETS
    from zone.run.presets import PRESET_ALGOS
    from zone.teachers.registry import ALGOS, entry
    for name in PRESETS:
        for algo in PRESET_ALGOS.get(name, ALGOS):
            for world in entry(algo).worlds:
                validate.check(preset(name, algo, world))


class Parsed(Exception):
    """Raised where a bad value got past the parser (the test then fails)."""


@pytest.fixture
def no_training(monkeypatch):
    def refuse(*args, **kwargs):
        raise Parsed(f"the command line was accepted: {args[0]}")
    monkeypatch.setattr("zone.run.train.Trainer", refuse)


def assert_refused_in_one_line(capsys, path, kind, value, args):
    try:
        status = cli.main(["train", "--preset", "cpu", *args, "--run-dir", "/nonexistent/x"])
    except Parsed as accepted:
        pytest.fail(f"{flag(path)} {value!r} was accepted ({accepted})")
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert status == 2 and len(lines) == 1 and lines[0].startswith("zone: "), (path, value, err)
    if base_type(kind)[0] is not bool:
        assert flag(path) in lines[0] or flag(path).replace(".", "-") in lines[0] or \
            path.split(".")[-1].replace("_", "-") in lines[0], (path, value, lines[0])


@pytest.mark.parametrize("path,kind", [
    pytest.param(p, k, id=p, marks=() if p in FIRST_OF_EACH_TYPE else pytest.mark.slow)
    for p, k in FIELDS])
def test_every_bad_value_of_each_field_on_the_command_line(path, kind, capsys, no_training):
    """Each field with a bad value of each kind: out of range (its lower bound's, or its upper
    bound's where it has no lower; the sweep-spec test below takes every one), of the wrong
    type, empty."""
    for values in bad_values(path, kind).values():
        for value in values[:CLI_VALUES_PER_KIND]:
            assert_refused_in_one_line(capsys, path, kind, value, [flag(path), value])


def spec_values(path, kind) -> list:
    """Bad values as a sweep spec (TOML, so typed) or a config.json would hold them."""
    scalar, many = base_type(kind)
    if typing.get_origin(scalar) is typing.Literal:
        values = ["not-a-choice", 3]
    elif scalar in (int, float):
        values = outside(rule_for(path), scalar) + ["abc", None if not many else [], True]
        values += [1.5] if scalar is int else []
    elif scalar is bool:
        values = ["yes", 1]
    else:
        values = ["", 7]
    if many:
        values = [[v] if not isinstance(v, list) else v for v in values if v is not None] + ["x"]
    return [v for v in values if not (v is None and typing.get_origin(kind) is typing.Union)]


# The default tier gives each field its first bad value (its range's or its type's check once);
# the exhaustive tier the rest of them.
@pytest.mark.parametrize("path,kind,which", [
    case for p, k in FIELDS for case in (
        pytest.param(p, k, slice(0, 1), id=p),
        pytest.param(p, k, slice(1, None), id=f"{p}-rest", marks=pytest.mark.slow))])
def test_each_field_bad_in_a_sweep_spec_or_config_file(path, kind, which):
    for value in spec_values(path, kind)[which]:
        data = to_dict(preset("cpu"))
        where = data
        *parents, leaf = path.split(".")
        for part in parents:
            where = where[part]
        where[leaf] = value
        with pytest.raises(ValueError) as refused:
            from_dict(data, "spec.toml")
        message = str(refused.value)
        assert "\n" not in message and message.startswith("spec.toml: "), (path, value, message)
        assert flag(path) in message or path.split(".")[-1] in message, (path, value, message)


def test_sizes_that_must_fit_together(capsys, no_training):
    for args, named in ((["--dr.num-walls", "200"], "--dr.num-walls"),
                        (["--maze.view-size", "4"], "--maze.view-size"),
                        (["--ppo.minibatches", "3"], "--ppo.minibatches"),
                        (["--reject.success-min", "0.9", "--reject.success-max", "0.1"],
                         "--reject.success-min"),
                        (["--eval-mazes", "NoSuchMaze"], "NoSuchMaze")):
        assert cli.main(["train", "--preset", "cpu", *args]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and named in err, err


@pytest.mark.parametrize("command", [
    ["eval", "runs/x", "--episodes", "0"], ["eval", "runs/x", "--seed", "-1"],
    ["eval", "runs/x", "--episodes", "many"], ["levels", "Maze", "--seed", "-3"],
    ["sweep", "spec.toml", "--retries", "-1"], ["sweep", "spec.toml", "--backend", "slurm"],
    ["bench", "--updates", "0"], ["bench", "--what", "everything"], ["report"],
    ["eval", "runs/does-not-exist"],
], ids=lambda c: " ".join(c))
def test_the_other_commands_refuse_bad_options_in_one_line(command, capsys):
    assert cli.main(command) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("zone: "), err
