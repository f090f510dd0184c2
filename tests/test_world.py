"""The world interface: each world's example observation has exactly the shapes and dtypes of
its real observations, its spaces say what the networks read and emit, and the maze describes a
batch of levels by hand-checkable numbers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zone.envs.base import Box, Discrete, add_batch_axes, with_new_episodes
from zone.envs.maze.editor import Editor
from zone.envs.maze.env import NUM_ACTIONS, Maze
from zone.envs.maze.level import Level


def _same_structure(a, b):
    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    assert ta == tb
    for x, y in zip(la, lb):
        assert x.shape == y.shape and x.dtype == y.dtype


def test_maze_example_observation_and_spaces():
    env = Maze(view_size=5)
    level = Level.from_str("..#\n>.G\n...")
    obs, _ = env.reset_to_level(jax.random.PRNGKey(0), level)
    _same_structure(env.example_observation(), obs)
    assert env.action_space == Discrete(NUM_ACTIONS)
    assert env.observation_space.image == Box((5, 5, 3), 0, 255)
    assert env.observation_space.agent_dir == Discrete(4)


def test_editor_example_observation_and_spaces():
    editor = Editor(height=4, width=6, num_walls=3, noise_dim=7)
    obs, _ = editor.reset(jax.random.PRNGKey(0))
    _same_structure(editor.example_observation(), obs)
    assert editor.action_space == Discrete(24)
    assert editor.observation_space.image.shape == obs.image.shape
    assert editor.observation_space.time == Discrete(editor.num_steps + 1)


def test_add_batch_axes():
    obs = add_batch_axes(Maze().example_observation(), 1, 3)
    assert obs.image.shape == (1, 3, 5, 5, 3) and obs.agent_dir.shape == (1, 3)


def test_maze_task_metrics_by_hand():
    solvable = Level.from_str("..#\n>.G\n...")          # 1 wall of 9, path of 2 cells
    walled_in = Level.from_str(">#G\n##.\n...")         # 3 walls, the goal out of reach
    levels = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), solvable, walled_in)
    # Compiled, as the loop calls it (one program, not each operation's own).
    task_metrics = jax.jit(Maze().task_metrics)
    metrics = task_metrics(levels)
    assert float(metrics["wall_fraction"]) == pytest.approx(4 / 18)
    assert float(metrics["solvable_fraction"]) == 0.5
    from zone.envs.maze.solver import solve
    assert float(metrics["shortest_path"]) == float(solve(solvable).path_length)
    only_walled = jax.tree_util.tree_map(lambda x: x[1:], levels)
    assert np.isnan(float(task_metrics(only_walled)["shortest_path"]))


def test_a_world_step_ends_an_episode_in_place_and_the_replay_wrapper_starts_the_next():
    env = Maze(max_steps=9)
    level = Level.from_str(">G.\n...")
    _, state = env.reset_to_level(jax.random.PRNGKey(0), level)
    forward = jnp.int32(2)
    _, bare, reward, done, info = env.step(jax.random.PRNGKey(1), state, forward)
    assert bool(done) and bool(info["solved"]) and float(reward) > 0
    assert tuple(np.asarray(bare.agent_pos)) == (1, 0) and int(bare.time) == 1  # on the goal

    obs, replayed, reward_again, done_again, _ = with_new_episodes(env)(
        jax.random.PRNGKey(1), state, forward)
    assert float(reward_again) == float(reward) and bool(done_again)
    assert tuple(np.asarray(replayed.agent_pos)) == (0, 0) and int(replayed.time) == 0
    start_obs, _ = env.reset_to_level(jax.random.PRNGKey(2), level)
    np.testing.assert_array_equal(obs.image, start_obs.image)


def test_equal_maze_settings_are_one_static_world():
    assert Maze(max_steps=7, view_size=5) == Maze(max_steps=7, view_size=5)
    assert hash(Maze(max_steps=7)) == hash(Maze(max_steps=7))
    assert Maze(max_steps=7) != Maze(max_steps=8)
