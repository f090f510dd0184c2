"""A maze level: the interior wall map, the goal, and the agent's start.

Coordinates are (x, y) in the interior grid, the one-cell wall border left implicit: interior
cell (x, y) is MiniGrid's full-grid cell (x + 1, y + 1). Directions follow MiniGrid:
0 right, 1 down, 2 left, 3 up.

The text format is the one jaxued uses: one line per interior row, ``#`` wall, ``.`` free,
``G`` goal, and ``> v < ^`` the agent facing right, down, left or up.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

DIRECTION_CHARS = ">v<^"
WALL_CHAR, FREE_CHAR, GOAL_CHAR = "#", ".", "G"


@struct.dataclass
class Level:
    """One level, or a batch of them along leading axes.

    Attributes:
        wall_map: (..., H, W) bool, True where the interior cell is a wall.
        goal_pos: (..., 2) int32, the goal cell (x, y).
        agent_pos: (..., 2) int32, the agent's start cell (x, y).
        agent_dir: (...,) int32, the agent's start direction.
    """

    wall_map: jax.Array
    goal_pos: jax.Array
    agent_pos: jax.Array
    agent_dir: jax.Array

    @property
    def height(self) -> int:
        return self.wall_map.shape[-2]

    @property
    def width(self) -> int:
        return self.wall_map.shape[-1]

    @classmethod
    def from_str(cls, text: str) -> "Level":
        """Parses the text format; raises ValueError naming the row and column of any fault."""
        rows = [row.strip() for row in text.strip().split("\n")]
        if not rows or not rows[0]:
            raise ValueError("level text is empty")
        width = len(rows[0])
        walls = np.zeros((len(rows), width), dtype=bool)
        goal = agent = None
        agent_dir = 0
        for y, row in enumerate(rows):
            if len(row) != width:
                raise ValueError(
                    f"row {y + 1} has {len(row)} characters, row 1 has {width}: rows must be equal"
                )
            for x, char in enumerate(row):
                where = f"row {y + 1}, column {x + 1}"
                if char == WALL_CHAR:
                    walls[y, x] = True
                elif char == GOAL_CHAR:
                    if goal is not None:
                        raise ValueError(f"second goal at {where} (the first is at "
                                         f"row {goal[1] + 1}, column {goal[0] + 1})")
                    goal = (x, y)
                elif char in DIRECTION_CHARS:
                    if agent is not None:
                        raise ValueError(f"second agent at {where} (the first is at "
                                         f"row {agent[1] + 1}, column {agent[0] + 1})")
                    agent, agent_dir = (x, y), DIRECTION_CHARS.index(char)
                elif char != FREE_CHAR:
                    raise ValueError(f"unknown character {char!r} at {where}; "
                                     f"expected one of '#.G><v^'")
        if goal is None:
            raise ValueError("level has no goal ('G')")
        if agent is None:
            raise ValueError("level has no agent ('>', 'v', '<' or '^')")
        return cls.create(walls, goal, agent, agent_dir)

    @classmethod
    def create(cls, wall_map, goal_pos, agent_pos, agent_dir) -> "Level":
        """Builds a level from array-likes with the canonical dtypes."""
        return cls(
            wall_map=jnp.asarray(wall_map, dtype=jnp.bool_),
            goal_pos=jnp.asarray(goal_pos, dtype=jnp.int32),
            agent_pos=jnp.asarray(agent_pos, dtype=jnp.int32),
            agent_dir=jnp.asarray(agent_dir, dtype=jnp.int32),
        )

    def to_str(self) -> str:
        """The text format of one (unbatched) level."""
        walls = np.asarray(self.wall_map)
        if walls.ndim != 2:
            raise ValueError(f"to_str takes one level, got a batch of shape {walls.shape[:-2]}")
        grid = np.where(walls, WALL_CHAR, FREE_CHAR).astype(object)
        gx, gy = (int(v) for v in np.asarray(self.goal_pos))
        ax, ay = (int(v) for v in np.asarray(self.agent_pos))
        grid[gy, gx] = GOAL_CHAR
        grid[ay, ax] = DIRECTION_CHARS[int(self.agent_dir)]
        return "\n".join("".join(row) for row in grid)

    def validate(self) -> None:
        """Raises ValueError if an (unbatched) level is not playable as stated."""
        walls = np.asarray(self.wall_map)
        h, w = walls.shape
        for name, pos in (("goal", self.goal_pos), ("agent", self.agent_pos)):
            x, y = (int(v) for v in np.asarray(pos))
            if not (0 <= x < w and 0 <= y < h):
                raise ValueError(f"{name} at (x={x}, y={y}) is outside the {w}x{h} interior")
            if walls[y, x]:
                raise ValueError(f"{name} at (x={x}, y={y}) stands on a wall")
        if np.array_equal(np.asarray(self.goal_pos), np.asarray(self.agent_pos)):
            raise ValueError("agent starts on the goal")
        if not 0 <= int(self.agent_dir) < 4:
            raise ValueError(f"agent direction {int(self.agent_dir)} is not in 0..3")


def stack(levels: list[Level]) -> Level:
    """Stacks same-sized levels along a new leading axis."""
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *levels)


def index(levels: Level, i) -> Level:
    """The i-th level of a batch."""
    return jax.tree_util.tree_map(lambda x: x[i], levels)
