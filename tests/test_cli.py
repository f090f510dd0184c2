"""The command line: levels, help, bench, and one-line errors. The commands run in the test's
process (``cli.main``, as the ``zone`` script calls it), but for one started as a user starts it,
``python -m zone.cli``: its exit status and streams."""

import subprocess
import sys
from types import SimpleNamespace

import imageio.v3 as iio

import zone.cli as cli


def zone(*args):
    return subprocess.run([sys.executable, "-m", "zone.cli", *args], capture_output=True, text=True)


def run(capsys, *args) -> SimpleNamespace:
    """``zone ARGS`` in this process: its exit status (a help page's ``SystemExit`` included),
    stdout and stderr."""
    capsys.readouterr()
    try:
        status = cli.main(list(args))
    except SystemExit as stop:
        status = stop.code
    out, err = capsys.readouterr()
    return SimpleNamespace(returncode=status, stdout=out, stderr=err)


def test_levels_prints_and_draws(tmp_path, capsys):
    png = tmp_path / "labyrinth.png"
    result = run(capsys, "levels", "Labyrinth", "--png", str(png))
    assert result.returncode == 0, result.stderr
    rows = result.stdout.splitlines()[:13]
    assert all(len(r) == 13 for r in rows) and sum(r.count("G") for r in rows) == 1
    assert iio.imread(png).shape == (15 * 16, 15 * 16, 3)


def test_levels_reads_a_level_file_and_lists_names(tmp_path, capsys):
    level = tmp_path / "level.txt"
    level.write_text("..G\n>#.\n")
    result = run(capsys, "levels", str(level))
    assert result.returncode == 0 and result.stdout.startswith("..G\n>#.")
    listing = run(capsys, "levels", "--list")
    assert "SixteenRooms" in listing.stdout and "FourRooms" in listing.stdout


def test_bad_input_gives_one_line_errors(tmp_path, capsys):
    # The first as a user starts it: the status and the line reach the shell.
    for start, args, expected in [
        (zone, ("levels", "NoSuchMaze"), "unknown maze 'NoSuchMaze'"),
        (lambda *a: run(capsys, *a), ("train", "--preset", "huge"), "unknown preset 'huge'"),
        (lambda *a: run(capsys, *a), ("frobnicate",), "unknown command"),
    ]:
        result = start(*args)
        assert result.returncode == 2, args
        assert expected in result.stderr.splitlines()[0]
    bad = tmp_path / "bad.txt"
    bad.write_text("..G\n>x.\n")
    result = run(capsys, "levels", str(bad))
    assert result.returncode == 2 and "row 2, column 2" in result.stderr


def test_help_and_bench(capsys):
    assert "train" in run(capsys, "--help").stdout
    assert "--ppo.learning-rate" in run(capsys, "train", "--help").stdout
    result = run(capsys, "bench", "--what", "env")
    assert result.returncode == 0, result.stderr
    assert "machine:" in result.stdout and "steps/s" in result.stdout
