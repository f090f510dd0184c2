"""Where one DR update's time goes, at the paper configuration, against its FLOP floor.

    python benchmarks/profile_update.py

Times each part of the update on its own (best of several runs, compiled), then sets the whole
against the floor that the matrix-product FLOPs and the measured product rates give.
"""

import jax
import jax.numpy as jnp

from zone.learners import ppo, rollout
from zone.bench import (DR_BENCHMARKS, _time, machine, matmul_rate, student_flops_per_transition,
                         update_flops)
from zone.nets.lstm import LSTMCarry, lstm_recurrence
from zone.run.config import preset, replace_nested
from zone.run.train import build_curriculum


def main():
    # The update's parts on levels replayed for the whole rollout (dcd's DR).
    config = replace_nested(preset("paper", "dr"), DR_BENCHMARKS["dr-dcd"])
    curriculum = build_curriculum(config)
    state = curriculum.init(jax.random.PRNGKey(0))
    student, net = state.protagonist, curriculum.net
    k, t, h = config.num_levels, config.ppo.num_steps, config.student.lstm_size
    levels, _ = curriculum.teacher.propose(jax.random.PRNGKey(1), (), k)

    collect = jax.jit(lambda p, key: rollout.collect_on_tasks(key, curriculum.env, student.apply_fn, p,
                                                              net.initial_carry(k), levels, t))
    trajectory, end = collect(student.params, jax.random.PRNGKey(2))
    batch = ppo.make_batch(trajectory, end, config.ppo)
    loss = lambda p: ppo.loss(p, student.apply_fn, batch, config.ppo)[0]
    gates = jax.random.normal(jax.random.PRNGKey(3), (t, k, 4 * h))
    w_hh = student.params["params"]["core"]["lstm_hh"]
    carry = LSTMCarry.zeros(k, h)
    recurrence = lambda g, w: lstm_recurrence(g, w, trajectory.resets, carry)[0]
    inputs = jax.random.normal(jax.random.PRNGKey(4), (t * k, 149))
    w_in = jax.random.normal(jax.random.PRNGKey(5), (149, 4 * h))

    parts = {
        "rollout (256 steps, 32 envs)": _time(collect, student.params, jax.random.PRNGKey(2)),
        "PPO epoch: forward": _time(jax.jit(loss), student.params),
        "PPO epoch: forward + backward": _time(jax.jit(jax.grad(loss)), student.params),
        "  LSTM recurrence forward": _time(jax.jit(recurrence), gates, w_hh),
        "  LSTM recurrence forward + backward": _time(
            jax.jit(jax.grad(lambda g, w: recurrence(g, w).sum(), argnums=(0, 1))), gates, w_hh),
        "  LSTM input projection (8192x149x1024)": _time(jax.jit(jnp.dot), inputs, w_in),
    }
    single = jax.jit(curriculum.run, static_argnums=1).lower(state, 1).compile()
    whole = _time(single, state, repeats=3)
    scanned = jax.jit(curriculum.run, static_argnums=1).lower(state, 2).compile()
    in_scan = _time(scanned, state, repeats=2) / 2

    print(f"machine: {machine()}")
    for name, seconds in parts.items():
        print(f"{name:44s} {seconds * 1e3:8.1f} ms")
    print(f"{'whole update (measured)':44s} {whole * 1e3:8.1f} ms  = {k * t / whole:,.0f} steps/s")
    print(f"{'  the same update inside a lax.scan of two':44s} {in_scan * 1e3:8.1f} ms  = "
          f"{k * t / in_scan:,.0f} steps/s")

    sequential_rate = matmul_rate(k, h, 4 * h) * 1e9
    batched_rate = matmul_rate(t * k, 405, 4 * h) * 1e9
    recurrent = 2 * k * h * 4 * h * t                      # one pass of h @ W_hh over the rollout
    rollout_step = 2 * k * (149 + h) * 4 * h * t           # the rollout's per-step LSTM products
    passes = 2 * config.ppo.epochs                         # forward and backward per epoch
    sequential = rollout_step + passes * recurrent
    batched = update_flops(config) - sequential
    floor = sequential / sequential_rate + batched / batched_rate
    print(f"FLOPs per update {update_flops(config) / 1e9:.0f} G: sequential 32-row products "
          f"{sequential / 1e9:.0f} G at {sequential_rate / 1e9:.0f} GFLOP/s, batched "
          f"{batched / 1e9:.0f} G at {batched_rate / 1e9:.0f} GFLOP/s")
    print(f"floor {floor * 1e3:.0f} ms/update = {k * t / floor:,.0f} steps/s; measured is "
          f"{whole / floor:.1f}x the floor (per-transition forward FLOPs "
          f"{student_flops_per_transition(config):,})")


if __name__ == "__main__":
    main()
