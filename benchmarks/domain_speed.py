"""How fast the goal domains and their curricula run. Prints the machine, then:

- environment steps/s of each domain (``jit(scan(vmap(step)))`` with uniform random actions,
  best of a few calls), at two batch sizes;
- rounds per second and the protagonist's steps/s of each curriculum variant at the ``cpu``
  preset's sizes on a domain (fresh students, so most episodes run to the horizon; the first
  round compiles and is not timed).

    python benchmarks/domain_speed.py [--world point-mass] [--rounds 3] [--steps 200]
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp

from zone import enable_compilation_cache
from zone.bench import machine
from zone.envs.domains import worlds
from zone.run.config import preset, replace_nested
from zone.run.train import build_curriculum

BATCHES = (64, 256)
TIMED_CALLS = 3
VARIANTS = (("paired", "none"), ("paired", "reject"), ("paired", "grad"),
            ("paired", "reject+grad"), ("grad-only", "none"), ("goalgan", "none"),
            ("goalgan", "reject"))


def env_steps_per_second(name: str, batch: int, steps: int) -> float:
    """A domain's steps/s over ``steps`` steps of ``batch`` environments, best of
    ``TIMED_CALLS`` compiled calls."""
    world = worlds.make(name)
    action_dim = world.action_space.shape[0]

    @jax.jit
    def run(key):
        goal_key, reset_key, act_key = jax.random.split(key, 3)
        goals = jax.vmap(lambda k: jax.random.uniform(
            k, (2,), minval=jnp.asarray(world.goal_low), maxval=jnp.asarray(world.goal_high)))(
            jax.random.split(goal_key, batch))
        _, state = jax.vmap(world.reset_to_level)(jax.random.split(reset_key, batch), goals)

        def body(state, k):
            actions = jax.random.uniform(k, (batch, action_dim), minval=-1.0, maxval=1.0)
            _, state, reward, _, _ = jax.vmap(world.step)(jax.random.split(k, batch), state,
                                                          actions)
            return state, reward.sum()

        return jax.lax.scan(body, state, jax.random.split(act_key, steps))[1].sum()

    jax.block_until_ready(run(jax.random.PRNGKey(0)))
    best = float("inf")
    for call in range(TIMED_CALLS):
        started = time.perf_counter()
        jax.block_until_ready(run(jax.random.PRNGKey(call + 1)))
        best = min(best, time.perf_counter() - started)
    return batch * steps / best


def round_speed(world: str, algo: str, zone: str, rounds: int) -> tuple[float, float]:
    """(rounds/s, protagonist steps/s) of a variant at the ``cpu`` preset on ``world``."""
    config = replace_nested(preset("cpu", algo, world), {"zone": zone})
    curriculum = build_curriculum(config)
    state = jax.jit(curriculum.init)(jax.random.PRNGKey(0))
    update = jax.jit(curriculum.update)
    state, metrics, _ = jax.block_until_ready(update(state))
    steps_before = float(metrics["env_steps"])
    started = time.perf_counter()
    for _ in range(rounds):
        state, metrics, _ = update(state)
    jax.block_until_ready(metrics)
    elapsed = time.perf_counter() - started
    return rounds / elapsed, (float(metrics["env_steps"]) - steps_before) / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default="point-mass", choices=worlds.NAMES,
                        help="the domain of the curriculum timings")
    parser.add_argument("--rounds", type=int, default=3, help="timed rounds per variant")
    parser.add_argument("--steps", type=int, default=200, help="timed steps per env call")
    parser.add_argument("--skip-envs", action="store_true")
    args = parser.parse_args()
    enable_compilation_cache()
    print(f"machine: {machine()}")
    if not args.skip_envs:
        for name in worlds.NAMES:
            for batch in BATCHES:
                rate = env_steps_per_second(name, batch, args.steps)
                print(f"env {name:10s} batch {batch:4d}: {rate:12,.0f} steps/s")
    for algo, zone in VARIANTS:
        per_round, steps = round_speed(args.world, algo, zone, args.rounds)
        variant = algo if zone == "none" else f"{algo}+{zone}"
        print(f"round {args.world} {variant:20s} (cpu preset): {per_round:7.3f} rounds/s, "
              f"{steps:9,.0f} protagonist steps/s")


if __name__ == "__main__":
    main()
