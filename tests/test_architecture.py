"""The package's layers, read from its source with ``ast`` so the rule stays true: no module
imports one of a higher layer, and no modules import each other in a circle.

From the top: the command line and the speed checks; the report; runs (configs, the trainer,
run folders, sweeps); Algorithm 1's loops and held-out evaluation; teachers; learners (PPO,
TRPO, SAC, rollouts); networks; worlds; ZONE's REJECT and GRAD, task scores and pytree
helpers. A module may import its own package and any layer below. ``docs/architecture.md``
says what lives where."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "zone"
# Top to bottom; each unit is a subpackage or a top-level module of zone.
LAYERS = (("cli",), ("bench",), ("report",), ("run",), ("curricula",), ("evaluate",),
          ("teachers",), ("learners",), ("nets",), ("envs",), ("zpd", "scores"), ("tree",),
          ("",))   # "": the package's own __init__ (the compilation cache, moved names)
RANK = {unit: rank for rank, units in enumerate(LAYERS) for unit in units}
MOST_TOP_LEVEL_FILES = 6


def modules() -> dict[str, Path]:
    found = {}
    for path in PACKAGE.rglob("*.py"):
        name = ".".join(("zone",) + path.relative_to(PACKAGE).with_suffix("").parts)
        found[name.removesuffix(".__init__")] = path
    return found


def imports(name: str, path: Path, known: dict) -> set[str]:
    """The package's modules that module ``name`` imports (at any depth of its code)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            targets = [base] + [f"{base}.{alias.name}" for alias in node.names]
        else:
            continue
        for target in targets:
            while target and target not in known:
                target = target.rpartition(".")[0]
            if target and target != name:
                out.add(target)
    return out


def unit(name: str) -> str:
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else ""


def graph() -> dict[str, set[str]]:
    known = modules()
    return {name: imports(name, path, known) for name, path in known.items()}


def test_every_unit_has_a_layer():
    missing = sorted({unit(name) for name in modules()} - set(RANK))
    assert not missing, f"place {missing} in LAYERS"


def test_the_graph_is_read():
    # Known edges, so that the checks below cannot pass on an empty graph.
    edges = graph()
    assert "zone.curricula.on_policy" in edges["zone.run.factory"]
    assert "zone.report.runs" in edges["zone.report.build"]


def test_no_module_imports_a_higher_layer():
    upward = [f"{a} imports {b}" for a, targets in graph().items() for b in targets
              if unit(a) != unit(b) and RANK[unit(b)] < RANK[unit(a)]]
    assert not upward, "\n".join(sorted(upward))


def test_no_import_circles():
    edges = graph()
    on_path, done, circles = [], set(), []

    def visit(name):
        if name in on_path:
            circles.append(on_path[on_path.index(name):] + [name])
            return
        if name in done:
            return
        on_path.append(name)
        for target in sorted(edges[name]):
            # A package's __init__ that re-exports its own modules is not a circle with them.
            if not name.startswith(target + "."):
                visit(target)
        on_path.pop()
        done.add(name)

    for name in sorted(edges):
        visit(name)
    assert not circles, "\n".join(" -> ".join(c) for c in circles)


def test_the_top_level_holds_a_handful_of_files():
    top = sorted(p.name for p in PACKAGE.glob("*.py") if p.name != "__init__.py")
    assert len(top) <= MOST_TOP_LEVEL_FILES, top


# The config decides which kind of loop a run is (``TrainConfig.loop``); everything above it
# reads the table of loop kinds (``zone.run.loops.LOOPS``) instead of asking for the world.
WORLD_QUESTIONS = {"is_goal_world", "is_domain_world"}
MAY_ASK = {"zone.run.config", "zone.teachers.registry"}   # the config's own rules; the teachers
# built per world family


def test_above_the_config_nothing_asks_which_world_a_run_is_on():
    asking = sorted(f"{name} reads .{node.attr}" for name, path in modules().items()
                    if name not in MAY_ASK
                    for node in ast.walk(ast.parse(path.read_text()))
                    if isinstance(node, ast.Attribute) and node.attr in WORLD_QUESTIONS)
    assert not asking, "\n".join(asking)


def test_every_kind_of_loop_has_one_row_of_the_table():
    from zone.run.loops import LOOPS
    from zone.zpd import ACTING_SETTINGS

    kinds = {p.stem for p in (PACKAGE / "curricula").glob("*.py")} - {"__init__", "base"}
    assert set(LOOPS) == kinds == set(ACTING_SETTINGS)
