"""Pictures of a goal world (matplotlib): the world with goals coloured by label, the coverage
grid as a heat map, and the student's trajectories towards a few goals.

Each ``draw_*`` function draws a world's ``zone.envs.goals.worlds.Scene`` (its walls, bounds and
coverage cell) on a given axes, so the report can arrange them; ``figure_png`` encodes a figure as
PNG bytes for the caller to write (the trainer writes atomically).
"""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

WALL_COLOUR = "0.35"
GOOD, BAD, UNLABELLED = "tab:green", "tab:red", "0.6"


def draw_walls(ax, scene) -> None:
    """The world's wall boxes (none on the open floor), equal axes over the scene's bounds."""
    for x_min, x_max, y_min, y_max in scene.walls:
        ax.add_patch(plt.Rectangle((x_min, y_min), x_max - x_min, y_max - y_min,
                                   color=WALL_COLOUR, lw=0))
    low, high = scene.low, scene.high
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])
    ax.set_aspect("equal")


def draw_goals(ax, scene, goals, labels=None, valid=None) -> None:
    """Goals (N, 2) over the world: green labelled good, red labelled bad, grey not labelled."""
    draw_walls(ax, scene)
    goals = np.asarray(goals)
    if labels is None:
        ax.scatter(goals[:, 0], goals[:, 1], s=8, c=UNLABELLED)
        return
    labels = np.asarray(labels, bool)
    valid = np.ones_like(labels) if valid is None else np.asarray(valid, bool)
    for mask, colour, name in ((~valid, UNLABELLED, "not labelled"), (valid & ~labels, BAD, "bad"),
                               (valid & labels, GOOD, "good")):
        ax.scatter(goals[mask, 0], goals[mask, 1], s=8, c=colour, label=f"{name} ({mask.sum()})")
    ax.legend(loc="upper right", fontsize=6)


def draw_coverage(ax, scene, goals, success) -> None:
    """Each coverage goal's success rate as a square of its grid cell, 0 white to 1 dark blue."""
    draw_walls(ax, scene)
    size = scene.coverage_cell
    cmap = plt.get_cmap("Blues")
    for (x, y), rate in zip(np.asarray(goals), np.asarray(success)):
        ax.add_patch(plt.Rectangle((x - size / 2, y - size / 2), size, size, color=cmap(rate),
                                   lw=0))
    ax.set_title(f"coverage {np.mean(success):.2f}", fontsize=8)


def draw_trajectories(ax, scene, paths, goals, eps: float) -> None:
    """Paths (E, T, 2) of positions towards goals (E, 2), each goal's success disc of radius eps."""
    draw_walls(ax, scene)
    for path, goal, colour in zip(paths, goals, plt.get_cmap("tab10").colors):
        ax.plot(path[:, 0], path[:, 1], color=colour, lw=1)
        ax.add_patch(plt.Circle(goal, eps, color=colour, alpha=0.4))
    ax.plot([0], [0], "k.", ms=6)


def figure_png(fig) -> bytes:
    """``fig`` encoded as PNG (the figure is closed)."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    return buffer.getvalue()


def goal_map_png(scene, goals, labels, valid, title: str = "") -> bytes:
    """The world with goals (N, 2) coloured by label, as PNG bytes."""
    fig, ax = plt.subplots(figsize=(3.2, 3.2))
    draw_goals(ax, scene, goals, labels, valid)
    ax.set_title(title, fontsize=8)
    return figure_png(fig)
