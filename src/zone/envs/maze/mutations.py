"""The level mutator: how ACCEL edits a replayed maze level into a new one.

These are the maze mutation rules of ACCEL as minimax and jaxued run them
(``make_level_mutator_minimax``). A mutation applies ``num_edits`` edits one after the other,
each drawn uniformly from three kinds (``Edit``):

- ``NO_OP``: nothing changes;
- ``FLIP_WALL``: one interior cell, uniformly random among all cells but the goal's and the
  agent's, flips between wall and free;
- ``MOVE_GOAL``: the goal moves to a uniformly random free cell that is neither the goal's nor
  the agent's.

The agent's position and direction never change. Each edit sees the level the earlier edits left,
so a cell can be flipped back and the goal can move onto a cell an earlier flip freed. Cells are
indexed ``x + y * width`` over the interior, as in the editor (``zone.envs.maze.editor``).

Two edge cases the reference leaves undefined (it samples from an all-zero distribution) are
defined here, so that a valid parent always gives a valid mutant (``Level.validate`` passes):

- no free cell other than the goal's and the agent's: ``MOVE_GOAL`` keeps the goal where it is;
- an interior of only the goal's and the agent's cells: ``FLIP_WALL`` changes nothing.
"""

from __future__ import annotations

from enum import IntEnum

import jax
import jax.numpy as jnp

from zone.envs.maze.level import Level

# ACCEL's edits per mutation (the ``--num_edits`` default of jaxued's examples/maze_plr.py).
NUM_EDITS = 5


class Edit(IntEnum):
    """The kinds of edit, each drawn with probability 1 / len(Edit)."""

    NO_OP = 0
    FLIP_WALL = 1
    MOVE_GOAL = 2


# Uniform draws per edit: one for its kind, one for the cell a flip takes, one for the goal's.
DRAWS_PER_EDIT = 3


def _cell_xy(cell: jax.Array, width: int) -> jax.Array:
    """Cell index -> (x, y) int32."""
    return jnp.stack([cell % width, cell // width]).astype(jnp.int32)


def _uniform_index(u: jax.Array, n: int | jax.Array) -> jax.Array:
    """floor(u * n) for u ~ U[0, 1): uniform over 0..n-1. The minimum guards float32 rounding
    u * n up to n."""
    return jnp.minimum(jnp.floor(u * n).astype(jnp.int32), n - 1)


def _uniform_cell(allowed: jax.Array, u: jax.Array) -> jax.Array:
    """The flat index of a uniformly random True cell of the flat bool mask ``allowed``, the
    cell of rank ``_uniform_index(u, count)`` (meaningless where none is True: callers check).
    Drawing by rank from presampled uniforms keeps the random draws out of the scan: one draw
    per mutation compiles in about half the time of a categorical draw per edit (on CPU)."""
    rank = _uniform_index(u, allowed.sum())
    return jnp.argmax(jnp.cumsum(allowed) > rank)


def _edit(level: Level, draws: jax.Array) -> tuple[Level, None]:
    """One edit, from its (DRAWS_PER_EDIT,) U[0, 1) draws; a ``lax.scan`` body."""
    kind_u, flip_u, goal_u = draws
    kind = _uniform_index(kind_u, len(Edit))
    height, width = level.wall_map.shape
    cells = jnp.arange(height * width)
    goal_cell = level.goal_pos[0] + level.goal_pos[1] * width
    agent_cell = level.agent_pos[0] + level.agent_pos[1] * width
    # Flipping the goal's or the agent's cell to a wall would leave the level unplayable.
    others = (cells != goal_cell) & (cells != agent_cell)

    flip = (cells == _uniform_cell(others, flip_u)).reshape(height, width)
    do_flip = (kind == Edit.FLIP_WALL) & jnp.any(others)

    goal_options = others & ~level.wall_map.reshape(-1)
    new_goal = _cell_xy(_uniform_cell(goal_options, goal_u), width)
    do_move = (kind == Edit.MOVE_GOAL) & jnp.any(goal_options)

    return level.replace(
        wall_map=level.wall_map ^ (flip & do_flip),
        goal_pos=jnp.where(do_move, new_goal, level.goal_pos).astype(level.goal_pos.dtype),
    ), None


def mutate(key: jax.Array, level: Level, num_edits: int = NUM_EDITS) -> Level:
    """One level mutated by ``num_edits`` edits, each of a uniformly random kind (``Edit``).

    Args:
        key: a PRNG key.
        level: one (unbatched) valid level: wall_map (H, W) bool, goal_pos and agent_pos (2,)
            int32 (x, y), agent_dir () int32.
        num_edits: how many edits, a Python int >= 0 (static under ``jit``; for a batch,
            ``jax.vmap(mutate, in_axes=(0, 0, None))`` keeps it a Python int).

    Returns:
        The mutant, a valid level with the parent's shapes and dtypes, the agent unchanged.
    """
    if num_edits < 0:
        raise ValueError(f"num_edits must be >= 0, got {num_edits}")
    draws = jax.random.uniform(key, (num_edits, DRAWS_PER_EDIT))
    mutant, _ = jax.lax.scan(_edit, level, draws)
    return mutant
