"""Pictures of mazes: a level or a state as an RGB array, PNG files, grids of levels, GIFs.

Drawn on the host with numpy (pictures are made at the edges of a run, never inside the
compiled training program). Colours follow MiniGrid's renderer: grey walls, green goal, a red
triangle for the agent pointing where it faces.
"""

from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import numpy as np

from zone.envs.maze.level import Level

TILE = 16
WALL_RGB = (100, 100, 100)
FLOOR_RGB = (0, 0, 0)
GOAL_RGB = (0, 200, 0)
AGENT_RGB = (255, 0, 0)
GRID_LINE_RGB = (40, 40, 40)
GAP_RGB = (255, 255, 255)


def _agent_mask(tile: int, direction: int) -> np.ndarray:
    """A triangle pointing right, rotated to ``direction`` (0 right, 1 down, 2 left, 3 up)."""
    ys, xs = np.mgrid[0:tile, 0:tile] + 0.5
    u, v = xs / tile, ys / tile
    right = (u >= 0.15) & (u <= 0.85) & (np.abs(v - 0.5) <= 0.5 * (0.85 - u))
    return np.rot90(right, k=-direction)


def render(walls, goal, agent=None, direction=0, tile: int = TILE) -> np.ndarray:
    """The full grid, border included, as an (H+2)*tile x (W+2)*tile x 3 uint8 image."""
    walls = np.pad(np.asarray(walls, bool), 1, constant_values=True)
    h, w = walls.shape
    cells = np.where(walls[..., None], WALL_RGB, FLOOR_RGB).astype(np.uint8)
    gx, gy = (int(v) + 1 for v in np.asarray(goal))
    cells[gy, gx] = GOAL_RGB
    image = np.repeat(np.repeat(cells, tile, axis=0), tile, axis=1)
    rows, cols = np.indices(image.shape[:2])
    on_line = (rows % tile == 0) | (cols % tile == 0)
    floor = ~np.repeat(np.repeat(walls, tile, axis=0), tile, axis=1)
    image[on_line & floor] = GRID_LINE_RGB
    if agent is not None:
        ax, ay = (int(v) + 1 for v in np.asarray(agent))
        patch = image[ay * tile:(ay + 1) * tile, ax * tile:(ax + 1) * tile]
        patch[_agent_mask(tile, int(direction))] = AGENT_RGB
    return image


def render_level(level: Level, tile: int = TILE) -> np.ndarray:
    """One level, the agent at its start."""
    return render(level.wall_map, level.goal_pos, level.agent_pos, level.agent_dir, tile)


def render_state(state, tile: int = TILE) -> np.ndarray:
    """A world state (``zone.envs.maze.env.State``): the level with the agent where it is now."""
    return render(state.level.wall_map, state.level.goal_pos, state.agent_pos, state.agent_dir, tile)


def level_grid(levels: Level, columns: int = 8, tile: int = 8, gap: int = 4) -> np.ndarray:
    """A batch of same-sized levels as one image, ``columns`` per row."""
    count = np.asarray(levels.wall_map).shape[0]
    images = [render(np.asarray(levels.wall_map[i]), levels.goal_pos[i], levels.agent_pos[i],
                     levels.agent_dir[i], tile) for i in range(count)]
    h, w, _ = images[0].shape
    columns = min(columns, count)
    rows = -(-count // columns)
    canvas = np.full((rows * (h + gap) - gap, columns * (w + gap) - gap, 3), GAP_RGB, np.uint8)
    for i, image in enumerate(images):
        r, c = divmod(i, columns)
        canvas[r * (h + gap): r * (h + gap) + h, c * (w + gap): c * (w + gap) + w] = image
    return canvas


def png_bytes(image: np.ndarray) -> bytes:
    """An RGB array (H, W, 3) uint8 encoded as PNG."""
    return iio.imwrite("<bytes>", image, extension=".png")


def gif_bytes(frames: list[np.ndarray], fps: int = 8) -> bytes:
    """Frames (each H, W, 3 uint8) encoded as a looping GIF."""
    return iio.imwrite("<bytes>", np.stack(frames), extension=".gif", duration=1000 / fps, loop=0)


def save_png(image: np.ndarray, path) -> Path:
    """Writes an RGB array as PNG, atomically."""
    return _save(png_bytes(image), Path(path))


def save_gif(frames: list[np.ndarray], path, fps: int = 8) -> Path:
    """Writes frames as a looping GIF, atomically."""
    return _save(gif_bytes(frames, fps), Path(path))


def _save(data: bytes, path: Path) -> Path:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    tmp.replace(path)
    return path
