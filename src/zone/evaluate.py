"""Held-out evaluation: the student's first episode on each of a batch of tasks, in any world;
and its solve rate and return on named maze families.

Each episode plays one task from the policy's initial state until the episode ends (goal or
the world's step limit). Actions are sampled from the policy unless ``greedy`` (the mode).
Worlds with equal settings share one compiled program.
"""

from __future__ import annotations

import functools
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from zone.envs.maze import prefabs
from zone.envs.maze.env import Maze
from zone.learners.rollout import add_time_axis


def act(key, policy, greedy: bool):
    """An action from a policy distribution: its mode if ``greedy``, else a sample."""
    return policy.mode() if greedy else policy.sample(seed=key)


@functools.partial(jax.jit, static_argnames=("apply_fn", "world", "greedy"))
def run_episodes(key, params, tasks, initial_carry, *, apply_fn: Callable, world, greedy: bool):
    """Plays the first episode on each of N tasks (a batched pytree) in ``world``, from the
    policy's ``initial_carry`` for N environments, until every one has ended (the world's time
    limit bounds it). Returns (returns (N,), solved (N,), lengths (N,): the steps played)."""
    n = jax.tree_util.tree_leaves(tasks)[0].shape[0]
    obs, state = jax.vmap(world.reset_to_level)(jax.random.split(key, n), tasks)

    def step(carry, step_key):
        obs, state, policy_carry, first, finished, returns, solved, lengths = carry
        act_key, env_key = jax.random.split(step_key)
        policy, _, policy_carry = apply_fn(params, add_time_axis(obs), first[None], policy_carry)
        actions = act(act_key, policy[0], greedy)
        obs, state, reward, done, info = jax.vmap(world.step)(jax.random.split(env_key, n),
                                                              state, actions)
        live = ~finished
        returns = returns + jnp.where(live, reward, 0.0)
        solved = solved | (live & info["solved"])
        lengths = lengths + live
        return (obs, state, policy_carry, jnp.zeros_like(first), finished | done, returns,
                solved, lengths), None

    init = (obs, state, initial_carry, jnp.ones(n, jnp.bool_), jnp.zeros(n, jnp.bool_),
            jnp.zeros(n, jnp.float32), jnp.zeros(n, jnp.bool_), jnp.zeros(n, jnp.int32))
    (*_, returns, solved, lengths), _ = jax.lax.scan(step, init,
                                                     jax.random.split(key, world.max_steps))
    return returns, solved, lengths


@functools.partial(jax.jit, static_argnames=("family_name", "n", "start_direction"))
def sample_levels(key, family_name: str, n: int, start_direction: str = "random"):
    family = prefabs.held_out(family_name, start_direction)
    return jax.vmap(family.sample)(jax.random.split(key, n))


def evaluate(key, params, apply_fn: Callable, initial_carry: Callable, view_size: int,
             mazes: tuple[str, ...], episodes: int, greedy: bool = False,
             start_direction: str = "random", max_steps: int | None = None) -> dict[str, float]:
    """``eval/<maze>/solve_rate`` and ``eval/<maze>/return`` for each named maze family, under
    the protocol ``start_direction`` and ``max_steps`` name (``prefabs.held_out``);
    ``initial_carry(n)`` is the policy's starting state for n environments."""
    results = {}
    for i, name in enumerate(mazes):
        family = prefabs.held_out(name, start_direction, max_steps)
        level_key, play_key = jax.random.split(jax.random.fold_in(key, i))
        levels = sample_levels(level_key, name, episodes, start_direction)
        returns, solved, _ = run_episodes(play_key, params, levels, initial_carry(episodes),
                                       apply_fn=apply_fn, greedy=greedy,
                                       world=Maze(max_steps=family.max_steps, view_size=view_size))
        results[f"eval/{name}/solve_rate"] = float(np.mean(np.asarray(solved)))
        results[f"eval/{name}/return"] = float(np.mean(np.asarray(returns)))
    return results


def goal_success_rates(key, params, apply_fn: Callable, initial_carry: Callable, world, goals,
                       episodes: int, greedy: bool = False) -> jax.Array:
    """Each goal's (N, d) success rate over ``episodes`` first episodes of the student on it in
    ``world`` (its step limit bounds them): (N,). Over the evaluation grid with the evaluation's
    episode length, their mean is Goal GAN's coverage; Goal GAN+REJECT scores its goals so."""
    n = goals.shape[0]
    repeated = jnp.tile(jnp.asarray(goals, jnp.float32), (episodes, 1))
    _, solved, _ = run_episodes(key, params, repeated, initial_carry(n * episodes),
                                apply_fn=apply_fn, world=world, greedy=greedy)
    return solved.reshape(episodes, n).mean(0)


def domain_evaluation(key, params, apply_fn: Callable, world, episodes: int,
                      greedy: bool = True) -> dict[str, float]:
    """A goal domain's held-out evaluation (CuSP's ``SACTrainer.evaluate``): ``episodes``
    episodes on each of the world's ``test_cases()``, the first episode on each goal drawn, the
    deterministic action unless ``greedy`` is off. Returns ``eval/<case>/success`` and
    ``eval/<case>/return`` (the undiscounted dense return) per case, and their means over the
    out-of-domain cases' episodes (``eval/ood/*``) and the in-domain ones' (``eval/in/*``).
    ``apply_fn`` reads (params, obs, first, carry) as the policy networks do and needs no carry
    (``SAC.evaluation_apply``)."""
    cases = world.test_cases()
    goals = jnp.concatenate([case.sample(jax.random.fold_in(key, i), episodes)
                             for i, case in enumerate(cases)])
    returns, solved, _ = run_episodes(jax.random.fold_in(key, len(cases)), params, goals, None,
                                      apply_fn=apply_fn, world=world, greedy=greedy)
    returns = np.asarray(returns).reshape(len(cases), episodes)
    solved = np.asarray(solved).reshape(len(cases), episodes).astype(np.float64)
    results = {}
    for case, case_returns, case_solved in zip(cases, returns, solved):
        results[f"eval/{case.name}/success"] = float(case_solved.mean())
        results[f"eval/{case.name}/return"] = float(case_returns.mean())
    for group, out_of_domain in (("ood", True), ("in", False)):
        rows = [i for i, case in enumerate(cases) if case.out_of_domain == out_of_domain]
        if rows:
            results[f"eval/{group}/success"] = float(solved[rows].mean())
            results[f"eval/{group}/return"] = float(returns[rows].mean())
    return results


@functools.partial(jax.jit, static_argnames=("apply_fn", "world", "greedy"))
def _play_episode(key, params, initial_carry, task, *, apply_fn: Callable, world, greedy: bool):
    """One episode on ``task`` as one compiled loop that stops when it ends. Returns the world
    states stacked in a (max_steps + 1, ...) buffer, start first, and how many of them it
    filled (the rest are the start state again)."""
    obs, state = world.reset_to_level(key, task)
    buffer = jax.tree_util.tree_map(
        lambda x: jnp.broadcast_to(x, (world.max_steps + 1,) + x.shape), state)

    def playing(carry):
        *_, steps, done, _ = carry
        return (steps < world.max_steps) & ~done

    def step(carry):
        key, obs, state, policy_carry, steps, _, buffer = carry
        key, step_key = jax.random.split(key)
        act_key, env_key = jax.random.split(step_key)
        policy, _, policy_carry = apply_fn(params, add_time_axis(add_time_axis(obs)),
                                           (steps == 0)[None, None], policy_carry)
        action = act(act_key, policy[0, 0], greedy)
        obs, state, _, done, _ = world.step(env_key, state, action)
        buffer = jax.tree_util.tree_map(lambda b, x: b.at[steps + 1].set(x), buffer, state)
        return key, obs, state, policy_carry, steps + 1, done, buffer

    start = (key, obs, state, initial_carry, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.bool_),
             buffer)
    *_, steps, _, buffer = jax.lax.while_loop(playing, step, start)
    return buffer, steps + 1


def episode_states(key, params, apply_fn: Callable, initial_carry, world, task,
                   greedy: bool = False) -> list:
    """The world states of one episode on ``task``, start to end (host arrays), for pictures
    and GIFs; ``initial_carry`` is the policy's starting state for one environment."""
    buffer, length = jax.device_get(_play_episode(key, params, initial_carry, task,
                                                  apply_fn=apply_fn, world=world, greedy=greedy))
    return [jax.tree_util.tree_map(lambda b: b[t], buffer) for t in range(int(length))]


def print_eval_table(results: dict[str, float], title: str) -> None:
    """Prints ``eval/<maze>/<metric>`` results as a table, one row per maze (a goal domain's:
    per test case and the ood/in means; a goal world's: ``eval/coverage``)."""
    from rich.console import Console
    from rich.table import Table

    if "eval/coverage" in results:
        table = Table(title=title)
        table.add_column("coverage", justify="right")
        table.add_row(f"{results['eval/coverage']:.3f}")
        Console().print(table)
        return
    # A goal domain's cases report success (eval/<case>/success), the mazes a solve rate.
    rate = "success" if any(k.endswith("/success") for k in results) else "solve_rate"
    table = Table(title=title)
    first = "case" if rate == "success" else "maze"
    for column in (first, rate.replace("_", " "), "return"):
        table.add_column(column, justify="left" if column == first else "right")
    names = dict.fromkeys(k.split("/")[1] for k in results if k.startswith("eval/"))
    for name in names:
        table.add_row(name, f"{results[f'eval/{name}/{rate}']:.3f}",
                      f"{results[f'eval/{name}/return']:.3f}")
    Console().print(table)
