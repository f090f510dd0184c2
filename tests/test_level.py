"""Level text format (from_str / to_str), its error messages, and Level.validate."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from zone.envs.maze.level import Level, index, stack

LEVEL_TEXTS = [
    "G>",
    "#.G\n>.#",
    ".....\n.###.\n.#G#.\n.#.#.\n^....",
    "v..#\n.#.#\n...G",
    "G...<",
    "#G#\n...\n#^#\n...",
]


@pytest.mark.parametrize("text", LEVEL_TEXTS)
def test_round_trip_text(text):
    level = Level.from_str(text)
    assert level.to_str() == text
    again = Level.from_str(level.to_str())
    for a, b in zip(jax.tree_util.tree_leaves(level), jax.tree_util.tree_leaves(again)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_from_str_fields_match_hand_reading():
    level = Level.from_str("#.G\n>.#")
    assert level.height == 2 and level.width == 3
    np.testing.assert_array_equal(
        np.asarray(level.wall_map), [[True, False, False], [False, False, True]]
    )
    assert tuple(int(v) for v in level.goal_pos) == (2, 0)
    assert tuple(int(v) for v in level.agent_pos) == (0, 1)
    assert int(level.agent_dir) == 0
    assert level.wall_map.dtype == np.bool_
    assert level.goal_pos.dtype == np.int32 and level.agent_pos.dtype == np.int32
    assert level.agent_dir.dtype == np.int32


@pytest.mark.parametrize("char, direction", [(">", 0), ("v", 1), ("<", 2), ("^", 3)])
def test_all_four_directions(char, direction):
    text = f"...\n.{char}.\n..G"
    level = Level.from_str(text)
    assert int(level.agent_dir) == direction
    assert tuple(int(v) for v in level.agent_pos) == (1, 1)
    assert level.to_str() == text
    # Built by hand, not parsed: to_str must write the same character.
    made = Level.create(np.zeros((3, 3), bool), (2, 2), (1, 1), direction)
    assert made.to_str() == text


def test_surrounding_newlines_and_spaces_are_ignored():
    level = Level.from_str("\n  #G\n  >.  \n")
    assert level.to_str() == "#G\n>."


def test_to_str_of_editor_style_level_round_trips():
    rng = np.random.default_rng(3)
    for _ in range(10):
        walls = rng.random((6, 9)) < 0.4
        cells = rng.choice(6 * 9, size=2, replace=False)
        goal, agent = (cells[0] % 9, cells[0] // 9), (cells[1] % 9, cells[1] // 9)
        walls[goal[1], goal[0]] = walls[agent[1], agent[0]] = False
        level = Level.create(walls, goal, agent, int(rng.integers(0, 4)))
        back = Level.from_str(level.to_str())
        np.testing.assert_array_equal(np.asarray(back.wall_map), walls)
        assert tuple(int(v) for v in back.goal_pos) == goal
        assert tuple(int(v) for v in back.agent_pos) == agent
        assert int(back.agent_dir) == int(level.agent_dir)


def test_to_str_rejects_a_batch():
    batch = stack([Level.from_str("G>"), Level.from_str(">G")])
    with pytest.raises(ValueError, match="one level"):
        batch.to_str()
    assert index(batch, 1).to_str() == ">G"


@pytest.mark.parametrize(
    "text, pattern",
    [
        ("..G\n.>\n...", r"row 2 has 2 characters, row 1 has 3"),
        ("..G\n.>.\n....", r"row 3 has 4 characters, row 1 has 3"),
        ("..G\n.x.\n>..", r"unknown character 'x' at row 2, column 2"),
        ("..G\n...\n>.@", r"unknown character '@' at row 3, column 3"),
        ("...\n.>.\n...", r"no goal"),
        ("G..\n.>.\n..G", r"second goal at row 3, column 3 \(the first is at row 1, column 1\)"),
        (".G.\n...\n...", r"no agent"),
        (".G>\n...\n^..", r"second agent at row 3, column 1 \(the first is at row 1, column 3\)"),
        ("", r"empty"),
        ("\n\n", r"empty"),
        ("   \n  ", r"empty"),
    ],
)
def test_from_str_errors(text, pattern):
    with pytest.raises(ValueError, match=pattern):
        Level.from_str(text)


def _level(goal=(2, 0), agent=(0, 1), direction=0):
    walls = np.array([[False, True, False], [False, False, False]])
    return Level.create(walls, goal, agent, direction)


def test_validate_accepts_a_playable_level():
    _level().validate()
    Level.from_str(LEVEL_TEXTS[2]).validate()


@pytest.mark.parametrize(
    "kwargs, pattern",
    [
        ({"goal": (3, 0)}, r"goal at \(x=3, y=0\) is outside the 3x2 interior"),
        ({"goal": (0, -1)}, r"goal at \(x=0, y=-1\) is outside"),
        ({"agent": (0, 2)}, r"agent at \(x=0, y=2\) is outside the 3x2 interior"),
        ({"goal": (1, 0)}, r"goal at \(x=1, y=0\) stands on a wall"),
        ({"agent": (1, 0)}, r"agent at \(x=1, y=0\) stands on a wall"),
        ({"goal": (0, 1)}, r"agent starts on the goal"),
        ({"direction": 4}, r"direction 4 is not in 0..3"),
        ({"direction": -1}, r"direction -1 is not in 0..3"),
    ],
)
def test_validate_errors(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        _level(**kwargs).validate()
