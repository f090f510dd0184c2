"""Speed of the ant worlds (zone.envs.goals): environment steps per second of the native backend's
host stepping alone (``NativeBatch.advance``, random actions) at 64 and 1,024 environments; the
native world in the student's rollout as training runs it (``rollout.collect_on_tasks``, one
compiled scan with the Goal GAN student's Gaussian MLP policy 64x64 tanh choosing every action)
at 64, 200 (the paper's 100,000-step batches of 500-step episodes) and 1,024 environments; MJX
at 64; and mujoco.rollout's bare stepping (state only, no observation) as the floor the native
backend is measured against.

    python benchmarks/ant_speed.py [--seconds 5] [--no-mjx]
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout as mujoco_rollout

from zone.learners import rollout
from zone.bench import machine
from zone.envs.goals.ant import ANT_TASKS, build_model
from zone.envs.goals.native import AntNative
from zone.nets.mlp import GaussianMLPPolicy

MJX_ENVS = 64
MJX_STEPS = 50
ROLLOUT_STEPS = 100
TASK = "ant"


def timed_steps(step, seconds: float) -> float:
    """Runs ``step()`` (which returns its number of environment steps) for about ``seconds``,
    after one warm-up call; returns environment steps per second."""
    step()
    count, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        count += step()
    return count / (time.perf_counter() - start)


def goals_for(num_envs: int, rng: np.random.Generator) -> np.ndarray:
    task = ANT_TASKS[TASK]
    return rng.uniform(task.goal_low, task.goal_high, (num_envs, 2))


def native_random(num_envs: int, seconds: float) -> float:
    """The host's batched stepping alone: ``NativeBatch.advance`` on its own output."""
    world = AntNative(TASK)
    rng = np.random.default_rng(0)
    bits = np.tile(np.asarray(world.reset_to_level(None, np.zeros(2))[1].physics), (num_envs, 1))
    controls = rng.uniform(-150, 150, (64, num_envs, world.model.nu))
    counter = iter(range(10 ** 12))

    def step():
        nonlocal bits
        bits, _ = world.host.advance(bits, controls[next(counter) % len(controls)])
        return num_envs

    return timed_steps(step, seconds)


def native_with_policy(num_envs: int, seconds: float) -> float:
    """The student's rollout: ``collect_on_tasks`` over the native world, policy in the loop."""
    world = AntNative(TASK)
    net = GaussianMLPPolicy(world.action_space.shape[0])
    params = net.init(jax.random.key(0), world.example_observation()[None, None])
    goals = jnp.asarray(goals_for(num_envs, np.random.default_rng(0)), jnp.float32)
    collect = jax.jit(lambda key: rollout.collect_on_tasks(
        key, world, net.apply, params, (), goals, ROLLOUT_STEPS)[0].rewards.sum())
    counter = iter(range(10 ** 12))

    def step():
        collect(jax.random.key(next(counter))).block_until_ready()
        return num_envs * ROLLOUT_STEPS

    return timed_steps(step, seconds)


def rollout_floor(num_envs: int, seconds: float) -> float:
    """mujoco.rollout, one step per call: MuJoCo's step alone, without the forward pass and
    contact forces the observation needs after it."""
    model = build_model(TASK)
    nthread = os.cpu_count() or 1
    datas = [mujoco.MjData(model) for _ in range(nthread)]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    start = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, start, 0)
    state0 = np.zeros(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, start, state0, spec)
    states = np.tile(state0, (num_envs, 1))
    out = np.zeros((num_envs, 1, state0.size))
    sensors = np.zeros((num_envs, 1, model.nsensordata))
    controls = np.random.default_rng(0).uniform(-150, 150, (64, num_envs, 1, model.nu))
    models = [model] * num_envs
    counter = iter(range(10 ** 12))
    with mujoco_rollout.Rollout(nthread=nthread) as runner:
        def step():
            runner.rollout(models, datas, states, controls[next(counter) % len(controls)],
                           nstep=1, state=out, sensordata=sensors, skip_checks=True)
            states[:] = out[:, 0]
            return num_envs

        return timed_steps(step, seconds)


def mjx_random(num_envs: int, seconds: float) -> tuple[float, float]:
    """(environment steps/s, compile seconds) of jit(scan(vmap(step))) with random actions."""
    from zone.envs.goals.ant import AntMJX

    world = AntMJX(TASK)
    task = world.task
    keys = jax.random.split(jax.random.key(0), num_envs)
    goals = jax.random.uniform(jax.random.key(1), (num_envs, 2), minval=jnp.array(task.goal_low),
                               maxval=jnp.array(task.goal_high))
    _, state = jax.jit(jax.vmap(world.reset_to_level))(keys, goals)

    @jax.jit
    def run(state, key):
        def body(carry, _):
            state, key = carry
            key, action_key = jax.random.split(key)
            actions = jax.random.uniform(action_key, (num_envs, world.model.nu), minval=-1.0)
            _, state, _, done, _ = jax.vmap(world.step)(keys, state, actions)
            return (state, key), done.sum()
        (state, key), _ = jax.lax.scan(body, (state, key), None, length=MJX_STEPS)
        return state, key

    start = time.perf_counter()
    carry = jax.block_until_ready(run(state, jax.random.key(2)))
    compile_seconds = time.perf_counter() - start

    def step():
        nonlocal carry
        carry = jax.block_until_ready(run(*carry))
        return num_envs * MJX_STEPS

    return timed_steps(step, seconds), compile_seconds


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="timing per measurement")
    parser.add_argument("--no-mjx", action="store_true", help="skip MJX (a minute to compile)")
    args = parser.parse_args()
    print(f"machine: {machine()}; mujoco {mujoco.__version__}")
    for num_envs in (64, 1024):
        print(f"native host stepping, random actions, {num_envs:5d} envs: "
              f"{native_random(num_envs, args.seconds):9,.0f} steps/s")
    for num_envs in (64, 200, 1024):
        print(f"native world, student rollout (policy in the loop), {num_envs:5d} envs: "
              f"{native_with_policy(num_envs, args.seconds):9,.0f} steps/s")
    for num_envs in (64, 1024):
        print(f"mujoco.rollout floor (state only), {num_envs:5d} envs: "
              f"{rollout_floor(num_envs, args.seconds):9,.0f} steps/s")
    if not args.no_mjx:
        rate, compile_seconds = mjx_random(MJX_ENVS, args.seconds)
        print(f"MJX, random actions, {MJX_ENVS:5d} envs: {rate:9,.0f} steps/s "
              f"(compile {compile_seconds:.0f} s)")


if __name__ == "__main__":
    main()
