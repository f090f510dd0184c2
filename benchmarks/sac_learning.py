"""How fast SAC (zone.learners.sac) updates, and does it learn? Prints the machine, then:

- updates/s at the reference's sizes (actor and critics 2 x 1024, batch 1024) and at a ``cpu`` size
  (2 x 256, batch 256), 1 and K updates per compiled call (``jax.lax.scan`` over ``SAC.update``,
  the batches sampled from a filled replay buffer inside the scan);
- a learning run on a point that must reach a goal on [-1, 1] (obs (x, g), x' = clip(x + 0.25 a),
  reward -|x' - g|, 16-step episodes): the deterministic policy's mean return, and a uniformly
  random policy's, before training and after each stretch of it.

    python benchmarks/sac_learning.py [--updates-per-call 8] [--iterations 4000] [--seed 0]

The learning run uses the reference's settings but the network and batch sizes (the ``cpu``
size) and the seed steps (1,000 instead of 5,000, a quarter of this short run). About 2 minutes
on 2 CPU cores.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp

from zone import enable_compilation_cache
from zone.bench import machine
from zone.learners import replay
from zone.learners.sac import SAC, SACConfig

# The free Ant goal world's sizes (zone.envs.goals.ant: 131 physics values and the 2-D goal; 8
# actuators), so the input layers are of a paper-domain size.
OBS_DIM, ACTION_DIM = 133, 8
SIZES = {
    "reference (2 x 1024, batch 1024)": SACConfig(),
    "cpu (2 x 256, batch 256)": SACConfig(hidden=(256, 256), batch_size=256),
}
# Filled slots of the timing buffer: enough that the batches are spread, small enough for memory.
TIMING_BUFFER = 20_000
TIMED_CALLS = 3

# The point task.
STEP, HORIZON, NUM_ENVS = 0.25, 16, 4
SEED_STEPS = 1000
EVAL_EPISODES = 256
REPORTS = 4
LEARN = SACConfig(hidden=(256, 256), batch_size=256, num_seed_steps=SEED_STEPS)


def updates_per_second(config: SACConfig, updates_per_call: int) -> float:
    """Updates/s of ``updates_per_call`` updates per compiled call, best of ``TIMED_CALLS``."""
    sac = SAC(OBS_DIM, ACTION_DIM, config)
    keys = jax.random.split(jax.random.PRNGKey(0), 4)
    filled = replay.Transition(
        obs=jax.random.normal(keys[0], (TIMING_BUFFER, OBS_DIM)),
        action=jax.random.uniform(keys[1], (TIMING_BUFFER, ACTION_DIM), minval=-1.0, maxval=1.0),
        reward=jax.random.normal(keys[2], (TIMING_BUFFER,)),
        next_obs=jax.random.normal(keys[3], (TIMING_BUFFER, OBS_DIM)),
        not_done=jnp.ones((TIMING_BUFFER,)))
    buffer = replay.add(replay.init(TIMING_BUFFER, OBS_DIM, ACTION_DIM), filled)

    @jax.jit
    def run(state, key):
        def body(state, k):
            sample_key, update_key = jax.random.split(k)
            return sac.update(update_key, state, replay.sample(sample_key, buffer,
                                                               config.batch_size))
        return jax.lax.scan(body, state, jax.random.split(key, updates_per_call))

    state = jax.jit(sac.init)(jax.random.PRNGKey(1))
    state, metrics = jax.block_until_ready(run(state, jax.random.PRNGKey(2)))  # compile, warm up
    best = float("inf")
    for call in range(TIMED_CALLS):
        start = time.perf_counter()
        state, metrics = jax.block_until_ready(run(state, jax.random.PRNGKey(3 + call)))
        best = min(best, time.perf_counter() - start)
    return updates_per_call / best


def point_reset(key, n):
    position_key, goal_key = jax.random.split(key)
    return (jax.random.uniform(position_key, (n,), minval=-1.0, maxval=1.0),
            jax.random.uniform(goal_key, (n,), minval=-1.0, maxval=1.0))


def point_step(x, goal, action):
    x = jnp.clip(x + STEP * action[..., 0], -1.0, 1.0)
    return x, -jnp.abs(x - goal)


def learning_run(iterations: int, seed: int) -> None:
    """SAC on the point task, ``NUM_ENVS`` environments, one update per iteration (one step of
    every environment) once ``SEED_STEPS`` steps are in the buffer; the reference acts with the
    policy during its seed steps too (sac_trainer.py:393-396). Prints the returns as it goes."""
    sac = SAC(2, 1, LEARN)
    seed_iterations = SEED_STEPS // NUM_ENVS
    stretch = (iterations - seed_iterations) // REPORTS

    @jax.jit
    def returns(key, state):
        x0, goal = point_reset(key, EVAL_EPISODES)

        def episode(policy):
            def body(carry, k):
                x, total = carry
                x, reward = point_step(x, goal, policy(k, jnp.stack([x, goal], -1)))
                return (x, total + reward), None
            (_, total), _ = jax.lax.scan(body, (x0, jnp.zeros(EVAL_EPISODES)),
                                         jax.random.split(key, HORIZON))
            return total.mean()

        return (episode(lambda k, obs: sac.act(k, state, obs, deterministic=True)),
                episode(lambda k, obs: jax.random.uniform(k, (EVAL_EPISODES, 1), minval=-1.0,
                                                          maxval=1.0)))

    def iteration(carry, key, learn: bool):
        state, buffer, x, goal, t = carry
        act_key, reset_key, sample_key, update_key = jax.random.split(key, 4)
        obs = jnp.stack([x, goal], -1)
        action = sac.act(act_key, state, obs)
        next_x, reward = point_step(x, goal, action)
        # Time-limit cuts bootstrap: not_done stays 1.
        buffer = replay.add(buffer, replay.Transition(obs, action, reward,
                                                      jnp.stack([next_x, goal], -1),
                                                      jnp.ones(NUM_ENVS)))
        t = t + 1
        new_x, new_goal = point_reset(reset_key, NUM_ENVS)
        cut = t % HORIZON == 0
        x, goal = jnp.where(cut, new_x, next_x), jnp.where(cut, new_goal, goal)
        metrics = {}
        if learn:
            state, metrics = sac.update(update_key, state, replay.sample(sample_key, buffer,
                                                                        LEARN.batch_size))
        return (state, buffer, x, goal, t), metrics

    def scan(learn: bool, length: int):
        return jax.jit(lambda carry, key: jax.lax.scan(lambda c, k: iteration(c, k, learn), carry,
                                                       jax.random.split(key, length)))

    keys = jax.random.split(jax.random.PRNGKey(seed), 5)
    init_key, reset_key, seed_key, learn_key, eval_key = keys
    x, goal = point_reset(reset_key, NUM_ENVS)
    carry = (jax.jit(sac.init)(init_key), replay.init(NUM_ENVS * iterations, 2, 1), x, goal,
             jnp.zeros((), jnp.int32))
    trained, uniform = returns(eval_key, carry[0])
    print(f"point task, {NUM_ENVS} envs, hidden {LEARN.hidden}, batch {LEARN.batch_size}, "
          f"lr {LEARN.actor_lr:g}: random policy {float(uniform):.2f}")
    print(f"  step {0:6d}: return {float(trained):6.2f}")
    started = time.perf_counter()
    carry, _ = scan(False, seed_iterations)(carry, seed_key)
    learn = scan(True, stretch)
    for report, key in enumerate(jax.random.split(learn_key, REPORTS)):
        carry, metrics = learn(carry, key)
        trained, _ = returns(eval_key, carry[0])
        steps = NUM_ENVS * (seed_iterations + (report + 1) * stretch)
        last = {name: float(values[-1]) for name, values in metrics.items()}
        print(f"  step {steps:6d}: return {float(trained):6.2f} (alpha {last['alpha']:.3f}, "
              f"entropy {last['entropy']:.2f}, mean Q {last['q_mean']:.2f}; "
              f"{time.perf_counter() - started:.0f} s)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--updates-per-call", type=int, default=8,
                        help="K: updates in one compiled call (lax.scan)")
    parser.add_argument("--iterations", type=int, default=4000,
                        help="learning run: steps of all the environments together")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    enable_compilation_cache()

    print(f"machine: {machine()}")
    for name, config in SIZES.items():
        # One update per call too: what the scan saves is the per-call dispatch.
        for per_call in sorted({1, args.updates_per_call}):
            rate = updates_per_second(config, per_call)
            print(f"SAC updates, {name}, obs {OBS_DIM}, actions {ACTION_DIM}, "
                  f"{per_call:2d} per call: {rate:8.1f} updates/s")
    learning_run(args.iterations, args.seed)


if __name__ == "__main__":
    main()
