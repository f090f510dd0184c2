"""The evaluation cases of a goal domain: named goal samplers, in domain or out of it.

CuSP (yuqingd/cusp ``envs/SelfPlay.py``, ``get_test_cases`` and ``generate_eval_goals``)
evaluates the protagonist on a list of test cases per domain: ``random`` (uniform on the
teacher's box, in domain), ``random_OOD`` (the domain's out-of-domain region) and, for some
domains, fixed goals such as ``top_right_OOD``. A domain lists its cases with ``test_cases()``;
each case draws ``n`` goals for ``n`` evaluation episodes, so a fixed goal is played ``n`` times
(the reference plays 10 episodes per case whatever it is: a domain with a random start or a
random goal replacement gives different episodes on one goal).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import jax
import jax.numpy as jnp

# ``sample(key, n) -> (n, goal_dim)`` float32 goals.
GoalSampler = Callable[[jax.Array, int], jax.Array]


@dataclass(frozen=True)
class TestCase:
    """A named evaluation case: ``sample(key, n)`` draws its n goals (n, goal_dim);
    ``out_of_domain`` says whether it counts towards ``eval/ood/*`` or ``eval/in/*``."""

    __test__ = False  # not a pytest class

    name: str
    out_of_domain: bool
    sample: GoalSampler


def uniform(low, high) -> GoalSampler:
    """Goals uniform on the box [low, high] (per coordinate)."""
    low, high = tuple(low), tuple(high)

    def sample(key: jax.Array, n: int) -> jax.Array:
        return jax.random.uniform(key, (n, len(low)), minval=jnp.asarray(low, jnp.float32),
                                  maxval=jnp.asarray(high, jnp.float32))

    return sample


def fixed(goal) -> GoalSampler:
    """The same goal n times."""
    goal = tuple(goal)

    def sample(key: jax.Array, n: int) -> jax.Array:
        del key
        return jnp.tile(jnp.asarray(goal, jnp.float32), (n, 1))

    return sample


def in_domain(low, high) -> TestCase:
    """CuSP's ``random`` case: uniform on the teacher's box."""
    return TestCase("random", False, uniform(low, high))
