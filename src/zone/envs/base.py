"""The world interface every environment in zone implements (the maze, the editor, and the
goal worlds to come), so that the curriculum, the learners and the run factory never name a
particular world.

A world is an object with pure functions over flax ``struct`` pytrees:

- ``reset_to_level(key, task) -> (obs, state)``: start an episode on a task (a maze level, a
  goal); the editor, whose episode builds a task, has ``reset(key)`` instead.
- ``step(key, state, action) -> (obs, state, reward, done, info)``: ``info`` holds ``solved``
  and ``truncated`` (bool) for the episode statistics. A world's step never starts a new
  episode: it returns the state the step reached, and ``with_new_episodes`` wraps it for
  rollouts that go on past an episode's end.
- ``restart(key, state) -> (obs, state)``: a new episode on the task ``state`` was playing
  (episode replay, MiniGrid's auto-reset; a world may do it more cheaply than a reset).
- ``observation_space`` / ``action_space``: what the networks read and emit (``Discrete`` or
  ``Box``); ``example_observation()``: one observation with the right shapes and dtypes, zeros,
  for initialising networks without running the world.
- ``task_metrics(tasks) -> dict`` of scalars describing a batch of tasks (a maze's wall share
  and shortest path, a goal's distance), logged under ``teacher/``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Optional, Protocol

import jax

from zone import tree

# The key for the episode that follows a finished one is folded from the step's key with this.
NEW_EPISODE_STREAM = 1


@dataclass(frozen=True)
class Discrete:
    """Actions (or values) 0 .. n - 1."""

    n: int


@dataclass(frozen=True)
class Box:
    """Real vectors of ``shape`` in [low, high] (per coordinate, broadcast)."""

    shape: tuple[int, ...]
    low: float = float("-inf")
    high: float = float("inf")


class World(Protocol):
    observation_space: Any
    action_space: Discrete | Box

    def example_observation(self) -> Any: ...

    def step(self, key: jax.Array, state: Any, action: jax.Array): ...

    def restart(self, key: jax.Array, state: Any): ...


class GoalWorld(World, Protocol):
    """A world whose tasks are goals, points of a box (the goal worlds of ``zone.envs.goals`` and
    the goal domains of ``zone.envs.domains``): what the goal loops (``zone.curricula``) and the
    run's evaluation and pictures need beyond ``World``. Equal worlds hash equal (a world is a
    static argument of ``jit``: ``TaskWorld`` gives it).

    - ``reset_to_level(key, goal (d,)) -> (obs, state)``; ``max_steps``: the horizon.
    - ``goal_low``, ``goal_high``: the teacher's box (d,).
    - ``achieved(obs (..., D)) -> (..., d)``: the goal coordinates an observation has reached
      (the GANs' pretraining and on-policy states).
    - ``task_metrics(goals (K, d)) -> dict`` of scalars, logged under ``teacher/``.
    - A goal world (the goal-list loop) also gives ``feasible(goals (N, d)) -> (N,) bool`` (in
      the free space), ``coverage_goals() -> (M, d)`` (the held-out grid of ``eval/coverage``),
      ``position(state) -> (2,)`` and ``eps``, the distance that reaches a goal (the pictures'
      paths).
    - A goal domain (the SAC loops) also gives ``test_cases()``: its held-out goals, in and out
      of the training distribution (``zone.evaluate.domain_evaluation``).
    """

    max_steps: int
    goal_low: Any
    goal_high: Any

    def reset_to_level(self, key: jax.Array, goal: jax.Array): ...

    def achieved(self, obs: jax.Array) -> jax.Array: ...

    def task_metrics(self, goals: jax.Array) -> dict: ...


class TaskWorld:
    """The accessors every world set by a frozen task dataclass shares (the ants, the MuJoCo
    goal domains): equality and hashing by type and task (so a world can be a static argument
    of ``jit``), the horizon, the teacher's goal box, and a zero example observation. The
    class sets ``task`` (with ``horizon``, ``goal_low``, ``goal_high``) and
    ``observation_space``."""

    task: Any
    observation_space: Box

    def __eq__(self, other):
        return type(other) is type(self) and other.task == self.task

    def __hash__(self):
        return hash((type(self), self.task))

    @property
    def max_steps(self) -> int:
        """The episode limit: the task's horizon."""
        return self.task.horizon

    @property
    def goal_low(self) -> tuple[float, ...]:
        return self.task.goal_low

    @property
    def goal_high(self) -> tuple[float, ...]:
        return self.task.goal_high

    def example_observation(self) -> jax.Array:
        """A zero observation of the observation space's shape, float32."""
        import jax.numpy as jnp
        return jnp.zeros(self.observation_space.shape, jnp.float32)


def with_new_episodes(world: World, next_task: Optional[Callable[[jax.Array], Any]] = None
                      ) -> Callable:
    """One environment's step that starts a new episode where one ends: on the same task (episode
    replay), or with ``next_task(key) -> task`` on a fresh one (DR as ucl-dark/paired runs it,
    goals drawn from a teacher's list). The step returns the new episode's first observation, as
    rollouts want; ``reward``, ``done`` and ``info`` are the finished step's."""
    def step(key, state, action):
        obs, state, reward, done, info = world.step(key, state, action)
        episode_key = jax.random.fold_in(key, NEW_EPISODE_STREAM)
        if next_task is None:
            fresh = world.restart(episode_key, state)
        else:
            fresh = world.reset_to_level(episode_key, next_task(episode_key))
        obs, state = tree.where(done, fresh, (obs, state))
        return obs, state, reward, done, info

    return step


def add_batch_axes(obs, *sizes: int):
    """An observation with leading axes of ``sizes`` (e.g. (1, 1) for a network's (T, B) input),
    every field broadcast."""
    return jax.tree_util.tree_map(lambda x: jax.numpy.broadcast_to(x, sizes + x.shape), obs)
