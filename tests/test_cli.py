"""The command line: levels, help, bench, and one-line errors, in the test's process but for one
started as a user starts it."""

from functools import partial

import imageio.v3 as iio

from command_line import as_a_process, in_process


def test_levels_prints_and_draws(tmp_path, capsys):
    png = tmp_path / "labyrinth.png"
    result = in_process(capsys, "levels", "Labyrinth", "--png", str(png))
    assert result.returncode == 0, result.stderr
    rows = result.stdout.splitlines()[:13]
    assert all(len(r) == 13 for r in rows) and sum(r.count("G") for r in rows) == 1
    assert iio.imread(png).shape == (15 * 16, 15 * 16, 3)


def test_levels_reads_a_level_file_and_lists_names(tmp_path, capsys):
    level = tmp_path / "level.txt"
    level.write_text("..G\n>#.\n")
    result = in_process(capsys, "levels", str(level))
    assert result.returncode == 0 and result.stdout.startswith("..G\n>#.")
    listing = in_process(capsys, "levels", "--list")
    assert "SixteenRooms" in listing.stdout and "FourRooms" in listing.stdout


def test_bad_input_gives_one_line_errors(tmp_path, capsys):
    # The first as a user starts it: the status and the line reach the shell.
    for start, args, expected in [
        (as_a_process, ("levels", "NoSuchMaze"), "unknown maze 'NoSuchMaze'"),
        (partial(in_process, capsys), ("train", "--preset", "huge"), "unknown preset 'huge'"),
        (partial(in_process, capsys), ("frobnicate",), "unknown command"),
    ]:
        result = start(*args)
        assert result.returncode == 2, args
        assert expected in result.stderr.splitlines()[0]
    bad = tmp_path / "bad.txt"
    bad.write_text("..G\n>x.\n")
    result = in_process(capsys, "levels", str(bad))
    assert result.returncode == 2 and "row 2, column 2" in result.stderr


def test_help_and_bench(capsys):
    assert "train" in in_process(capsys, "--help").stdout
    assert "--ppo.learning-rate" in in_process(capsys, "train", "--help").stdout
    result = in_process(capsys, "bench", "--what", "env")
    assert result.returncode == 0, result.stderr
    assert "machine:" in result.stdout and "steps/s" in result.stdout
