"""The command line: levels, help, bench, and one-line errors."""

import subprocess
import sys

import imageio.v3 as iio


def zone(*args):
    return subprocess.run([sys.executable, "-m", "zone.cli", *args], capture_output=True, text=True)


def test_levels_prints_and_draws(tmp_path):
    png = tmp_path / "labyrinth.png"
    result = zone("levels", "Labyrinth", "--png", str(png))
    assert result.returncode == 0, result.stderr
    rows = result.stdout.splitlines()[:13]
    assert all(len(r) == 13 for r in rows) and sum(r.count("G") for r in rows) == 1
    assert iio.imread(png).shape == (15 * 16, 15 * 16, 3)


def test_levels_reads_a_level_file_and_lists_names(tmp_path):
    level = tmp_path / "level.txt"
    level.write_text("..G\n>#.\n")
    result = zone("levels", str(level))
    assert result.returncode == 0 and result.stdout.startswith("..G\n>#.")
    listing = zone("levels", "--list")
    assert "SixteenRooms" in listing.stdout and "FourRooms" in listing.stdout


def test_bad_input_gives_one_line_errors(tmp_path):
    for args, expected in [
        (("levels", "NoSuchMaze"), "unknown maze 'NoSuchMaze'"),
        (("train", "--preset", "huge"), "unknown preset 'huge'"),
        (("frobnicate",), "unknown command"),
    ]:
        result = zone(*args)
        assert result.returncode == 2, args
        assert expected in result.stderr.splitlines()[0]
    bad = tmp_path / "bad.txt"
    bad.write_text("..G\n>x.\n")
    result = zone("levels", str(bad))
    assert result.returncode == 2 and "row 2, column 2" in result.stderr


def test_help_and_bench():
    assert "train" in zone("--help").stdout
    assert "--ppo.learning-rate" in zone("train", "--help").stdout
    result = zone("bench", "--what", "env")
    assert result.returncode == 0, result.stderr
    assert "machine:" in result.stdout and "steps/s" in result.stdout
