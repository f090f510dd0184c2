"""The JAX solver against hand-counted mazes, plain-Python BFS, and play in the real env."""

from __future__ import annotations

import collections
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zone.envs.maze.editor import Editor
from zone.envs.maze.env import Actions, Maze
from zone.envs.maze.level import Level, index
from zone.envs.maze.solver import UNREACHABLE, optimal_return, solve

# (dx, dy) for directions 0 right, 1 down, 2 left, 3 up: MiniGrid's convention, written out.
STEPS = {0: (1, 0), 1: (0, 1), 2: (-1, 0), 3: (0, -1)}


solve_one = jax.jit(solve)
solve_batch = jax.jit(jax.vmap(solve))


def _ints(solution):
    return bool(solution.solvable), int(solution.path_length), int(solution.num_actions)


# Each case: text, solvable, shortest path in moves, fewest actions (moves + turns), as counted
# by hand in the comment.
HAND_CASES = [
    # Straight corridor facing the goal: four moves.
    (">...G", True, 4, 4),
    # Facing away: two turns, then four moves.
    ("<...G", True, 4, 6),
    # Facing up or down: one turn, then four moves.
    ("^...G", True, 4, 5),
    ("v...G", True, 4, 5),
    # Goal right ahead, and right behind.
    (">G", True, 1, 1),
    ("G>", True, 1, 3),
    # L-shaped corridor: F F, R, F F.
    (">..\n##.\n##G", True, 4, 5),
    # ... facing down: L, F F, R, F F.
    ("v..\n##.\n##G", True, 4, 6),
    # ... facing up: R, F F, R, F F.
    ("^..\n##.\n##G", True, 4, 6),
    # ... facing left: R R, F F, R, F F.
    ("<..\n##.\n##G", True, 4, 7),
    # TrivialMaze: up two, right two, down two (6 moves) with turns L, R, R: 9 actions.
    ("...\n.#.\n>#G", True, 6, 9),
    # ... facing up: F F, R, F F, R, F F.
    ("...\n.#.\n^#G", True, 6, 8),
    # Two routes. Left (5 moves): L L F L F F L F R F = 10 actions. Right (7 moves):
    # F F R F F F R F F = 9 actions. The fewest actions take the longer route.
    (".>..\n.##.\n..#.\n#G..", True, 5, 9),
    # Walls cut the goal off.
    (">.#G", False, -1, -1),
    ("....\n.###\n.#G#\n>###", False, -1, -1),
    ("G#\n#>", False, -1, -1),
]


@pytest.mark.parametrize("text, solvable, path_length, num_actions", HAND_CASES)
def test_hand_worked(text, solvable, path_length, num_actions):
    solution = solve_one(Level.from_str(text))
    assert _ints(solution) == (solvable, path_length, num_actions)


def test_distance_map_of_l_corridor():
    solution = solve_one(Level.from_str(">..\n##.\n##G"))
    u = UNREACHABLE
    expected = np.array([[4, 3, 2], [u, u, 1], [u, u, 0]])
    np.testing.assert_array_equal(np.asarray(solution.distance), expected)


@pytest.mark.parametrize(
    "text, max_steps, expected",
    [
        (">...G", 10, 1 - 0.9 * 4 / 10),
        ("<...G", 10, 1 - 0.9 * 6 / 10),
        ("<...G", 250, 1 - 0.9 * 6 / 250),
        (".>..\n.##.\n..#.\n#G..", 100, 1 - 0.9 * 9 / 100),
        (">...G", 4, 0.1),    # exactly max_steps actions: reached on the last step
        (">...G", 3, 0.0),    # needs more actions than the episode has
        (">.#G", 100, 0.0),   # unsolvable
    ],
)
def test_optimal_return(text, max_steps, expected):
    value = optimal_return(solve_one(Level.from_str(text)), max_steps)
    assert float(value) == pytest.approx(expected, abs=1e-6)


# ---- Plain-Python oracles ------------------------------------------------------------------


def bfs_cells(walls: np.ndarray, source) -> dict:
    """Moves from ``source`` to every reachable free cell."""
    h, w = walls.shape
    dist = {source: 0}
    queue = collections.deque([source])
    while queue:
        x, y = queue.popleft()
        for dx, dy in STEPS.values():
            nxt = (x + dx, y + dy)
            if 0 <= nxt[0] < w and 0 <= nxt[1] < h and not walls[nxt[1], nxt[0]] \
                    and nxt not in dist:
                dist[nxt] = dist[(x, y)] + 1
                queue.append(nxt)
    return dist


def bfs_actions(walls: np.ndarray, start, direction: int, goal) -> int:
    """Fewest MiniGrid actions (left, right, forward) from (start, direction) onto the goal."""
    h, w = walls.shape
    first = (start[0], start[1], direction)
    dist = {first: 0}
    queue = collections.deque([first])
    while queue:
        x, y, d = queue.popleft()
        cost = dist[(x, y, d)]
        successors = [(x, y, (d - 1) % 4), (x, y, (d + 1) % 4)]
        dx, dy = STEPS[d]
        nx, ny = x + dx, y + dy
        if 0 <= nx < w and 0 <= ny < h and not walls[ny, nx]:
            if (nx, ny) == goal:
                return cost + 1
            successors.append((nx, ny, d))
        for s in successors:
            if s not in dist:
                dist[s] = cost + 1
                queue.append(s)
    return -1


@functools.lru_cache(maxsize=None)
def _editor_batch(num_walls: int, count: int, seed: int):
    editor = Editor(13, 13, num_walls=num_walls)
    keys = jax.random.split(jax.random.PRNGKey(seed), 2 * count)
    cells = jax.vmap(lambda k: jax.random.randint(k, (editor.num_steps,), 0, 169))(keys[count:])
    return jax.jit(jax.vmap(editor.build))(keys[:count], cells)




@pytest.mark.parametrize("num_walls, seed", [(50, 0), (50, 1), (90, 2)])
def test_matches_python_bfs_on_editor_levels(num_walls, seed):
    count = 20
    levels = _editor_batch(num_walls, count, seed)
    solutions = solve_batch(levels)
    outcomes = collections.Counter()
    for i in range(count):
        level = index(levels, i)
        walls = np.asarray(level.wall_map)
        goal = tuple(int(v) for v in level.goal_pos)
        start = tuple(int(v) for v in level.agent_pos)
        direction = int(level.agent_dir)
        from_goal = bfs_cells(walls, goal)
        solvable = start in from_goal
        outcomes[solvable] += 1

        sol = index(solutions, i)
        assert bool(sol.solvable) == solvable, f"level {i}"
        assert int(sol.path_length) == (from_goal[start] if solvable else -1), f"level {i}"
        assert int(sol.num_actions) == bfs_actions(walls, start, direction, goal), f"level {i}"
        assert bfs_cells(walls, start).get(goal, -1) == int(sol.path_length), f"level {i}"

        expected_map = np.full(walls.shape, UNREACHABLE, np.int64)
        for (x, y), d in from_goal.items():
            expected_map[y, x] = d
        np.testing.assert_array_equal(np.asarray(sol.distance), expected_map, err_msg=f"level {i}")
    if num_walls == 90:
        assert outcomes[False] > 0 and outcomes[True] > 0, outcomes
    else:
        assert outcomes[True] > 0, outcomes


def test_every_start_direction_matches_python_bfs():
    levels = _editor_batch(40, 6, seed=9)
    for d in range(4):
        turned = levels.replace(agent_dir=jnp.full_like(levels.agent_dir, d))
        solutions = solve_batch(turned)
        for i in range(6):
            level = index(levels, i)
            walls = np.asarray(level.wall_map)
            goal = tuple(int(v) for v in level.goal_pos)
            start = tuple(int(v) for v in level.agent_pos)
            expected = bfs_actions(walls, start, d, goal)
            assert int(solutions.num_actions[i]) == expected, (i, d)


# ---- The optimal return is achievable in the real world ------------------------------------


def _state_values(level: Level) -> np.ndarray:
    """values[y, x, d]: the solver's fewest actions to the goal from state (x, y, d)."""
    h, w = level.wall_map.shape
    ys, xs, ds = np.meshgrid(np.arange(h), np.arange(w), np.arange(4), indexing="ij")
    positions = jnp.asarray(np.stack([xs.ravel(), ys.ravel()], -1), jnp.int32)

    values = _values_fn(level, positions, jnp.asarray(ds.ravel(), jnp.int32))
    return np.asarray(values).reshape(h, w, 4)


@jax.jit
def _values_fn(level, positions, directions):
    def one(pos, d):
        return solve(level.replace(agent_pos=pos, agent_dir=d)).num_actions

    return jax.vmap(one)(positions, directions)


@functools.lru_cache(maxsize=None)
def _jitted_step(max_steps: int):
    env = Maze(max_steps=max_steps)
    return jax.jit(env.step), env.reset_to_level


def _greedy_action(values, walls, goal, pos, d) -> int:
    x, y = pos
    v = values[y, x, d]
    dx, dy = STEPS[d]
    nx, ny = x + dx, y + dy
    h, w = walls.shape
    if 0 <= nx < w and 0 <= ny < h and not walls[ny, nx]:
        if (nx, ny) == goal or values[ny, nx, d] == v - 1:
            return int(Actions.FORWARD)
    if values[y, x, (d - 1) % 4] == v - 1:
        return int(Actions.LEFT)
    if values[y, x, (d + 1) % 4] == v - 1:
        return int(Actions.RIGHT)
    raise AssertionError(f"no action lowers the solver's value {v} at {(x, y, d)}")


@pytest.mark.parametrize("source", ["hand", "editor0", "editor1", "editor2", "editor3"])
def test_greedy_policy_achieves_optimal_return(source):
    if source == "hand":
        level = Level.from_str(".>..\n.##.\n..#.\n#G..")
        max_steps = 30
    else:
        levels = _editor_batch(30, 8, seed=21)
        solvable = np.flatnonzero(np.asarray(solve_batch(levels).solvable))
        level = index(levels, int(solvable[int(source[-1])]))
        max_steps = 250
    solution = solve_one(level)
    assert bool(solution.solvable)
    target = float(optimal_return(solution, max_steps))
    n = int(solution.num_actions)
    assert target == pytest.approx(1 - 0.9 * n / max_steps, abs=1e-6)

    values = _state_values(level)
    walls = np.asarray(level.wall_map)
    goal = tuple(int(v) for v in level.goal_pos)
    step, reset = _jitted_step(max_steps)
    key = jax.random.PRNGKey(0)
    _, state = reset(key, level)
    for t in range(1, n + 1):
        pos = tuple(int(v) for v in state.agent_pos)
        action = _greedy_action(values, walls, goal, pos, int(state.agent_dir))
        _, state, reward, done, info = step(key, state, jnp.int32(action))
        if t < n:
            assert not bool(done), f"episode ended early at step {t}"
    assert bool(done) and bool(info["solved"])
    assert float(reward) == pytest.approx(target, abs=1e-6)
