"""Held-out maze families: the transfer mazes of the PAIRED line of work, and procedural ones.

Every family draws a level per episode with ``sample(key)``: the fixed mazes draw the start
direction (and, for the corridors, the goal) at random; FourRooms and PerfectMaze generate a new
layout each time. The fixed mazes are read from the packaged ``transfer_mazes.json``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import re
from dataclasses import dataclass
from importlib import resources
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from zone.envs.maze.rules import DIR_TO_VEC, NUM_DIRECTIONS
from zone.envs.maze.level import Level


def held_out_max_steps(size: int) -> int:
    """The episode limit of the held-out mazes: 2 * size**2 for a full grid of side ``size``."""
    return 2 * size * size


@dataclass(frozen=True)
class LevelFamily:
    """A named source of levels of one interior shape.

    Attributes:
        name: the family's name.
        height, width: the interior's shape (static).
        max_steps: the episode limit for this family.
        sample: key -> Level, jittable and vmappable.
    """

    name: str
    height: int
    width: int
    max_steps: int
    sample: Callable[[jax.Array], Level]


# The directions a maze's ``facing`` names, in the rules' order (0 east, 1 south, 2 west, 3 north).
FACING = {"east": 0, "south": 1, "west": 2, "north": 3}
START_DIRECTIONS = ("random", "maze")


def _fixed_maze(entry: dict, facing: bool = False) -> LevelFamily:
    walls = np.array([[c == "#" for c in row] for row in entry["interior"]], dtype=bool)
    start = np.asarray(entry["start"]) - 1
    if "goal" in entry:
        goals = np.asarray([entry["goal"]]) - 1
    else:
        choices = entry["goal_choices"]
        goals = np.array([(x, y) for y in choices["y"] for x in choices["x"]]) - 1
    walls_j, goals_j, start_j = jnp.asarray(walls), jnp.asarray(goals, jnp.int32), jnp.asarray(start, jnp.int32)

    fixed = jnp.int32(FACING[entry["facing"]]) if facing else None

    def sample(key):
        goal_key, dir_key = jax.random.split(key)
        goal = goals_j[jax.random.randint(goal_key, (), 0, goals_j.shape[0])]
        direction = (fixed if fixed is not None else
                     jax.random.randint(dir_key, (), 0, NUM_DIRECTIONS, jnp.int32))
        return Level(wall_map=walls_j, goal_pos=goal, agent_pos=start_j, agent_dir=direction)

    return LevelFamily(entry["name"], walls.shape[0], walls.shape[1], entry["max_steps"], sample)


def _random_free_cell(key, free: jax.Array) -> jax.Array:
    width = free.shape[1]
    cell = jax.random.categorical(key, jnp.where(free.reshape(-1), 0.0, -jnp.inf))
    return jnp.stack([cell % width, cell // width]).astype(jnp.int32)


FOUR_ROOMS_SIZE = 19
FOUR_ROOMS_MAX_STEPS = 100


def four_rooms() -> LevelFamily:
    """MiniGrid's FourRoomsEnv: 19x19 with border, walls through the middle row and column, one
    random door in each of the four wall segments, the agent (random direction) then the goal
    on random free cells."""
    n = FOUR_ROOMS_SIZE - 2
    mid = n // 2
    base = jnp.zeros((n, n), jnp.bool_).at[mid, :].set(True).at[:, mid].set(True)

    def sample(key):
        k_doors, k_agent, k_dir, k_goal = jax.random.split(key, 4)
        lo = jnp.array([0, mid + 1])
        doors = lo + jax.random.randint(k_doors, (2, 2), 0, mid)
        walls = base.at[doors[0], mid].set(False).at[mid, doors[1]].set(False)
        agent = _random_free_cell(k_agent, ~walls)
        goal = _random_free_cell(k_goal, (~walls).at[agent[1], agent[0]].set(False))
        direction = jax.random.randint(k_dir, (), 0, NUM_DIRECTIONS, jnp.int32)
        return Level(wall_map=walls, goal_pos=goal, agent_pos=agent, agent_dir=direction)

    return LevelFamily("FourRooms", n, n, FOUR_ROOMS_MAX_STEPS, sample)


def perfect_maze(size: int) -> LevelFamily:
    """A spanning-tree maze (randomised depth-first search) on a full grid of odd side ``size``:
    rooms sit on the even interior cells, start and goal on two distinct interior corners."""
    if size % 2 != 1 or size < 5:
        raise ValueError(f"PerfectMaze needs an odd full-grid size >= 5, got {size}")
    n = size - 2
    rooms = n // 2 + 1
    num_rooms = rooms * rooms
    corners = jnp.array([[0, 0], [n - 1, 0], [0, n - 1], [n - 1, n - 1]], jnp.int32)

    def carve(key):
        start_key, walk_key = jax.random.split(key)
        start = jax.random.randint(start_key, (2,), 0, rooms)
        walls = jnp.ones((n, n), jnp.bool_).at[2 * start[1], 2 * start[0]].set(False)
        visited = jnp.zeros((rooms, rooms), jnp.bool_).at[start[1], start[0]].set(True)
        stack = jnp.zeros((num_rooms, 2), jnp.int32).at[0].set(start)

        def body(i, carry):
            walls, visited, stack, depth = carry
            top = stack[depth - 1]
            nbrs = top + DIR_TO_VEC
            inside = jnp.all((nbrs >= 0) & (nbrs < rooms), axis=1)
            clipped = jnp.clip(nbrs, 0, rooms - 1)
            open_ = inside & ~visited[clipped[:, 1], clipped[:, 0]]
            any_open = jnp.any(open_)
            choice = jax.random.categorical(jax.random.fold_in(walk_key, i),
                                            jnp.where(open_, 0.0, -jnp.inf))
            nxt = clipped[choice]
            between = top + nxt  # twice the midpoint: the wall cell between the two rooms
            walls = jnp.where(any_open,
                              walls.at[between[1], between[0]].set(False)
                                   .at[2 * nxt[1], 2 * nxt[0]].set(False),
                              walls)
            visited = jnp.where(any_open, visited.at[nxt[1], nxt[0]].set(True), visited)
            stack = jnp.where(any_open, stack.at[depth].set(nxt), stack)
            depth = jnp.where(any_open, depth + 1, depth - 1)
            return walls, visited, stack, depth

        # Every room is pushed once and popped once: 2 * rooms - 1 iterations finish the tree.
        walls, *_ = jax.lax.fori_loop(0, 2 * num_rooms - 1, body, (walls, visited, stack, 1))
        return walls

    def sample(key):
        k_maze, k_corners, k_dir = jax.random.split(key, 3)
        pick = jax.random.permutation(k_corners, 4)[:2]
        direction = jax.random.randint(k_dir, (), 0, NUM_DIRECTIONS, jnp.int32)
        return Level(wall_map=carve(k_maze), goal_pos=corners[pick[1]],
                     agent_pos=corners[pick[0]], agent_dir=direction)

    return LevelFamily(f"PerfectMaze{size}", n, n, held_out_max_steps(size), sample)


def trivial_maze(index: int) -> LevelFamily:
    """jaxued's TrivialMaze levels (index 1, 2, 3: interiors 3, 5, 7): an open square with a wall
    rising from the middle of the bottom row to its centre, the agent in the bottom-left corner
    facing right and the goal in the bottom-right corner."""
    n = 2 * index + 1
    rows = [["."] * n for _ in range(n)]
    for y in range(n // 2, n):
        rows[y][n // 2] = "#"
    rows[n - 1][0], rows[n - 1][n - 1] = ">", "G"
    level = Level.from_str("\n".join("".join(r) for r in rows))
    name = "TrivialMaze" if index == 1 else f"TrivialMaze{index}"
    return LevelFamily(name, n, n, held_out_max_steps(n + 2), lambda key: level)


@functools.lru_cache(maxsize=None)
def _transfer_entries() -> dict[str, dict]:
    text = resources.files("zone.envs.maze").joinpath("data/transfer_mazes.json").read_text()
    entries = {}
    for entry in json.loads(text)["mazes"]:
        for name in [entry["name"], *entry.get("aliases", [])]:
            entries[name] = entry
    return entries


PERFECT_MAZE_SIZES = (11, 21)
TRIVIAL_MAZES = {"TrivialMaze": 1, "TrivialMaze2": 2, "TrivialMaze3": 3}


def names() -> list[str]:
    """Every family name, aliases included (PerfectMaze takes any odd size: PerfectMaze<N>)."""
    return [*_transfer_entries(), "FourRooms",
            *(f"PerfectMaze{s}" for s in PERFECT_MAZE_SIZES), *TRIVIAL_MAZES]


@functools.lru_cache(maxsize=None)
def get(name: str) -> LevelFamily:
    """The family called ``name``; unknown names raise a ValueError listing the known ones."""
    entries = _transfer_entries()
    if name in entries:
        return _fixed_maze(entries[name])
    if name == "FourRooms":
        return four_rooms()
    if name in TRIVIAL_MAZES:
        return trivial_maze(TRIVIAL_MAZES[name])
    match = re.fullmatch(r"PerfectMaze(\d+)", name)
    if match:
        return perfect_maze(int(match.group(1)))
    raise ValueError(f"unknown maze {name!r}; known: {', '.join(names())}")


@functools.lru_cache(maxsize=None)
def held_out(name: str, start_direction: str = "random", max_steps: int | None = None
             ) -> LevelFamily:
    """The family ``name`` as a held-out evaluation plays it: the agent's start direction drawn
    at random (the PAIRED line's protocol) or the one the maze records (``"maze"``: JaxUED's
    prefabs, which face east but LabyrinthFlipped west), and every episode cut at ``max_steps``
    (None: the family's own limit, 2 * size**2; JaxUED evaluates at its training limit, 250).
    A maze without a recorded direction raises a ValueError under ``"maze"``."""
    if start_direction not in START_DIRECTIONS:
        raise ValueError(f"start direction {start_direction!r}: one of {START_DIRECTIONS}")
    family = get(name)   # an unknown name stops here, naming the known ones
    if start_direction == "maze":
        entry = _transfer_entries().get(name)
        if entry is None or "facing" not in entry:
            facing = sorted(n for n, e in _transfer_entries().items() if "facing" in e)
            raise ValueError(f"maze {name!r} records no start direction; those that do: "
                             f"{', '.join(facing)}")
        family = _fixed_maze(entry, facing=True)
    if max_steps is not None:
        family = dataclasses.replace(family, max_steps=max_steps)
    return family
