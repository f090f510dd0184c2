"""Where one PAIRED update's time goes, at the paper configuration, against its FLOP floor.

    python benchmarks/profile_paired.py

Times each part on its own (compiled, best of a few runs): the teacher's 52-step editor
rollout, one forward and one forward + backward pass of the teacher's PPO loss over its 32 x 52
steps, the three big products of that pass on their own, the students' rollouts and updates,
and the per-task gradient norms; then the whole update, plain and with REJECT+GRAD, against the
floor that the FLOP count and the measured 2048^3 product rate give.
"""

import jax
import jax.numpy as jnp

from zone.learners import ppo
from zone.scores import gradient_norms
from zone.bench import PAIRED_BENCHMARKS, _time, machine, matmul_rate, update_flops
from zone.curricula.on_policy import student_at
from zone.run.config import TrainConfig, replace_nested
from zone.run.train import build_curriculum


def main():
    config = replace_nested(TrainConfig(), PAIRED_BENCHMARKS["paired"])
    curriculum = build_curriculum(config)
    state = jax.jit(curriculum.init)(jax.random.PRNGKey(0))
    teacher, k = curriculum.teacher, config.num_levels
    key = jax.random.PRNGKey(1)

    propose = jax.jit(lambda s, key: teacher.propose(key, s, k))
    levels, proposal = propose(state.teacher, key)
    teacher_batch = ppo.make_batch(proposal.trajectory, proposal.end, config.paired.ppo)
    teacher_loss = lambda p: ppo.loss(p, teacher.net.apply, teacher_batch, config.paired.ppo)[0]

    rollouts = jax.jit(lambda params, key: jax.vmap(curriculum._rollout, in_axes=(0, 0, None))(
        jax.random.split(key, 2), params, levels))
    trajectories, ends = rollouts(state.students.params, key)
    train = jax.jit(lambda students, key: jax.vmap(curriculum._train_student)(
        jax.random.split(key, 2), students, trajectories, ends, jnp.broadcast_to(jnp.arange(k), (2, k))))
    batch = ppo.make_batch(student_at(trajectories, 0), student_at(ends, 0), config.ppo)
    grad_norms = jax.jit(lambda p: gradient_norms(curriculum._loss, p, batch))

    steps, width = teacher_batch.advantages.size, teacher.net.num_cells * config.paired.net.conv_filters + 60
    x = jax.random.normal(key, (steps, width))
    w = jax.random.normal(key, (width, 4 * config.paired.net.lstm_size))
    g = jax.random.normal(key, (steps, 4 * config.paired.net.lstm_size))
    parts = {
        "teacher rollout (52 editor steps, 32 envs)": _time(propose, state.teacher, key, repeats=3),
        "teacher PPO loss: forward": _time(jax.jit(teacher_loss), state.teacher.params, repeats=3),
        "teacher PPO loss: forward + backward": _time(jax.jit(jax.grad(teacher_loss)),
                                                      state.teacher.params, repeats=3),
        f"  input projection x @ W ({steps}x{width}x{w.shape[1]})": _time(jax.jit(jnp.dot), x, w, repeats=3),
        "  weight gradient x^T @ dG": _time(jax.jit(lambda x, g: x.T @ g), x, g, repeats=3),
        "  input gradient dG @ W^T": _time(jax.jit(lambda g, w: g @ w.T), g, w, repeats=3),
        "students' rollouts (2 x 256 steps, 32 envs)": _time(rollouts, state.students.params, key, repeats=3),
        "students' PPO updates (2 x 5 epochs)": _time(train, state.students, key, repeats=3),
        "per-task gradient norms (GRAD)": _time(grad_norms, state.protagonist.params, repeats=3),
    }
    print(f"machine: {machine()}")
    for name, seconds in parts.items():
        print(f"{name:52s} {seconds * 1e3:8.0f} ms")
    peak = matmul_rate(2048, 2048, 2048) * 1e9
    for name in PAIRED_BENCHMARKS:
        variant = replace_nested(TrainConfig(), PAIRED_BENCHMARKS[name])
        curriculum = build_curriculum(variant)
        state = jax.jit(curriculum.init)(jax.random.PRNGKey(0))
        whole = _time(jax.jit(curriculum.run, static_argnums=1).lower(state, 1).compile(), state, repeats=2)
        flops = update_flops(variant)
        floor = flops / peak
        print(f"whole update, {name:38s} {whole * 1e3:8.0f} ms = "
              f"{curriculum.steps_per_update / whole:,.0f} protagonist steps/s")
        print(f"  {flops / 1e9:,.0f} GFLOP at the {peak / 1e9:.0f} GFLOP/s peak: floor {floor * 1e3:.0f} ms "
              f"= {curriculum.steps_per_update / floor:,.0f} steps/s; measured is {whole / floor:.2f}x the floor")


if __name__ == "__main__":
    main()
