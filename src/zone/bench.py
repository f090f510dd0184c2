"""Speed on this machine: ``zone bench`` prints each figure with the machine it was taken on.

- matmul: the fp32 matrix-product rate at 2048^3 (the peak the others are compared against) and
  at 32 x 405 x 1024 (one LSTM step of 32 environments).
- env: environment-only steps/s, random actions, ``jit(scan(vmap(step)))``, 32 and 256 envs.
- lstm: the student's PPO pass through the LSTM recurrence (T=256, B=32, H=256), forward and
  backward, hand-written backward vs autodiff through ``lax.scan``.
- dr, dr-dcd: domain-randomisation training at the paper configuration (32 levels x 256 steps,
  LSTM 256, 5 PPO epochs): student steps/s, and the GFLOP/s that the update's matrix products
  amount to (``update_flops``), against the measured matmul peak. ``dr`` draws a new level
  after every episode (the paper preset, ucl-dark's DR); ``dr-dcd`` replays each level for the
  whole rollout (dcd's DR, what the earlier figures measured).
- paired, paired+reject+grad: PAIRED at the paper configuration (teacher: 22.5M weights, 32
  editor episodes of 52 steps, 5 PPO epochs; two students), protagonist steps/s, GFLOP/s, and
  the peak resident memory of a fresh process that builds, compiles and runs it. ``paired`` is
  plain PAIRED (no per-task gradient norms at all); ``paired+reject+grad`` the full variant.
- seeds: aggregate student steps/s of 1 seed and of 8 seeds trained in one program (``vmap``
  over the seed axis), DR and PAIRED at the ``cpu`` preset.
- point: the point-mass mazes alone, random actions, 64 and 1,024 environments, with the walls'
  contacts (the reference) and without; and the student's rollout with its policy in the loop.
- goalgan, goalgan+reject: Goal GAN's outer iteration at the paper configuration on the point
  U-maze (5 TRPO steps of 20,000 student steps, 300 goals, 300 GAN iterations): seconds per
  iteration and student steps/s, and the paper run's 299 iterations at that rate.
- ant: the free Ant student's rollout at the paper configuration (200 environments x 500 steps,
  native MuJoCo, policy in the loop); ``benchmarks/ant_speed.py`` has the other ant figures.
- goalgan-ant: Goal GAN's outer iteration on the free Ant at the paper configuration (5 TRPO
  steps of 100,000 steps, 450,000 labelling steps, 250 GAN iterations): minutes, not in the
  default list.
"""

from __future__ import annotations

import functools
import math
import os
import platform
import time

import jax
import jax.numpy as jnp

from zone.envs.maze.editor import Editor
from zone.envs.maze.env import NUM_ACTIONS, Maze
from zone.nets.lstm import LSTMCarry, lstm_recurrence, lstm_recurrence_autodiff
from zone.run.config import TrainConfig, preset, replace_nested
from zone.run.loops import build_curriculum, updates_for

# DR as issue 2 timed it: the update alone, without the per-task gradient-norm diagnostics; with
# the paper preset's new level per episode, and with dcd's one level per rollout.
_NO_DIAGNOSTICS = {"grad": {"log_norms": "off"}}
DR_BENCHMARKS = {
    "dr": _NO_DIAGNOSTICS,
    "dr-dcd": {**_NO_DIAGNOSTICS, "dr": {"new_level_per_episode": False}},
}
# The replay teachers ``zone bench`` times at their paper configuration (JaxUED's maze_plr.py),
# after enough updates to fill the buffer to its replay threshold (steady state, where updates
# replay): the same window JaxUED's own script is timed over (benchmarks/jaxued_plr_sps.py).
REPLAY_BENCHMARKS = ("robust-plr", "plr", "accel")


def replay_fill_updates(config: TrainConfig) -> int:
    """Updates of new levels before a replay teacher's buffer reaches its minimum fill."""
    return math.ceil(config.plr.capacity * config.plr.min_fill / config.num_levels)


# The PAIRED variants ``zone bench`` times, as config overrides of the paper configuration.
PAIRED_BENCHMARKS = {
    "paired": {"algo": "paired", "zone": "none", "grad": {"log_norms": "off"}},
    "paired+reject+grad": {"algo": "paired", "zone": "reject+grad"},
}


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), or what the platform says."""
    try:
        with open("/proc/cpuinfo") as f:
            return next(line.split(":", 1)[1].strip() for line in f
                        if line.startswith("model name"))
    except (OSError, StopIteration):
        return platform.processor() or platform.machine()


def machine() -> str:
    cpu = cpu_model()
    return (f"{cpu}, {os.cpu_count()} cores, jax {jax.__version__} on "
            f"{jax.devices()[0].platform}")


def _time(fn, *args, repeats: int = 5) -> float:
    """Best wall time of ``repeats`` calls after one warm-up call."""
    jax.block_until_ready(fn(*args))
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - start)
    return best


def matmul_rate(m: int, k: int, n: int) -> float:
    """fp32 GFLOP/s of an (m, k) @ (k, n) product."""
    a = jax.random.normal(jax.random.PRNGKey(0), (m, k))
    b = jax.random.normal(jax.random.PRNGKey(1), (k, n))
    seconds = _time(jax.jit(jnp.dot), a, b, repeats=10)
    return 2 * m * k * n / seconds / 1e9


def env_steps_per_second(num_envs: int, num_steps: int = 1000) -> float:
    """Environment-only steps/s on random 15x15 levels with uniformly random actions."""
    env, editor = Maze(), Editor(13, 13, 25)
    keys = jax.random.split(jax.random.PRNGKey(0), num_envs)
    cells = jax.random.randint(jax.random.PRNGKey(1), (num_envs, editor.num_steps), 0, editor.num_cells)
    # Compiled, as a run builds its levels: the build op by op is most of this benchmark's time.
    _, states = jax.jit(jax.vmap(lambda k, c: env.reset_to_level(k, editor.build(k, c))))(keys, cells)

    @jax.jit
    def run(states, key):
        def body(states, k):
            actions = jax.random.randint(k, (num_envs,), 0, NUM_ACTIONS)
            obs, states, reward, done, _ = jax.vmap(env.step)(jax.random.split(k, num_envs), states, actions)
            # Consume the observation too, or XLA drops its computation as dead code.
            return states, reward.sum() + done.sum() + obs.image.sum() + obs.agent_dir.sum()
        return jax.lax.scan(body, states, jax.random.split(key, num_steps))

    seconds = _time(run, states, jax.random.PRNGKey(2))
    return num_envs * num_steps / seconds


def lstm_pass_us_per_step(recurrence, steps: int = 256, batch: int = 32, hidden: int = 256) -> float:
    """Microseconds per environment step of forward + backward through the recurrence."""
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    gates = jax.random.normal(keys[0], (steps, batch, 4 * hidden))
    w_hh = jax.random.normal(keys[1], (hidden, 4 * hidden)) * 0.05
    resets = jax.random.bernoulli(keys[2], 0.02, (steps, batch))

    @jax.jit
    def grad(gates, w_hh):
        def loss(gates, w_hh):
            hs, _ = recurrence(gates, w_hh, resets, LSTMCarry.zeros(batch, hidden))
            return jnp.sum(hs)
        return jax.grad(loss, argnums=(0, 1))(gates, w_hh)

    return _time(grad, gates, w_hh) / (steps * batch) * 1e6


def student_flops_per_transition(config: TrainConfig) -> int:
    """Matrix-product FLOPs of one forward pass of the student on one step (conv, direction
    embedding, LSTM input and recurrent products, heads); elementwise work is not counted."""
    s, view = config.student, config.maze.view_size
    conv_out = (view - 2) ** 2
    inputs = conv_out * s.conv_filters + s.direction_embedding
    macs = (conv_out * 9 * 3 * s.conv_filters + 4 * s.direction_embedding
            + (inputs + s.lstm_size) * 4 * s.lstm_size
            + 2 * s.lstm_size * s.head_size + s.head_size * (7 + 1))
    return 2 * macs


def teacher_flops_per_step(config: TrainConfig) -> int:
    """Matrix-product FLOPs of one forward pass of the PAIRED teacher on one editor step."""
    net, maze = config.paired.net, config.maze
    conv_out = maze.height * maze.width
    editor_steps = config.paired.num_walls + 2
    inputs = conv_out * net.conv_filters + net.time_embedding + config.paired.noise_dim
    macs = (conv_out * 9 * 3 * net.conv_filters + (editor_steps + 1) * net.time_embedding
            + (inputs + net.lstm_size) * 4 * net.lstm_size
            + 2 * net.lstm_size * net.head_size + net.head_size * (conv_out + 1))
    return 2 * macs


def update_flops(config: TrainConfig) -> float:
    """FLOPs of one update: per learner the rollout's forward pass, then per epoch a forward
    and a backward pass (counted as twice the forward). PAIRED counts two students and the
    teacher; per-task gradient norms add one forward and backward pass of the protagonist."""
    student_steps = config.num_levels * config.ppo.num_steps
    per_student = student_steps * student_flops_per_transition(config) * (1 + 3 * config.ppo.epochs)
    if config.algo == "dr":
        total = per_student
    else:
        teacher_steps = config.num_levels * (config.paired.num_walls + 2)
        total = (2 * per_student + teacher_steps * teacher_flops_per_step(config)
                 * (1 + 3 * config.paired.ppo.epochs))
    if config.logs_grad_norms:
        total += student_steps * student_flops_per_transition(config) * 3
    return total


def training_rate(config: TrainConfig, updates: int, seeds: int | None = None,
                  warmup: int = 1) -> tuple[float, float, float]:
    """(student steps/s, seconds per update, GFLOP per update) for ``config``, run as the
    trainer runs it: compiled chunks of ``config.updates_per_chunk`` updates, back to back,
    after ``warmup`` untimed ones. With ``seeds`` that many seeds train in one program
    (``vmap``) and steps/s is their sum."""
    curriculum = build_curriculum(config)
    chunk = config.updates_per_chunk
    run = functools.partial(curriculum.run, num_updates=chunk)
    # Initialised eagerly, as the trainer does (Trainer._initial_state says why).
    if seeds is None:
        state = curriculum.init(jax.random.PRNGKey(0))
    else:
        state = jax.vmap(curriculum.init)(jax.random.split(jax.random.PRNGKey(0), seeds))
        run = jax.vmap(run)
    compiled = jax.jit(run).lower(state).compile()
    for _ in range(warmup):  # first-touch allocations; a replay teacher's buffer filling
        state, metrics, _ = compiled(state)
    jax.block_until_ready(metrics)
    chunks = max(1, updates // chunk)
    start = time.perf_counter()
    for _ in range(chunks):
        state, metrics, _ = compiled(state)
    jax.block_until_ready(metrics)
    seconds = (time.perf_counter() - start) / (chunks * chunk)
    copies = seeds or 1
    # The FLOPs model is the on-policy loop's (PPO students on the maze).
    flops = copies * update_flops(config) / 1e9 if config.loop == "on_policy" else 0.0
    return copies * curriculum.steps_per_update / seconds, seconds, flops


def _measure_in_fresh_process(name: str, updates: int, queue) -> None:
    import resource

    config = replace_nested(TrainConfig(), PAIRED_BENCHMARKS[name])
    sps, seconds, gflop = training_rate(config, updates)
    peak_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e9
    queue.put((sps, seconds, gflop, peak_gb))


def paired_rate(name: str, updates: int) -> tuple[float, float, float, float]:
    """(protagonist steps/s, s/update, GFLOP/update, peak resident GB) of a PAIRED variant,
    measured in a fresh process so the peak memory is that run's alone."""
    import multiprocessing

    context = multiprocessing.get_context("spawn")
    queue = context.Queue()
    worker = context.Process(target=_measure_in_fresh_process, args=(name, updates, queue))
    worker.start()
    result = queue.get()
    worker.join()
    return result


def point_steps_per_second(num_envs: int, wall_contacts: bool, num_steps: int = 200) -> float:
    """Point-mass U-maze steps/s with uniformly random actions, ``jit(scan(vmap(step)))``."""
    from zone.envs.goals import PointMaze

    world = PointMaze("u-maze", wall_contacts=wall_contacts)
    goals = jax.random.uniform(jax.random.PRNGKey(0), (num_envs, 2), minval=-1.0, maxval=5.0)
    _, states = jax.vmap(world.reset_to_level)(jax.random.split(jax.random.PRNGKey(1), num_envs),
                                               goals)

    @jax.jit
    def run(states, key):
        def body(states, k):
            actions = jax.random.uniform(k, (num_envs, 2), minval=-1.0, maxval=1.0)
            obs, states, reward, done, _ = jax.vmap(world.step)(
                jax.random.split(k, num_envs), states, actions)
            return states, reward.sum() + done.sum() + obs.sum()
        return jax.lax.scan(body, states, jax.random.split(key, num_steps))

    return num_envs * num_steps / _time(run, states, jax.random.PRNGKey(2))


def goal_rollout_rate(config: TrainConfig) -> float:
    """Student steps/s of one training rollout of the Goal GAN student, policy in the loop."""
    from zone.learners import rollout

    curriculum = build_curriculum(config)
    state = curriculum.init(jax.random.PRNGKey(0))
    params = curriculum.learner.params(state.student)
    goals = jax.random.uniform(jax.random.PRNGKey(1), (curriculum.num_envs, 2), minval=-1.0,
                               maxval=5.0)
    collect = jax.jit(lambda p, key: rollout.collect_on_tasks(
        key, curriculum.env, curriculum.net.apply, p, curriculum.net.initial_carry(len(goals)),
        goals, curriculum.num_steps)[0].rewards.sum())
    return curriculum.num_envs * curriculum.num_steps / _time(collect, params,
                                                              jax.random.PRNGKey(2), repeats=3)


def run_benchmarks(what: tuple[str, ...], updates: int = 3) -> dict:
    print(f"machine: {machine()}")
    results = {}
    if "matmul" in what or any(name in what for name in DR_BENCHMARKS):
        results["matmul_peak"] = matmul_rate(2048, 2048, 2048)
        print(f"matmul fp32 2048^3:           {results['matmul_peak']:8.1f} GFLOP/s (peak)")
        results["matmul_lstm_step"] = matmul_rate(32, 405, 1024)
        print(f"matmul fp32 32x405x1024:      {results['matmul_lstm_step']:8.1f} GFLOP/s")
    if "env" in what:
        for n in (32, 256):
            results[f"env_{n}"] = env_steps_per_second(n)
            print(f"env only, {n:3d} envs:           {results[f'env_{n}']:10,.0f} steps/s")
    if "lstm" in what:
        results["lstm_custom_us"] = lstm_pass_us_per_step(lstm_recurrence)
        results["lstm_autodiff_us"] = lstm_pass_us_per_step(lstm_recurrence_autodiff)
        print(f"LSTM pass T=256 B=32 H=256:   {results['lstm_custom_us']:8.1f} us/step hand-written "
              f"backward, {results['lstm_autodiff_us']:.1f} us/step autodiff")
    for name, overrides in DR_BENCHMARKS.items():
        if name not in what:
            continue
        sps, seconds, gflop = training_rate(replace_nested(preset("paper", "dr"), overrides), updates)
        results.update({f"{name}_sps": sps, f"{name}_seconds_per_update": seconds,
                        f"{name}_gflop_per_update": gflop})
        rate = gflop / seconds
        print(f"{name + ', paper config:':30s}{sps:10,.0f} student steps/s ({seconds:.2f} s/update, "
              f"{gflop:.0f} GFLOP/update = {rate:.0f} GFLOP/s, "
              f"{100 * rate / results['matmul_peak']:.0f}% of the matmul peak)")
    for name in PAIRED_BENCHMARKS:
        if name not in what:
            continue
        sps, seconds, gflop, peak_gb = paired_rate(name, updates)
        results.update({f"{name}_sps": sps, f"{name}_seconds_per_update": seconds,
                        f"{name}_gflop_per_update": gflop, f"{name}_peak_gb": peak_gb})
        print(f"{name + ', paper config:':30s}{sps:10,.0f} protagonist steps/s ({seconds:.2f} s/update, "
              f"{gflop:.0f} GFLOP/update = {gflop / seconds:.0f} GFLOP/s), peak memory {peak_gb:.2f} GB")
    for name in REPLAY_BENCHMARKS:
        if name not in what:
            continue
        config = replace_nested(preset("paper", name), {"grad": {"log_norms": "off"}})
        fill = replay_fill_updates(config)
        sps, seconds, _ = training_rate(config, updates, warmup=fill)
        results.update({f"{name}_sps": sps, f"{name}_seconds_per_update": seconds})
        print(f"{name + ', paper config:':30s}{sps:10,.0f} student steps/s ({seconds:.2f} s/update "
              f"over {updates} updates after the {fill} that fill the buffer)")
    if "seeds" in what:
        for algo in ("dr", "paired"):
            config = preset("cpu", algo)
            one, _, _ = training_rate(config, updates)
            eight, _, _ = training_rate(config, updates, seeds=8)
            results.update({f"seeds_{algo}_1": one, f"seeds_{algo}_8": eight})
            print(f"{algo} at the cpu preset, seeds in one program: 1 seed {one:9,.0f} steps/s, "
                  f"8 seeds {eight:9,.0f} steps/s in all ({eight / one:.2f}x)")
    if "point" in what:
        for contacts in (True, False):
            for n in (64, 1024):
                name = f"point_{'contacts' if contacts else 'no_contacts'}_{n}"
                results[name] = point_steps_per_second(n, contacts)
                print(f"point U-maze, {n:4d} envs, {'with' if contacts else 'no  '} contacts: "
                      f"{results[name]:12,.0f} steps/s")
        results["point_student_rollout"] = goal_rollout_rate(preset("paper", "goalgan"))
        print(f"point U-maze, student rollout (100 envs x 200 steps, policy in the loop): "
              f"{results['point_student_rollout']:10,.0f} steps/s")
    if "ant" in what:
        results["ant_student_rollout"] = goal_rollout_rate(preset("paper", "goalgan", "ant"))
        print(f"free Ant, student rollout (200 envs x 500 steps, native, policy in the loop): "
              f"{results['ant_student_rollout']:10,.0f} steps/s")
    for name, world in (("goalgan", None), ("goalgan+reject", None), ("goalgan-ant", "ant")):
        if name not in what:
            continue
        config = replace_nested(preset("paper", "goalgan", world),
                                {"zone": name.partition("+")[2] or "none"})
        iterations = updates_for(config)
        sps, seconds, _ = training_rate(config, updates)
        results.update({f"{name}_sps": sps, f"{name}_seconds_per_update": seconds})
        print(f"{name + ', paper config:':30s}{sps:10,.0f} student steps/s ({seconds:.2f} s per "
              f"outer iteration; {iterations} iterations: {iterations * seconds / 60:.1f} min)")
    if "paired" in what and "paired+reject+grad" in what:
        overhead = results["paired+reject+grad_seconds_per_update"] / results["paired_seconds_per_update"] - 1
        results["reject_grad_overhead"] = overhead
        print(f"REJECT+GRAD on top of PAIRED:  {100 * overhead:+.1f}% time per update")
    return results
