"""Cross-check of the JAX maze against Farama MiniGrid, driven side by side.

The oracle is a ``MiniGridEnv`` subclass that lays out a zone ``Level`` in its ``_gen_grid``:
a full grid of side (H+2, W+2) with a wall border, interior walls at (x+1, y+1), the goal at
goal+1 and the agent at its start +1. Both worlds get the same uniformly random actions, and
every step must agree on agent position and direction, the full (5, 5, 3) observation, the
reward and the episode end. Zone's step runs inside the episode-replay wrapper that rollouts
use (``with_new_episodes``), which replays the level after an episode ends and returns the new
episode's first observation; the oracle is reset by hand at that point and its reset
observation is what zone's done-step observation must equal.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from minigrid.core.grid import Grid
from minigrid.core.mission import MissionSpace
from minigrid.core.world_object import Goal, Wall
from minigrid.minigrid_env import MiniGridEnv
from tiers import sampled

from zone.envs.base import with_new_episodes
from zone.envs.maze import prefabs
from zone.envs.maze.editor import Editor
from zone.envs.maze.env import Maze
from zone.envs.maze.level import Level, index

VIEW = 5
NUM_ACTIONS = 7


class LevelOracle(MiniGridEnv):
    """MiniGrid playing one fixed zone level; every reset lays the same level out again."""

    def __init__(self, level: Level, max_steps: int):
        self.walls = np.asarray(level.wall_map, dtype=bool)
        self.goal = tuple(int(v) for v in np.asarray(level.goal_pos))
        self.start = tuple(int(v) for v in np.asarray(level.agent_pos))
        self.start_dir = int(np.asarray(level.agent_dir))
        h, w = self.walls.shape
        super().__init__(
            mission_space=MissionSpace(mission_func=lambda: "reach the goal"),
            width=w + 2,
            height=h + 2,
            max_steps=max_steps,
            see_through_walls=True,
            agent_view_size=VIEW,
        )

    def _gen_grid(self, width, height):
        self.grid = Grid(width, height)
        self.grid.wall_rect(0, 0, width, height)
        for y, x in zip(*np.nonzero(self.walls)):
            self.grid.set(int(x) + 1, int(y) + 1, Wall())
        self.grid.set(self.goal[0] + 1, self.goal[1] + 1, Goal())
        self.agent_pos = (self.start[0] + 1, self.start[1] + 1)
        self.agent_dir = self.start_dir


_ZONE_FNS: dict = {}


def zone_fns(height: int, width: int, max_steps: int):
    """(jitted step, jitted reset_to_level), built once per level shape and episode limit."""
    key = (height, width, max_steps)
    if key not in _ZONE_FNS:
        env = Maze(max_steps=max_steps, view_size=VIEW)
        _ZONE_FNS[key] = (jax.jit(with_new_episodes(env)), jax.jit(env.reset_to_level))
    return _ZONE_FNS[key]


def assert_same_view(zone_obs, zone_state, oracle: LevelOracle, mg_obs, where: str):
    zone_pos = tuple(int(v) + 1 for v in np.asarray(zone_state.agent_pos))
    assert zone_pos == tuple(int(v) for v in oracle.agent_pos), f"{where}: agent position"
    assert int(zone_state.agent_dir) == int(oracle.agent_dir), f"{where}: agent direction"
    assert int(zone_obs.agent_dir) == int(mg_obs["direction"]), f"{where}: observed direction"
    image = np.asarray(zone_obs.image)
    assert image.shape == (VIEW, VIEW, 3) and image.dtype == np.uint8, where
    np.testing.assert_array_equal(image, mg_obs["image"], err_msg=f"{where}: observation")


def play_side_by_side(level: Level, max_steps: int, actions: np.ndarray) -> dict:
    """Plays ``actions`` in both worlds, asserting agreement after every step.

    Returns counts of episodes that ended on the goal ("solved") and by the time limit
    ("truncated"), so callers can require that their case exercised those paths.
    """
    level = jax.tree_util.tree_map(jnp.asarray, level)
    h, w = level.wall_map.shape
    step, reset = zone_fns(h, w, max_steps)
    key = jax.random.PRNGKey(0)

    oracle = LevelOracle(level, max_steps)
    mg_obs, _ = oracle.reset(seed=0)
    obs, state = reset(key, level)
    assert_same_view(obs, state, oracle, mg_obs, "reset")

    counts = {"solved": 0, "truncated": 0}
    t = 0  # steps taken in the current episode, counted here independently of both worlds
    for i, action in enumerate(actions):
        where = f"step {i} (action {int(action)}, episode step {t + 1})"
        obs, state, reward, done, info = step(key, state, jnp.int32(action))
        mg_obs, mg_reward, terminated, truncated, _ = oracle.step(int(action))
        t += 1

        assert np.asarray(reward).dtype == np.float32, where
        assert bool(done) == bool(terminated or truncated), f"{where}: done"
        assert bool(info["solved"]) == bool(terminated), f"{where}: solved"
        assert bool(info["truncated"]) == bool(truncated and not terminated), f"{where}: truncated"
        assert float(reward) == pytest.approx(float(mg_reward), abs=1e-6), f"{where}: reward"
        expected = 1.0 - 0.9 * t / max_steps if terminated else 0.0
        assert float(reward) == pytest.approx(expected, abs=1e-6), f"{where}: reward formula"

        if terminated or truncated:
            counts["solved" if terminated else "truncated"] += 1
            mg_obs, _ = oracle.reset()
            t = 0
            assert int(state.time) == 0, where
            assert_same_view(obs, state, oracle, mg_obs, f"{where}: replay")
        else:
            assert int(state.time) == t, where
            assert_same_view(obs, state, oracle, mg_obs, where)
    return counts


def random_actions(seed: int, n: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, NUM_ACTIONS, size=n)


FIXED_NAMES = [
    n for n in prefabs.names()
    if not n.startswith(("PerfectMaze", "FourRooms", "Trivial"))
]
PROCEDURAL_NAMES = ["FourRooms", "PerfectMaze11", "PerfectMaze21", "PerfectMaze23",
                    "TrivialMaze", "TrivialMaze2", "TrivialMaze3"]


def test_fixed_names_cover_the_transfer_set():
    # Guards the parametrisation below against silently testing nothing.
    for name in ["Maze", "Maze2", "Maze3", "SmallCorridor", "LargeCorridor", "Labyrinth",
                 "Labyrinth2", "SixteenRooms", "MiniMaze", "MediumMaze"]:
        assert name in FIXED_NAMES


@pytest.mark.parametrize("name", sampled(FIXED_NAMES, 5))
def test_transfer_maze(name):
    family = prefabs.get(name)
    seed = FIXED_NAMES.index(name)
    level = family.sample(jax.random.PRNGKey(seed))
    assert level.wall_map.shape == (family.height, family.width)
    play_side_by_side(level, family.max_steps, random_actions(seed, 400))
    # The same maze with a short limit, from another start direction/goal, to cut episodes.
    level = family.sample(jax.random.PRNGKey(1000 + seed))
    counts = play_side_by_side(level, 25, random_actions(1000 + seed, 300))
    assert counts["truncated"] >= 5


@pytest.mark.parametrize("name", sampled(PROCEDURAL_NAMES, 3))
def test_procedural_maze(name):
    family = prefabs.get(name)
    seed = 50 + PROCEDURAL_NAMES.index(name)
    for k in range(2):
        level = family.sample(jax.random.PRNGKey(seed * 10 + k))
        assert level.wall_map.shape == (family.height, family.width)
        max_steps = family.max_steps if k == 0 else 30
        play_side_by_side(level, max_steps, random_actions(seed * 10 + k, 400))


def _editor_levels(height, width, num_walls, count, seed):
    editor = Editor(height, width, num_walls=num_walls)
    keys = jax.random.split(jax.random.PRNGKey(seed), 2 * count)
    cells = jax.vmap(
        lambda k: jax.random.randint(k, (editor.num_steps,), 0, height * width)
    )(keys[count:])
    return jax.jit(jax.vmap(editor.build))(keys[:count], cells)


def test_random_editor_levels_13x13():
    levels = _editor_levels(13, 13, 50, 24, seed=7)
    totals = {"solved": 0, "truncated": 0}
    for i in range(24):
        level = index(levels, i)
        max_steps = 250 if i % 2 == 0 else 30
        counts = play_side_by_side(level, max_steps, random_actions(200 + i, 400))
        for k in totals:
            totals[k] += counts[k]
    assert totals["truncated"] >= 100


@pytest.mark.parametrize("size", [19, 21])
def test_random_editor_levels_large(size):
    levels = _editor_levels(size, size, 3 * size * size // 10, 2, seed=size)
    for i in range(2):
        level = index(levels, i)
        play_side_by_side(level, 2 * (size + 2) ** 2 if i == 0 else 40,
                          random_actions(300 + size + i, 400))


def test_tiny_open_level_reaches_goal_often():
    level = Level.from_str(".G.\n.>.\n...")
    counts = play_side_by_side(level, 40, random_actions(12, 600))
    assert counts["solved"] >= 4
    # A one-cell corridor: the goal is right ahead or behind.
    counts = play_side_by_side(Level.from_str("G<."), 20, random_actions(12, 600))
    assert counts["solved"] >= 10


@pytest.mark.parametrize("max_steps", [10, 50, 7])
def test_terminating_sequence_reward(max_steps):
    level = Level.from_str("#..#\n>..G\n....")
    # Pickup, drop, toggle and done change nothing but count; then three moves reach the goal.
    actions = [3, 4, 5, 6, 2, 2, 2]
    step, reset = zone_fns(3, 4, max_steps)
    oracle = LevelOracle(level, max_steps)
    oracle.reset(seed=0)
    obs, state = reset(jax.random.PRNGKey(0), level)
    for t, action in enumerate(actions, start=1):
        obs, state, reward, done, info = step(jax.random.PRNGKey(0), state, jnp.int32(action))
        _, mg_reward, terminated, truncated, _ = oracle.step(action)
        assert bool(done) == (terminated or truncated)
        assert float(reward) == pytest.approx(float(mg_reward), abs=1e-6)
        if t < len(actions):
            assert not bool(done) and float(reward) == 0.0
    assert terminated and bool(info["solved"])
    assert float(reward) == pytest.approx(1.0 - 0.9 * 7 / max_steps, abs=1e-6)
    assert float(mg_reward) == pytest.approx(1.0 - 0.9 * 7 / max_steps, abs=1e-12)
    # Episode replay put the agent back on the start.
    assert tuple(int(v) for v in state.agent_pos) == (0, 1) and int(state.agent_dir) == 0
