"""The site's generated parts, written from zone's own code when the site is built (MkDocs
``hooks``), so that they cannot drift from it: a page holding ``<!-- generated: NAME -->`` gets
``GENERATORS[NAME]()`` there.

- ``commands``: every subcommand's ``--help``, as tyro prints it;
- ``train-flags``: every field of ``TrainConfig``, its flag, type, default, allowed range (the
  validation table, ``zone.run.validate.RULES``) and help text;
- ``teachers``: the teacher table (``zone.teachers.registry``);
- ``worlds``: every world's name by family (``zone.envs.catalog``);
- ``reject-settings``: which REJECT setting acts in which loop (``zone.zpd.ACTING_SETTINGS``).
"""

from __future__ import annotations

import ast
import contextlib
import inspect
import io
import re
import typing

MARK = re.compile(r"<!-- generated: ([a-z-]+) -->")
SUBCOMMANDS = ("train", "eval", "levels", "sweep", "report", "bench")


def _help(command: str) -> str:
    from zone.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        try:
            main([command, "--help"])
        except SystemExit:
            pass
    return "\n".join(line.rstrip() for line in out.getvalue().splitlines())


def commands() -> str:
    from zone.cli import USAGE

    parts = ["```text", USAGE.rstrip(), "```"]
    for command in SUBCOMMANDS:
        if command == "train":   # its flags are the table of the config's fields
            parts += [f"\n### zone {command}\n", "Every flag of `zone train` is a field of the config: "
                      "[the table of its flags](config.md)."]
            continue
        parts += [f"\n### zone {command}\n", "```text", _help(command), "```"]
    return "\n".join(parts)


def _field_docs(cls) -> dict[str, str]:
    """The help text of each field of dataclass ``cls``: the string that follows it in the
    class body (the convention tyro reads)."""
    tree = ast.parse(inspect.getsource(cls).lstrip())
    body = tree.body[0].body
    docs = {}
    for node, after in zip(body, body[1:]):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)):
            docs[node.target.id] = " ".join(after.value.value.split())
    return docs


def _field_doc(cls, path: str) -> str:
    """The help text of the field at dotted ``path`` of the config dataclass ``cls``."""
    *parents, name = path.split(".")
    for part in parents:
        cls = typing.get_type_hints(cls)[part]
    return _field_docs(cls).get(name, "")


def _type_name(kind) -> str:
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin is typing.Literal:
        return " \\| ".join(f"`{a}`" for a in args)
    if origin is typing.Union:
        inner = [a for a in args if a is not type(None)]
        return f"{_type_name(inner[0])} or None"
    if origin is tuple:
        return f"tuple of {_type_name(args[0])}"
    return getattr(kind, "__name__", str(kind))


def _value(config, path: str):
    for part in path.split("."):
        config = getattr(config, part)
    return config


def train_flags() -> str:
    from zone.run.config import TrainConfig, preset
    from zone.run.validate import fields, flag, rule_for

    paper, cpu = preset("paper"), preset("cpu")
    rows = ["| flag | type | default (`paper`) | `cpu` | allowed | what it is |",
            "|---|---|---|---|---|---|"]
    for path, kind in fields(TrainConfig):
        doc = _field_doc(TrainConfig, path)
        numeric = kind in (int, float) or typing.get_args(kind) and all(
            a in (int, float, type(None)) for a in typing.get_args(kind))
        allowed = ""
        if numeric or (typing.get_origin(kind) is tuple and typing.get_args(kind)[0] in (int, float)):
            with contextlib.suppress(LookupError):
                allowed = rule_for(path).describe()
        ours, theirs = _value(paper, path), _value(cpu, path)
        doc = doc.replace("|", "\\|")   # a bar in the help text is not a column
        rows.append(f"| `{flag(path)}` | {_type_name(kind)} | `{ours}` | "
                    f"{'' if theirs == ours else f'`{theirs}`'} | {allowed} | {doc} |")
    return "\n".join(rows)


def teachers() -> str:
    from zone.teachers.registry import TEACHERS

    rows = ["| `--algo` | learns (GRAD can pay it) | antagonist | `--zone` | worlds |",
            "|---|---|---|---|---|"]
    for name, entry in TEACHERS.items():
        rows.append(f"| `{name}` | {'yes' if entry.learns else 'no'} | "
                    f"{'yes' if entry.antagonist else 'no'} | {', '.join(entry.zones)} | "
                    f"{', '.join(entry.worlds)} |")
    return "\n".join(rows)


def worlds() -> str:
    from zone.envs import catalog

    families = (("the maze", catalog.MAZE, "on-policy"),
                ("the goal worlds (rllab's Goal GAN)", catalog.GOAL_WORLDS, "goal lists"),
                ("the goal domains (CuSP's, SAC students)", catalog.GOAL_DOMAINS,
                 "off-policy goals (PAIRED), goal rounds (Goal GAN)"))
    rows = ["| family | `--world` | loop |", "|---|---|---|"]
    rows += [f"| {family} | {', '.join(f'`{n}`' for n in names)} | {loop} |"
             for family, names, loop in families]
    return "\n".join(rows)


def reject_settings() -> str:
    from zone.zpd import ACTING_SETTINGS, FIXED_CRITERION

    rows = ["| loop | REJECT settings that act | criterion |", "|---|---|---|"]
    for loop, names in ACTING_SETTINGS.items():
        flags = ", ".join(f"`--reject.{n.replace('_', '-')}`" for n in names)
        rows.append(f"| `{loop}` | {flags} | "
                    f"{FIXED_CRITERION.get(loop, '`--reject.criterion`')} |")
    return "\n".join(rows)


GENERATORS = {"commands": commands, "train-flags": train_flags, "teachers": teachers,
              "worlds": worlds, "reject-settings": reject_settings}


def expand(markdown: str) -> str:
    """``markdown`` with every generated part written in."""
    def one(match: re.Match) -> str:
        name = match.group(1)
        if name not in GENERATORS:
            raise KeyError(f"no generator {name!r}; known: {', '.join(GENERATORS)}")
        return GENERATORS[name]()
    return MARK.sub(one, markdown)


def on_page_markdown(markdown: str, page, config, files) -> str:
    return expand(markdown)
