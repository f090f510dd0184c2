"""A teacher or a world of one's own joins zone's tables from a module ``ZONE_PLUGINS`` names,
with no edit of zone (``docs/guides/own-teacher.md``, ``own-world.md``, whose examples the docs'
tests train). Here: the tables refuse a name already taken, and a plugin that cannot be imported
stops with one line naming it."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from zone.envs import catalog
from zone.teachers import registry

ROOT = Path(__file__).resolve().parents[1]


def test_a_taken_name_is_refused():
    with pytest.raises(ValueError, match="--algo dr is already a teacher"):
        registry.register("dr", registry.TEACHERS["dr"])
    with pytest.raises(ValueError, match="--world maze is already a world"):
        catalog.register_maze_world("maze", lambda config, max_steps: None)


def test_a_teachers_zones_must_be_zones():
    entry = registry.TeacherEntry(build=lambda config: None, learns=False, antagonist=False,
                                  zones=("reject",), base="x")
    with pytest.raises(ValueError, match="zones must include 'none'"):
        registry.register("no-base-variant", entry)
    assert "no-base-variant" not in registry.TEACHERS


def _import_with_plugins(plugins: str) -> subprocess.CompletedProcess:
    program = ("import zone.run.config as c; from zone.teachers.registry import TEACHERS; "
               "from zone.envs import catalog; print(sorted(TEACHERS)[-3:], catalog.MAZE)")
    env = {**os.environ, "ZONE_PLUGINS": plugins,
           "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, "-c", program], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)


def test_the_examples_join_the_tables_and_the_configs_choices():
    done = _import_with_plugins("examples/wall_dial.py,examples/slippery_maze.py")
    assert done.returncode == 0, done.stderr
    assert "wall-dial" in done.stdout and "slippery-maze" in done.stdout


def test_a_plugin_that_cannot_be_imported_stops_in_one_line():
    done = _import_with_plugins("examples/no_such_file.py")
    assert done.returncode != 0
    last = done.stderr.strip().splitlines()[-1]
    assert "ZONE_PLUGINS: cannot import 'examples/no_such_file.py'" in last


def test_the_command_line_names_a_broken_plugin_in_one_line():
    env = {**os.environ, "ZONE_PLUGINS": "examples/no_such_file.py",
           "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, "-c", "from zone.cli import main; main(['train'])"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [
        f"zone: ZONE_PLUGINS: cannot import 'examples/no_such_file.py': no such file "
        f"{ROOT / 'examples' / 'no_such_file.py'}"]
