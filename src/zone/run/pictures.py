"""The pictures a run saves in ``images/``: its tasks every ``images_every`` updates (the maze's
levels, a goal world's goals coloured by label, a goal domain's goals of the rounds since the
last picture) and its final student at work (a GIF per evaluation maze, a goal world's paths
towards goals of its coverage grid). Every file is written atomically."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from zone.evaluate import episode_states
from zone.run.factory import goal_world
from zone.run.files import write_atomic

GIF_STREAM = 2          # the final pictures' random stream, beside the evaluation's
TRAJECTORY_GOALS = 6    # goals of the coverage grid whose final paths a goal run draws


def _final_key(config) -> jax.Array:
    return jax.random.fold_in(jax.random.PRNGKey(config.seed), GIF_STREAM)


# -- the tasks of an update ---------------------------------------------------------------------


def maze_levels(run, tasks, update: int) -> None:
    """The update's K levels in one grid (``images/levels_<update>.png``)."""
    from zone.envs.maze.render import level_grid, png_bytes
    write_atomic(run.run_dir / "images" / f"levels_{update:07d}.png", png_bytes(level_grid(tasks)))


def goal_map(run, tasks, update: int) -> None:
    """A goal world's proposed goals coloured by label (``images/goals_<update>.png``)."""
    from zone.envs.goals import worlds
    from zone.envs.goals.render import goal_map_png
    write_atomic(run.run_dir / "images" / f"goals_{update:07d}.png",
                 goal_map_png(worlds.scene(run.config.world), tasks.goals, tasks.labels,
                              tasks.valid, f"update {update}"))


def domain_goals(run, tasks, update: int) -> None:
    """A goal domain's goals of every round since the last picture, read from ``goals.jsonl``
    (``images/goals_<update>.png``)."""
    from zone.envs.domains import worlds
    from zone.envs.domains.render import domain_goals_png
    since = update - run.config.images_every
    rows = [row for row in run.goals.read() if row["update"] > since]
    goals = np.concatenate([np.asarray(row["goals"]) for row in rows])
    accept = np.concatenate([np.asarray(row["accept"]) for row in rows])
    write_atomic(run.run_dir / "images" / f"goals_{update:07d}.png",
                 domain_goals_png(worlds.scene(run.config.world), goals, accept,
                                  f"rounds {max(since, 0) + 1}-{update}"))


def round_rows(snapshots, first: int) -> list[dict]:
    """One ``goals.jsonl`` row per round of a chunk of goal-domain rounds (``RoundSnapshot``
    with a leading axis over the chunk's rounds, the first of which follows update ``first``)."""
    goals, accept, regret = (np.asarray(x) for x in (snapshots.goals, snapshots.accept,
                                                    snapshots.regret))
    return [{"update": first + j + 1, "goals": goals[j].tolist(),
             "accept": accept[j].tolist(), "regret": regret[j].tolist()}
            for j in range(goals.shape[0])]


# -- the final student --------------------------------------------------------------------------


def maze_gifs(run, loop, protagonist) -> list[Path]:
    """A GIF of the student playing one episode on each evaluation maze
    (``images/final_<maze>.gif``), under the maze's rules as the held-out evaluation plays it."""
    from zone.envs.maze import prefabs
    from zone.envs.maze.env import Maze
    from zone.envs.maze.render import gif_bytes, render_state

    config, paths = run.config, []
    for j, name in enumerate(config.eval.mazes):
        family = prefabs.held_out(name, config.eval.start_direction, config.eval.max_steps)
        level_key, play_key = jax.random.split(jax.random.fold_in(_final_key(config), j))
        level = jax.jit(family.sample)(level_key)
        states = episode_states(play_key, protagonist.params, protagonist.apply_fn,
                                loop.net.initial_carry(1),
                                Maze(max_steps=family.max_steps, view_size=config.maze.view_size),
                                level, config.eval.greedy)
        path = run.run_dir / "images" / f"final_{name}.gif"
        write_atomic(path, gif_bytes([render_state(jax.device_get(s)) for s in states]))
        paths.append(path)
    return paths


def goal_trajectories(run, loop, protagonist) -> list[Path]:
    """The student's paths towards a few goals of the coverage grid
    (``images/final_trajectories.png``)."""
    import matplotlib.pyplot as plt

    from zone.envs.goals import render as goal_figures
    from zone.envs.goals import worlds

    config = run.config
    world = goal_world(config, config.goals.eval_horizon)
    grid = world.coverage_goals()
    picks = grid[np.linspace(0, len(grid) - 1, TRAJECTORY_GOALS).astype(int)]
    net, params = loop.net, loop.learner.params(protagonist)
    paths = []
    for j, goal in enumerate(picks):
        states = episode_states(jax.random.fold_in(_final_key(config), j), params, net.apply,
                                net.initial_carry(1), world, jnp.asarray(goal, jnp.float32),
                                config.eval.greedy)
        paths.append(np.stack([world.position(s) for s in states]))
    fig, ax = plt.subplots(figsize=(3.2, 3.2))
    goal_figures.draw_trajectories(ax, worlds.scene(config.world), paths, picks, world.eps)
    path = run.run_dir / "images" / "final_trajectories.png"
    write_atomic(path, goal_figures.figure_png(fig))
    return [path]


def no_final_picture(run, loop, protagonist) -> list[Path]:
    """No final picture (the goal domains: their goals are drawn every ``images_every``)."""
    return []
