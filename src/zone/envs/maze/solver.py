"""Shortest paths in JAX: solvability, path length, and the best return an agent can get.

Two breadth-first searches, written as fixed-point iterations over the whole grid so they jit
and vmap: one over cells (moves only) for the shortest path length, one over (cell, direction)
states with MiniGrid's actions (turns cost a step) for the fewest actions to the goal, from
which the optimal return follows.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from zone.envs.maze.rules import DIRECTION_STEPS, GOAL_REWARD_DECAY, NUM_DIRECTIONS
from zone.envs.maze.level import Level

UNREACHABLE = jnp.iinfo(jnp.int32).max // 2


@struct.dataclass
class Solution:
    """solvable () bool; path_length () int32 (moves, turns not counted); num_actions () int32
    (fewest actions from the start state to the goal); distance (H, W) int32 (moves from each
    cell to the goal, UNREACHABLE where none)."""

    solvable: jax.Array
    path_length: jax.Array
    num_actions: jax.Array
    distance: jax.Array


def _shift(values: jax.Array, dx: int, dy: int, fill) -> jax.Array:
    """out[y, x] = values[y + dy, x + dx], ``fill`` outside the grid."""
    padded = jnp.pad(values, [(1, 1), (1, 1)] + [(0, 0)] * (values.ndim - 2), constant_values=fill)
    h, w = values.shape[:2]
    return padded[1 + dy: 1 + dy + h, 1 + dx: 1 + dx + w]


def _fixed_point(step, init):
    def cond(carry):
        previous, current = carry
        return jnp.any(previous != current)

    def body(carry):
        _, current = carry
        return current, step(current)

    return jax.lax.while_loop(cond, body, (init, step(init)))[1]


def solve(level: Level) -> Solution:
    """Solves one level (vmap for a batch)."""
    free = ~level.wall_map
    gx, gy = level.goal_pos[0], level.goal_pos[1]
    ax, ay = level.agent_pos[0], level.agent_pos[1]

    goal_cell = jnp.zeros_like(free).at[gy, gx].set(True)
    cell_init = jnp.where(goal_cell, 0, UNREACHABLE).astype(jnp.int32)

    def relax_cells(d):
        best = d
        for dx, dy in DIRECTION_STEPS:
            best = jnp.minimum(best, _shift(d, dx, dy, UNREACHABLE) + 1)
        return jnp.where(free, jnp.minimum(best, UNREACHABLE), UNREACHABLE)

    distance = _fixed_point(relax_cells, cell_init)

    # actions[y, x, dir]: fewest actions to reach the goal from that state. Standing on the goal
    # is only reachable as the last move, so the goal state is worth 0 in every direction.
    state_init = jnp.where(goal_cell[..., None], 0, UNREACHABLE).astype(jnp.int32)
    state_init = jnp.broadcast_to(state_init, free.shape + (NUM_DIRECTIONS,))

    def relax_states(a):
        turn_left = jnp.roll(a, 1, axis=-1)    # from dir d, left reaches d - 1
        turn_right = jnp.roll(a, -1, axis=-1)  # from dir d, right reaches d + 1
        ahead = jnp.stack([_shift(a[..., d], dx, dy, UNREACHABLE)
                           for d, (dx, dy) in enumerate(DIRECTION_STEPS)], axis=-1)
        best = jnp.minimum(jnp.minimum(turn_left, turn_right), ahead) + 1
        best = jnp.minimum(jnp.minimum(best, a), UNREACHABLE)
        return jnp.where(goal_cell[..., None], 0, jnp.where(free[..., None], best, UNREACHABLE))

    actions = _fixed_point(relax_states, state_init)
    path_length = distance[ay, ax]
    solvable = path_length < UNREACHABLE
    return Solution(
        solvable=solvable,
        path_length=jnp.where(solvable, path_length, -1),
        num_actions=jnp.where(solvable, actions[ay, ax, level.agent_dir], -1),
        distance=distance,
    )


def optimal_return(solution: Solution, max_steps: int) -> jax.Array:
    """The best return on the level: 1 - 0.9 * n / max_steps for the fewest actions n, 0 if
    the goal cannot be reached within max_steps."""
    n = solution.num_actions
    reachable = solution.solvable & (n <= max_steps)
    return jnp.where(reachable, 1.0 - GOAL_REWARD_DECAY * n / max_steps, 0.0)


def level_metrics(levels: Level) -> dict:
    """What a batch of levels looks like: walls over interior cells, the solvable share, and the
    mean shortest path over the solvable ones (NaN when none is)."""
    solution = jax.vmap(solve)(levels)
    solvable = solution.solvable
    return {
        "wall_fraction": levels.wall_map.mean(),
        "solvable_fraction": solvable.mean(),
        "shortest_path": jnp.where(
            solvable.any(),
            jnp.where(solvable, solution.path_length, 0).sum() / jnp.maximum(solvable.sum(), 1),
            jnp.nan),
    }
