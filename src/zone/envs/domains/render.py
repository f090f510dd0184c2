"""Figures of the goal domains: the teacher's goals over the in-domain box and the out-of-domain
test region (the paper's Figure 2 h-k, with the goals a run proposed)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from zone.envs.goals.render import BAD, GOOD, UNLABELLED, figure_png  # noqa: E402

BOX_COLOUR, TEST_COLOUR = "#c7e9c0", "#d9d9d9"


def draw_scene(ax, scene) -> None:
    """The teacher's box (green) and the test regions (grey), the fixed test goals (x)."""
    (x0, z0), (x1, z1) = scene.box
    for (a0, b0), (a1, b1) in scene.test_regions:
        ax.add_patch(plt.Rectangle((a0, b0), a1 - a0, b1 - b0, color=TEST_COLOUR, lw=0))
    ax.add_patch(plt.Rectangle((x0, z0), x1 - x0, z1 - z0, color=BOX_COLOUR, lw=0))
    if scene.fixed_goals:
        fixed = np.asarray(scene.fixed_goals)
        ax.scatter(fixed[:, 0], fixed[:, 1], marker="x", s=20, c="black", label="test cases")
    margin = 0.05 * (np.asarray(scene.high) - np.asarray(scene.low))
    ax.set_xlim(scene.low[0] - margin[0], scene.high[0] + margin[0])
    ax.set_ylim(scene.low[1] - margin[1], scene.high[1] + margin[1])
    ax.set_xlabel(scene.axes[0], fontsize=7)
    ax.set_ylabel(scene.axes[1], fontsize=7)
    ax.tick_params(labelsize=6)


def draw_domain_goals(ax, scene, goals, accept=None) -> None:
    """Goals (N, 2) over the domain: green where REJECT's criterion kept them, red where it
    rejected them, grey without a verdict."""
    draw_scene(ax, scene)
    goals = np.asarray(goals, np.float64).reshape(-1, 2)
    if accept is None:
        ax.scatter(goals[:, 0], goals[:, 1], s=6, c=UNLABELLED)
        return
    accept = np.asarray(accept, bool).reshape(-1)
    for mask, colour, name in ((accept, GOOD, "in the zone"), (~accept, BAD, "rejected")):
        ax.scatter(goals[mask, 0], goals[mask, 1], s=6, c=colour,
                   label=f"{name} ({mask.sum()})")
    ax.legend(loc="upper right", fontsize=5)


def domain_goals_png(scene, goals, accept, title: str = "") -> bytes:
    """The domain with goals (N, 2) coloured by REJECT's verdict, as PNG bytes."""
    fig, ax = plt.subplots(figsize=(3.2, 3.2))
    draw_domain_goals(ax, scene, goals, accept)
    ax.set_title(title, fontsize=8)
    return figure_png(fig)
