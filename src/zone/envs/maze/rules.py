"""The maze's constants, shared by the world (``env``), its solver and its editors: MiniGrid's
object encoding, the four directions, the seven actions and the goal's reward decay."""

from enum import IntEnum

import jax.numpy as jnp

# MiniGrid's OBJECT_TO_IDX and COLOR_TO_IDX entries for what a maze holds.
EMPTY, WALL, GOAL = 1, 2, 8
GREY, GREEN = 5, 1
NUM_OBJECT_IDS = 11
OBJECT_COLOUR = jnp.zeros(NUM_OBJECT_IDS, jnp.uint8).at[WALL].set(GREY).at[GOAL].set(GREEN)

# Unit steps for directions 0 right, 1 down, 2 left, 3 up, as (dx, dy).
DIRECTION_STEPS = ((1, 0), (0, 1), (-1, 0), (0, -1))
DIR_TO_VEC = jnp.array(DIRECTION_STEPS, dtype=jnp.int32)
NUM_DIRECTIONS = 4

# MiniGrid's reward on reaching the goal: 1 - GOAL_REWARD_DECAY * t / max_steps.
GOAL_REWARD_DECAY = 0.9


class Actions(IntEnum):
    LEFT = 0
    RIGHT = 1
    FORWARD = 2
    PICKUP = 3
    DROP = 4
    TOGGLE = 5
    DONE = 6


NUM_ACTIONS = len(Actions)
