"""Held-out maze families (prefabs) and the pictures (render)."""

from __future__ import annotations

import collections
import json
from importlib import resources

import imageio.v3 as iio
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from tiers import sampled

from zone.envs.maze import prefabs, render
from zone.envs.maze.env import Maze
from zone.envs.maze.level import Level, index, stack
from zone.envs.maze.solver import solve

STEPS = ((1, 0), (0, 1), (-1, 0), (0, -1))
solve_batch = jax.jit(jax.vmap(solve))


def packaged_entries() -> list[dict]:
    text = resources.files("zone.envs.maze").joinpath("data/transfer_mazes.json").read_text()
    return json.loads(text)["mazes"]


def entry_for(name: str) -> dict | None:
    for entry in packaged_entries():
        if name == entry["name"] or name in entry.get("aliases", []):
            return entry
    return None


def sample_many(family, count: int, seed: int = 0) -> Level:
    keys = jax.random.split(jax.random.PRNGKey(seed), count)
    return jax.jit(jax.vmap(family.sample))(keys)


def free_cells(walls: np.ndarray) -> set:
    return {(int(x), int(y)) for y, x in zip(*np.nonzero(~walls))}


def reachable_from(walls: np.ndarray, start) -> set:
    h, w = walls.shape
    seen = {start}
    queue = collections.deque([start])
    while queue:
        x, y = queue.popleft()
        for dx, dy in STEPS:
            n = (x + dx, y + dy)
            if 0 <= n[0] < w and 0 <= n[1] < h and not walls[n[1], n[0]] and n not in seen:
                seen.add(n)
                queue.append(n)
    return seen


# ---- Every family ---------------------------------------------------------------------------


def test_names_cover_json_and_procedural():
    names = prefabs.names()
    for entry in packaged_entries():
        assert entry["name"] in names
        for alias in entry.get("aliases", []):
            assert alias in names
    for name in ["FourRooms", "PerfectMaze11", "PerfectMaze21",
                 "TrivialMaze", "TrivialMaze2", "TrivialMaze3"]:
        assert name in names
    assert len(names) == len(set(names))


@pytest.mark.parametrize("name", sampled(prefabs.names(), 8))
def test_family_samples_playable_levels(name):
    family = prefabs.get(name)
    assert family.name == (entry_for(name)["name"] if entry_for(name) else name)
    count = 12
    levels = sample_many(family, count, seed=len(name))
    assert levels.wall_map.shape == (count, family.height, family.width)
    solutions = solve_batch(levels)
    for i in range(count):
        level = index(levels, i)
        walls = np.asarray(level.wall_map)
        goal = tuple(int(v) for v in level.goal_pos)
        agent = tuple(int(v) for v in level.agent_pos)
        free = free_cells(walls)
        assert goal in free and agent in free and goal != agent, (i, goal, agent)
        assert 0 <= int(level.agent_dir) < 4
        level.validate()
        assert goal in reachable_from(walls, agent), f"sample {i} unsolvable by BFS"
        assert bool(solutions.solvable[i]), f"sample {i} unsolvable by the solver"


@pytest.mark.parametrize("entry", sampled(packaged_entries(), 4, ids=lambda e: e["name"]))
def test_fixed_maze_matches_packaged_json(entry):
    walls = np.array([[c == "#" for c in row] for row in entry["interior"]])
    assert walls.shape == (entry["size"] - 2, entry["size"] - 2)
    start = (entry["start"][0] - 1, entry["start"][1] - 1)
    if "goal" in entry:
        goals = {(entry["goal"][0] - 1, entry["goal"][1] - 1)}
    else:
        goals = {(x - 1, y - 1) for x in entry["goal_choices"]["x"]
                 for y in entry["goal_choices"]["y"]}
    family = prefabs.get(entry["name"])
    assert (family.height, family.width) == walls.shape
    assert family.max_steps == entry["max_steps"] == prefabs.held_out_max_steps(entry["size"])

    levels = sample_many(family, 200, seed=3)
    seen_goals, seen_dirs = set(), set()
    for i in range(200):
        np.testing.assert_array_equal(np.asarray(levels.wall_map[i]), walls)
        assert tuple(int(v) for v in levels.agent_pos[i]) == start
        seen_goals.add(tuple(int(v) for v in levels.goal_pos[i]))
        seen_dirs.add(int(levels.agent_dir[i]))
    # The direction is uniform over four; the corridors' goal over its choices (at most 16).
    assert seen_dirs == {0, 1, 2, 3}
    assert seen_goals == goals


ALIASES = [(alias, e["name"]) for e in packaged_entries() for alias in e.get("aliases", [])]


def test_expected_aliases_are_packaged():
    assert ("StandardMaze", "Maze") in ALIASES
    assert ("SixteenRooms2", "SixteenRoomsFewerDoors") in ALIASES


@pytest.mark.parametrize("alias, main", ALIASES)
def test_alias_is_the_same_maze(alias, main):
    a, b = prefabs.get(alias), prefabs.get(main)
    assert (a.height, a.width, a.max_steps) == (b.height, b.width, b.max_steps)
    for k in range(5):
        la, lb = a.sample(jax.random.PRNGKey(k)), b.sample(jax.random.PRNGKey(k))
        for x, y in zip(jax.tree_util.tree_leaves(la), jax.tree_util.tree_leaves(lb)):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_unknown_name_raises():
    with pytest.raises(ValueError, match="unknown maze 'Nope'"):
        prefabs.get("Nope")


@pytest.mark.parametrize("name", ["PerfectMaze4", "PerfectMaze3", "PerfectMaze10"])
def test_perfect_maze_rejects_bad_sizes(name):
    with pytest.raises(ValueError, match="odd"):
        prefabs.get(name)


# ---- FourRooms --------------------------------------------------------------------------------


def test_four_rooms_layout():
    family = prefabs.get("FourRooms")
    assert (family.height + 2, family.width + 2) == (19, 19)
    assert family.max_steps == 100
    n, mid = 17, 8
    levels = sample_many(family, 30, seed=4)
    doors_seen = collections.defaultdict(set)
    for i in range(30):
        walls = np.asarray(levels.wall_map[i])
        off_cross = np.ones((n, n), bool)
        off_cross[mid, :] = off_cross[:, mid] = False
        assert not walls[off_cross].any(), "walls off the middle row/column"
        assert walls[mid, mid]
        segments = {
            "row-left": walls[mid, :mid], "row-right": walls[mid, mid + 1:],
            "col-top": walls[:mid, mid], "col-bottom": walls[mid + 1:, mid],
        }
        for label, segment in segments.items():
            assert segment.size == 8
            gaps = np.flatnonzero(~segment)
            assert gaps.size == 1, (i, label, gaps)
            doors_seen[label].add(int(gaps[0]))
    # The doors move between samples.
    assert all(len(positions) > 1 for positions in doors_seen.values())


# ---- PerfectMaze ------------------------------------------------------------------------------


@pytest.mark.parametrize("size", sampled([11, 21, 15], 1))
def test_perfect_maze_is_a_spanning_tree(size):
    family = prefabs.get(f"PerfectMaze{size}")
    n = size - 2
    assert (family.height, family.width) == (n, n)
    assert family.max_steps == 2 * size * size
    corners = {(0, 0), (n - 1, 0), (0, n - 1), (n - 1, n - 1)}
    levels = sample_many(family, 6, seed=size)
    distinct_layouts = set()
    for i in range(6):
        walls = np.asarray(levels.wall_map[i])
        distinct_layouts.add(walls.tobytes())
        start = tuple(int(v) for v in levels.agent_pos[i])
        goal = tuple(int(v) for v in levels.goal_pos[i])
        assert start in corners and goal in corners and start != goal
        free = free_cells(walls)
        assert reachable_from(walls, start) == free
        pairs = int((~walls[:, 1:] & ~walls[:, :-1]).sum() + (~walls[1:, :] & ~walls[:-1, :]).sum())
        assert pairs == len(free) - 1, "a cycle (or a gap) in the maze"
        # Rooms on the even cells are all open; the odd-odd cells are pillars.
        assert not walls[::2, ::2].any()
        assert walls[1::2, 1::2].all()
    assert len(distinct_layouts) > 1


# ---- TrivialMaze ------------------------------------------------------------------------------


@pytest.mark.parametrize("name, text", [
    ("TrivialMaze", "...\n.#.\n>#G"),
    ("TrivialMaze2", ".....\n.....\n..#..\n..#..\n>.#.G"),
    ("TrivialMaze3", ".......\n.......\n.......\n...#...\n...#...\n...#...\n>..#..G"),
])
def test_trivial_maze(name, text):
    family = prefabs.get(name)
    n = len(text.split("\n"))
    assert (family.height, family.width) == (n, n)
    assert family.max_steps == 2 * (n + 2) ** 2
    for k in range(3):
        assert family.sample(jax.random.PRNGKey(k)).to_str() == text


# ---- Render -----------------------------------------------------------------------------------


def _tile(image, x, y, tile=16):
    """The pixels of full-grid cell (x, y), without its top row and left column (grid lines)."""
    return image[y * tile + 1:(y + 1) * tile, x * tile + 1:(x + 1) * tile]


def _is_red(pixels):
    return (pixels[..., 0] > 200) & (pixels[..., 1] < 60) & (pixels[..., 2] < 60)


def check_picture(image, walls, goal, agent, tile=16):
    h, w = walls.shape
    assert image.dtype == np.uint8
    assert image.shape == ((h + 2) * tile, (w + 2) * tile, 3)
    full = np.pad(walls, 1, constant_values=True)
    for y in range(h + 2):
        for x in range(w + 2):
            cell = (x - 1, y - 1)
            whole = image[y * tile:(y + 1) * tile, x * tile:(x + 1) * tile].astype(int)
            inner = _tile(image, x, y, tile).astype(int)
            if cell == agent:
                assert _is_red(whole).any(), "no red in the agent's tile"
                continue
            assert not _is_red(whole).any(), f"red outside the agent's tile at {cell}"
            if full[y, x]:
                r, g, b = whole[..., 0], whole[..., 1], whole[..., 2]
                assert (r == g).all() and (g == b).all() and (r > 60).all() and (r < 200).all(), \
                    f"wall tile {cell} not grey"
            elif cell == goal:
                assert (inner[..., 1] > 150).all() and (inner[..., 0] < 60).all() \
                    and (inner[..., 2] < 60).all(), "goal tile not green"
            else:
                assert (inner.max(axis=-1) < 60).all(), f"floor tile {cell} not dark"
            if not full[y, x]:
                # Open tiles carry MiniGrid-style grid lines: a dim grey top row and left column.
                lines = np.concatenate([whole[0], whole[:, 0]])
                assert (lines[:, 0] == lines[:, 1]).all() and (lines[:, 1] == lines[:, 2]).all() \
                    and (lines[:, 0] > 20).all() and (lines[:, 0] < 90).all(), \
                    f"no grid line on open tile {cell}"


RENDER_NAMES = ["Maze", "MiniMaze", "MediumMaze", "TrivialMaze2", "PerfectMaze11",
                "FourRooms", "LargeCorridor", "PerfectMaze21"]


@pytest.mark.parametrize("name", RENDER_NAMES)
def test_render_level(name):
    level = prefabs.get(name).sample(jax.random.PRNGKey(1))
    image = render.render_level(level)
    check_picture(image, np.asarray(level.wall_map), tuple(int(v) for v in level.goal_pos),
                  tuple(int(v) for v in level.agent_pos))


@pytest.mark.parametrize("direction", range(4))
def test_agent_triangle_points_where_it_faces(direction):
    level = Level.create(np.zeros((3, 3), bool), (0, 0), (1, 1), direction)
    image = render.render_level(level)
    red = _is_red(image[32:48, 32:48])
    left, right = red[:, :8].sum(), red[:, 8:].sum()
    top, bottom = red[:8, :].sum(), red[8:, :].sum()
    # The broad base sits opposite the tip: a right-pointing triangle has more red on its left.
    if direction == 0:
        assert left > right and top == bottom
    elif direction == 2:
        assert right > left and top == bottom
    elif direction == 1:
        assert top > bottom and left == right
    else:
        assert bottom > top and left == right


def test_render_state_draws_the_agent_where_it_is():
    level = Level.from_str(">..\n...\n..G")
    env = Maze(max_steps=10)
    _, state = env.reset_to_level(jax.random.PRNGKey(0), level)
    _, state, *_ = env.step(jax.random.PRNGKey(0), state, jnp.int32(2))
    assert tuple(int(v) for v in state.agent_pos) == (1, 0)
    image = render.render_state(state)
    check_picture(image, np.asarray(level.wall_map), (2, 2), (1, 0))


def test_save_png_round_trip(tmp_path):
    level = prefabs.get("Maze").sample(jax.random.PRNGKey(0))
    image = render.render_level(level)
    path = render.save_png(image, tmp_path / "maze.png")
    assert path == tmp_path / "maze.png"
    np.testing.assert_array_equal(iio.imread(path), image)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["maze.png"]


def test_save_gif_round_trip(tmp_path):
    level = Level.from_str(">...\n.#..\n...G")
    env = Maze(max_steps=20)
    _, state = env.reset_to_level(jax.random.PRNGKey(0), level)
    frames = [render.render_state(state)]
    for action in [2, 2, 1, 2, 0]:
        _, state, *_ = env.step(jax.random.PRNGKey(0), state, jnp.int32(action))
        frames.append(render.render_state(state))
    path = render.save_gif(frames, tmp_path / "play.gif", fps=5)
    assert path == tmp_path / "play.gif"
    back = iio.imread(path, index=None)
    assert back.shape[0] == len(frames)
    assert back.shape[1:3] == frames[0].shape[:2]
    for got, want in zip(back, frames):
        got = got[..., :3].astype(int)
        assert np.abs(got - want.astype(int)).mean() < 2.0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["play.gif"]


@pytest.mark.parametrize("name", ["MiniMaze", "Maze"])
def test_level_grid(name):
    family = prefabs.get(name)
    levels = stack([family.sample(jax.random.PRNGKey(k)) for k in range(10)])
    tile, gap = 8, 4
    canvas = render.level_grid(levels, columns=4)
    h, w = (family.height + 2) * tile, (family.width + 2) * tile
    assert canvas.dtype == np.uint8
    assert canvas.shape == (3 * h + 2 * gap, 4 * w + 3 * gap, 3)
    for i in range(10):
        r, c = divmod(i, 4)
        sub = canvas[r * (h + gap): r * (h + gap) + h, c * (w + gap): c * (w + gap) + w]
        level = index(levels, i)
        check_picture(sub, np.asarray(level.wall_map), tuple(int(v) for v in level.goal_pos),
                      tuple(int(v) for v in level.agent_pos), tile=tile)
    # The two unused slots of the last row are background.
    assert (canvas[2 * (h + gap):, 2 * (w + gap):] == 255).all()


# -- JaxUED's evaluation protocol ---------------------------------------------------------------

# JaxUED's maze scripts evaluate on these prefabs (examples/maze_plr.py's --eval_levels).
JAXUED_EVAL_MAZES = ("SixteenRooms", "SixteenRooms2", "Labyrinth", "LabyrinthFlipped", "Labyrinth2",
                     "StandardMaze", "StandardMaze2", "StandardMaze3")


@pytest.mark.parametrize("name", JAXUED_EVAL_MAZES)
def test_the_fixed_direction_protocol_is_jaxueds_prefab(name):
    level_module = pytest.importorskip("jaxued.environments.maze.level")
    theirs = level_module.Level.from_str(level_module.prefabs[name])
    family = prefabs.held_out(name, "maze")
    for seed in range(3):
        ours = family.sample(jax.random.PRNGKey(seed))
        np.testing.assert_array_equal(np.asarray(ours.wall_map), np.asarray(theirs.wall_map))
        np.testing.assert_array_equal(np.asarray(ours.goal_pos), np.asarray(theirs.goal_pos))
        np.testing.assert_array_equal(np.asarray(ours.agent_pos), np.asarray(theirs.agent_pos))
        assert int(ours.agent_dir) == int(theirs.agent_dir)


def test_the_protocols_limit_and_directions():
    assert prefabs.held_out("Labyrinth").max_steps == 450
    assert prefabs.held_out("Labyrinth", "maze", 250).max_steps == 250
    drawn = {int(prefabs.held_out("Labyrinth").sample(jax.random.PRNGKey(s)).agent_dir)
             for s in range(20)}
    assert drawn == {0, 1, 2, 3}   # random by default, as the PAIRED line evaluates
    with pytest.raises(ValueError, match="records no start direction; those that do: .*Labyrinth"):
        prefabs.held_out("FourRooms", "maze")
    with pytest.raises(ValueError, match="start direction 'up'"):
        prefabs.held_out("Labyrinth", "up")


def test_a_maze_without_a_direction_under_the_fixed_protocol_is_refused_in_one_line():
    from zone.run import validate
    from zone.run.config import preset, replace_nested
    with pytest.raises(validate.ConfigValueError) as refused:
        replace_nested(preset("cpu"), {"eval": {"start_direction": "maze",
                                                "mazes": ("Labyrinth", "MiniMaze")}})
    message = str(refused.value)
    assert "\n" not in message and "--eval.start-direction" in message and "MiniMaze" in message
