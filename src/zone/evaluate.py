"""Held-out evaluation: the student's solve rate and return on named maze families.

Each episode plays one freshly sampled level of the family from a zero LSTM state until the
episode ends (goal or the family's step limit); an episode counts as solved when its return is
positive. Actions are sampled from the policy unless ``greedy``. Families of the same shape and
step limit share one compiled program.
"""

from __future__ import annotations

import functools
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from zone.envs.maze import prefabs
from zone.envs.maze.env import Maze
from zone.envs.maze.level import Level
from zone.lstm import LSTMCarry
from zone.rollout import add_time_axis


def _act(key, logits, greedy: bool):
    return jnp.argmax(logits, -1) if greedy else jax.random.categorical(key, logits)


@functools.partial(jax.jit, static_argnames=("apply_fn", "lstm_size", "max_steps", "view_size", "greedy"))
def run_episodes(key, params, levels: Level, *, apply_fn: Callable, lstm_size: int,
                 max_steps: int, view_size: int, greedy: bool):
    """Plays the first episode on each of N levels. Returns (returns (N,), solved (N,))."""
    env = Maze(max_steps=max_steps, view_size=view_size)
    n = levels.agent_dir.shape[0]
    obs, state = jax.vmap(env.reset_to_level)(jax.random.split(key, n), levels)

    def step(carry, step_key):
        obs, state, lstm, first, finished, returns, solved = carry
        logits, _, lstm = apply_fn(params, add_time_axis(obs), first[None], lstm)
        actions = _act(step_key, logits[0], greedy)
        obs, state, reward, done, info = jax.vmap(env.step)(jax.random.split(step_key, n), state, actions)
        live = ~finished
        returns = returns + jnp.where(live, reward, 0.0)
        solved = solved | (live & info["solved"])
        return (obs, state, lstm, jnp.zeros_like(first), finished | done, returns, solved), None

    init = (obs, state, LSTMCarry.zeros(n, lstm_size), jnp.ones(n, jnp.bool_),
            jnp.zeros(n, jnp.bool_), jnp.zeros(n, jnp.float32), jnp.zeros(n, jnp.bool_))
    (_, _, _, _, _, returns, solved), _ = jax.lax.scan(step, init, jax.random.split(key, max_steps))
    return returns, solved


@functools.partial(jax.jit, static_argnames=("family_name", "n"))
def sample_levels(key, family_name: str, n: int) -> Level:
    return jax.vmap(prefabs.get(family_name).sample)(jax.random.split(key, n))


def evaluate(key, params, apply_fn: Callable, lstm_size: int, view_size: int,
             mazes: tuple[str, ...], episodes: int, greedy: bool = False) -> dict[str, float]:
    """``eval/<maze>/solve_rate`` and ``eval/<maze>/return`` for each named maze family."""
    results = {}
    for i, name in enumerate(mazes):
        family = prefabs.get(name)
        level_key, play_key = jax.random.split(jax.random.fold_in(key, i))
        levels = sample_levels(level_key, name, episodes)
        returns, solved = run_episodes(play_key, params, levels, apply_fn=apply_fn,
                                       lstm_size=lstm_size, max_steps=family.max_steps,
                                       view_size=view_size, greedy=greedy)
        results[f"eval/{name}/solve_rate"] = float(np.mean(np.asarray(solved)))
        results[f"eval/{name}/return"] = float(np.mean(np.asarray(returns)))
    return results


@functools.partial(jax.jit, static_argnames=("apply_fn", "max_steps", "view_size", "greedy"))
def _episode_step(key, params, obs, state, lstm, first, *, apply_fn: Callable, max_steps: int,
                  view_size: int, greedy: bool):
    env = Maze(max_steps=max_steps, view_size=view_size)
    logits, _, lstm = apply_fn(params, add_time_axis(add_time_axis(obs)), first[None, None], lstm)
    action = _act(key, logits[0, 0], greedy)
    obs, state, _, done, info = env.step(key, state, action)
    return obs, state, lstm, done, info["solved"]


def episode_states(key, params, apply_fn: Callable, lstm_size: int, level: Level,
                   max_steps: int, view_size: int, greedy: bool = False) -> list:
    """The world states of one episode on ``level``, start to end, for pictures and GIFs."""
    obs, state = Maze(max_steps=max_steps, view_size=view_size).reset_to_level(key, level)
    states, lstm, first = [state], LSTMCarry.zeros(1, lstm_size), jnp.ones((), jnp.bool_)
    for _ in range(max_steps):
        key, step_key = jax.random.split(key)
        obs, next_state, lstm, done, solved = _episode_step(
            step_key, params, obs, state, lstm, first, apply_fn=apply_fn, max_steps=max_steps,
            view_size=view_size, greedy=greedy)
        first = jnp.zeros((), jnp.bool_)
        if bool(done):
            if bool(solved):  # auto-replay moved the agent back: show it on the goal
                states.append(state.replace(agent_pos=level.goal_pos))
            break
        states.append(next_state)
        state = next_state
    return states


def print_eval_table(results: dict[str, float], title: str) -> None:
    """Prints ``eval/<maze>/<metric>`` results as a table, one row per maze."""
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title)
    for column in ("maze", "solve rate", "return"):
        table.add_column(column, justify="left" if column == "maze" else "right")
    mazes = dict.fromkeys(k.split("/")[1] for k in results if k.startswith("eval/"))
    for maze in mazes:
        table.add_row(maze, f"{results[f'eval/{maze}/solve_rate']:.3f}",
                      f"{results[f'eval/{maze}/return']:.3f}")
    Console().print(table)
