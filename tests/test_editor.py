"""The level editor (PAIRED's GoalLast episode): each placement rule, the observation the teacher
sees, the env-style interface, and batching, each against hand-worked expectations."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zone.envs.maze.editor import (AGENT, RED, UNPLACED, Editor, EditorObservation, EditorState,
                                   to_level)
from zone.envs.maze.level import DIRECTION_CHARS, Level

# A non-square interior, so a swapped x/y or a transposed image cannot pass.
H, W, NUM_WALLS, NOISE = 4, 6, 3, 5
BORDER, EMPTY_CELL, WALL_CELL, GOAL_CELL = (2, 5, 0), (1, 0, 0), (2, 5, 0), (8, 1, 0)


@pytest.fixture(scope="module")
def editor():
    return Editor(height=H, width=W, num_walls=NUM_WALLS, noise_dim=NOISE)


def xy(cell):
    """Hand rule: cell index -> (x, y) with cells numbered x + y * width."""
    return cell % W, cell // W


def oracle(cells, num_walls=NUM_WALLS):
    """GoalLast by hand, in plain Python: the wall set, the goal and the agent (None when the
    agent's cell is the goal, where the rule picks a random free cell)."""
    walls, goal, agent = set(), None, None
    for t, cell in enumerate(cells):
        pos = xy(cell)
        if t < num_walls:
            walls.add(pos)
        elif t == num_walls:
            walls.discard(pos)
            goal = pos
        else:
            walls.discard(pos)
            agent = None if pos == goal else pos
    wall_map = np.zeros((H, W), bool)
    for x, y in walls:
        wall_map[y, x] = True
    return wall_map, goal, agent


def walls_of(state):
    return np.asarray(state.wall_map)


def pos(a):
    return tuple(int(v) for v in np.asarray(a))


def play(editor, cells, key=jax.random.PRNGKey(0)):
    """Drives ``place`` by hand, one key per step; returns every intermediate state."""
    start_key, *keys = jax.random.split(key, len(cells) + 1)
    states = [editor.start(start_key)]
    for k, cell in zip(keys, cells):
        states.append(editor.place(k, states[-1], jnp.int32(cell)))
    return states


# -- 1-3: the placement rules ----------------------------------------------------------------


def test_wall_steps_place_walls_at_x_mod_width_y_div_width(editor):
    # 13 -> (1, 2); 4 -> (4, 0); 13 again changes nothing.
    states = play(editor, [13, 4, 13])
    assert walls_of(states[0]).sum() == 0
    expected = np.zeros((H, W), bool)
    expected[2, 1] = True
    np.testing.assert_array_equal(walls_of(states[1]), expected)
    expected[0, 4] = True
    np.testing.assert_array_equal(walls_of(states[2]), expected)
    np.testing.assert_array_equal(walls_of(states[3]), expected)   # occupied cell: no change
    assert walls_of(states[3]).sum() == 2
    assert [int(s.time) for s in states] == [0, 1, 2, 3]
    for s in states:                                               # nothing else placed yet
        assert pos(s.goal_pos) == (UNPLACED, UNPLACED)
        assert pos(s.agent_pos) == (UNPLACED, UNPLACED)


def test_every_cell_index_maps_to_its_own_wall(editor):
    for cell in range(H * W):
        state = editor.place(jax.random.PRNGKey(cell), editor.start(jax.random.PRNGKey(0)),
                             jnp.int32(cell))
        expected = np.zeros((H, W), bool)
        expected[cell // W, cell % W] = True
        np.testing.assert_array_equal(walls_of(state), expected, err_msg=f"cell {cell}")


def test_goal_step_places_goal_and_clears_the_wall_there(editor):
    cells = [7, 8, 20, 8]                 # walls at (1,1), (2,1), (2,3); goal on the wall (2,1)
    states = play(editor, cells)
    before, after = states[NUM_WALLS], states[NUM_WALLS + 1]
    assert walls_of(before)[1, 2] and walls_of(before).sum() == 3
    wall_map, goal, _ = oracle(cells)
    assert goal == (2, 1)
    np.testing.assert_array_equal(walls_of(after), wall_map)
    assert not walls_of(after)[1, 2] and walls_of(after).sum() == 2
    assert pos(after.goal_pos) == (2, 1)
    assert pos(after.agent_pos) == (UNPLACED, UNPLACED)
    assert int(after.time) == NUM_WALLS + 1


def test_goal_step_on_a_free_cell_keeps_every_wall(editor):
    cells = [0, 1, 2, 23]                 # goal at (5, 3), no wall there
    after = play(editor, cells)[-1]
    np.testing.assert_array_equal(walls_of(after), oracle(cells)[0])
    assert walls_of(after).sum() == 3 and pos(after.goal_pos) == (5, 3)


def test_agent_step_places_agent_and_clears_the_wall_there(editor):
    cells = [7, 8, 20, 0, 20]             # agent on the wall (2, 3)
    states = play(editor, cells)
    final = states[-1]
    wall_map, goal, agent = oracle(cells)
    assert agent == (2, 3)
    assert walls_of(states[-2])[3, 2]
    np.testing.assert_array_equal(walls_of(final), wall_map)
    assert not walls_of(final)[3, 2] and walls_of(final).sum() == 2
    assert pos(final.goal_pos) == goal == (0, 0)
    assert pos(final.agent_pos) == (2, 3)
    assert int(final.time) == editor.num_steps


def test_agent_on_the_goal_goes_to_a_random_free_cell(editor):
    cells = [7, 8, 20, 9, 9]              # walls (1,1), (2,1), (2,3); goal (3,1); agent on goal
    before = play(editor, cells[:-1])[-1]
    wall_map, goal, agent = oracle(cells)
    assert agent is None and goal == (3, 1)
    keys = jax.random.split(jax.random.PRNGKey(1), 300)
    finals = jax.vmap(lambda k: editor.place(k, before, jnp.int32(9)))(keys)
    agents = [tuple(p) for p in np.asarray(finals.agent_pos).tolist()]
    free = {(x, y) for y in range(H) for x in range(W) if not wall_map[y, x]} - {goal}
    assert len(free) == H * W - 4
    for a in agents:
        assert a in free, a                       # never on a wall, never on the goal
    assert len(set(agents)) > 1
    assert set(agents) == free                     # uniform over free cells: all of them occur
    np.testing.assert_array_equal(np.asarray(finals.wall_map), np.broadcast_to(wall_map, (300, H, W)))
    assert np.all(np.asarray(finals.goal_pos) == goal)


def test_start_direction_is_in_range_and_varies(editor):
    dirs = np.asarray(jax.vmap(editor.start)(jax.random.split(jax.random.PRNGKey(2), 64)).agent_dir)
    assert dirs.dtype == np.int32
    assert set(dirs.tolist()) == {0, 1, 2, 3}


# -- 5: shapes, dtypes, and the level -------------------------------------------------------------


def test_state_and_build_shapes_and_dtypes(editor):
    state = editor.start(jax.random.PRNGKey(0))
    assert isinstance(state, EditorState)
    assert state.wall_map.shape == (H, W) and state.wall_map.dtype == jnp.bool_
    for field in (state.goal_pos, state.agent_pos):
        assert field.shape == (2,) and field.dtype == jnp.int32
    assert state.agent_dir.shape == () and state.agent_dir.dtype == jnp.int32
    assert state.time.shape == () and state.time.dtype == jnp.int32
    assert int(state.time) == 0
    assert editor.num_steps == NUM_WALLS + 2 and editor.num_cells == H * W

    level = editor.build(jax.random.PRNGKey(3), jnp.array([7, 8, 20, 0, 21]))
    assert isinstance(level, Level)
    assert level.wall_map.shape == (H, W) and level.wall_map.dtype == jnp.bool_
    assert level.goal_pos.shape == (2,) and level.goal_pos.dtype == jnp.int32
    assert level.agent_pos.shape == (2,) and level.agent_pos.dtype == jnp.int32
    assert level.agent_dir.shape == () and level.agent_dir.dtype == jnp.int32


def test_level_text_round_trip(editor):
    cells = [7, 8, 20, 0, 21]    # walls (1,1) (2,1) (2,3); goal (0,0); agent (3,3)
    final = play(editor, cells)[-1]
    level = to_level(final)
    d = DIRECTION_CHARS[int(final.agent_dir)]
    text = level.to_str()
    assert text == "\n".join(["G.....", ".##...", "......", f"..#{d}.."])
    again = Level.from_str(text)
    np.testing.assert_array_equal(np.asarray(again.wall_map), walls_of(final))
    assert pos(again.goal_pos) == (0, 0) == pos(level.goal_pos)
    assert pos(again.agent_pos) == (3, 3) == pos(level.agent_pos)
    assert int(again.agent_dir) == int(level.agent_dir)
    again.validate()


# -- 6: the observation ---------------------------------------------------------------------------


def expected_image(wall_map, goal=None, agent=None, agent_dir=0):
    """The (W + 2, H + 2, 3) MiniGrid encoding by hand, indexed [x, y]."""
    image = np.zeros((W + 2, H + 2, 3), np.uint8)
    for x in range(W + 2):
        for y in range(H + 2):
            if x in (0, W + 1) or y in (0, H + 1):
                image[x, y] = BORDER
            elif wall_map[y - 1, x - 1]:
                image[x, y] = WALL_CELL
            else:
                image[x, y] = EMPTY_CELL
    if goal is not None:
        image[goal[0] + 1, goal[1] + 1] = GOAL_CELL
    if agent is not None:
        image[agent[0] + 1, agent[1] + 1] = (AGENT, RED, agent_dir)
    return image


def test_observation_image_through_an_episode(editor):
    cells = [5, 18, 18, 18, 11]     # walls (5,0) (0,3); goal on the wall (0,3); agent (5,1)
    states = play(editor, cells, jax.random.PRNGKey(4))
    for t, state in enumerate(states):
        obs = editor.observe(jax.random.PRNGKey(t), state)
        assert isinstance(obs, EditorObservation)
        assert obs.image.shape == (W + 2, H + 2, 3) and obs.image.dtype == jnp.uint8
        assert int(obs.time) == t
        wall_map, goal, agent = oracle(cells[:t])
        expected = expected_image(wall_map, goal, agent, int(state.agent_dir))
        np.testing.assert_array_equal(np.asarray(obs.image), expected, err_msg=f"after {t} placements")

    image = lambda t: np.asarray(editor.observe(jax.random.PRNGKey(0), states[t]).image)
    # Spot checks by hand: wall (5, 0) is image[6, 1]; (0, 3) is image[1, 4].
    assert tuple(image(1)[6, 1]) == WALL_CELL and tuple(image(1)[1, 4]) == EMPTY_CELL
    assert tuple(image(2)[1, 4]) == WALL_CELL
    assert not (image(3) == GOAL_CELL[0])[..., 0].any()          # no goal before the goal step
    assert tuple(image(4)[1, 4]) == GOAL_CELL                    # goal replaced the wall
    assert tuple(image(5)[6, 2][:2]) == (AGENT, RED)
    assert image(5)[6, 2][2] == int(states[5].agent_dir)


def test_observation_noise(editor):
    obs, state = editor.reset(jax.random.PRNGKey(5))
    obs1, state, *_ = editor.step(jax.random.PRNGKey(6), state, jnp.int32(3))
    obs2, state, *_ = editor.step(jax.random.PRNGKey(7), state, jnp.int32(3))
    for o in (obs, obs1, obs2):
        noise = np.asarray(o.noise)
        assert noise.shape == (NOISE,) and noise.dtype == np.float32
        assert np.all(noise >= 0.0) and np.all(noise < 1.0)
    assert not np.array_equal(np.asarray(obs1.noise), np.asarray(obs2.noise))
    assert not np.array_equal(np.asarray(obs.noise), np.asarray(obs1.noise))
    assert [int(o.time) for o in (obs, obs1, obs2)] == [0, 1, 2]
    np.testing.assert_array_equal(np.asarray(obs.image), expected_image(np.zeros((H, W), bool)))


# -- 7: the editor as an environment -----------------------------------------------------------


def test_env_interface_matches_place_and_build(editor):
    cells = [7, 8, 20, 9, 9]           # agent on the goal: the random free cell depends on keys
    reset_key = jax.random.PRNGKey(8)
    step_keys = jax.random.split(jax.random.PRNGKey(9), editor.num_steps)
    obs, state = editor.reset(reset_key)
    assert int(obs.time) == 0
    dones = []
    for t, (k, cell) in enumerate(zip(step_keys, cells)):
        obs, state, reward, done, info = editor.step(k, state, jnp.int32(cell))
        assert float(reward) == 0.0
        assert not bool(info["solved"]) and not bool(info["truncated"])
        assert int(obs.time) == t + 1
        dones.append(bool(done))
    assert dones == [False] * (editor.num_steps - 1) + [True]

    # reset(key) starts from split(key)[0]; step(key) places with split(key)[0].
    manual = editor.start(jax.random.split(reset_key)[0])
    for k, cell in zip(step_keys, cells):
        manual = editor.place(jax.random.split(k)[0], manual, jnp.int32(cell))
    for a, b in zip(jax.tree_util.tree_leaves(manual), jax.tree_util.tree_leaves(state)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))

    # build(key) is stepping through place at once: the same level whenever the agent's cell
    # is not the goal's (the start direction from split(key)[0], as start draws it) ...
    build_key = jax.random.PRNGKey(10)
    off_goal = cells[:-1] + [cells[1]]        # the agent on a wall cell, which it clears
    built_off = editor.build(build_key, jnp.array(off_goal))
    by_hand = editor.start(jax.random.split(build_key)[0])
    for k, cell in zip(jax.random.split(jax.random.PRNGKey(11), editor.num_steps), off_goal):
        by_hand = editor.place(k, by_hand, jnp.int32(cell))
    for a, b in zip(jax.tree_util.tree_leaves(to_level(by_hand)), jax.tree_util.tree_leaves(built_off)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # ... and on the goal, the agent lands on a free cell that is not the goal.
    built = editor.build(build_key, jnp.array(cells))
    x, y = pos(built.agent_pos)
    assert not bool(built.wall_map[y, x]) and (x, y) != pos(built.goal_pos)

    # Whatever the keys, walls and goal follow the cells alone.
    wall_map, goal, _ = oracle(cells)
    for level in (to_level(state), built):
        np.testing.assert_array_equal(np.asarray(level.wall_map), wall_map)
        assert pos(level.goal_pos) == goal


# -- 8: batching ------------------------------------------------------------------------------


def test_jit_vmap_build_equals_unbatched_calls(editor):
    n = 8
    cells = jax.random.randint(jax.random.PRNGKey(11), (n, editor.num_steps), 0, editor.num_cells)
    cells = cells.at[0].set(jnp.array([1, 2, 3, 4, 4]))    # one row with the agent on the goal
    keys = jax.random.split(jax.random.PRNGKey(12), n)
    batch = jax.jit(jax.vmap(editor.build))(keys, cells)
    assert batch.wall_map.shape == (n, H, W) and batch.goal_pos.shape == (n, 2)
    assert batch.agent_pos.shape == (n, 2) and batch.agent_dir.shape == (n,)
    for i in range(n):
        single = editor.build(keys[i], cells[i])
        for a, b in zip(jax.tree_util.tree_leaves(single), jax.tree_util.tree_leaves(batch)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b)[i], err_msg=f"row {i}")
        wall_map, goal, agent = oracle(np.asarray(cells[i]).tolist())
        np.testing.assert_array_equal(np.asarray(single.wall_map), wall_map)
        assert pos(single.goal_pos) == goal
        if agent is not None:
            assert pos(single.agent_pos) == agent
        else:
            ax, ay = pos(single.agent_pos)
            assert (ax, ay) != goal and not wall_map[ay, ax]
