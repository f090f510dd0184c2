"""zone's SAC against sbx-rl's and rejax's, side by side: environment steps/s with one update each.

    python benchmarks/sac_compare.py [--sizes reference,cpu] [--steps N] [--repeats R]
                                     [--libraries zone,sbx,rejax] [--setup] [--venv PATH]

The comparison runs in its own virtual environment (default ``/tmp/zone-sac-compare-venv``, or
``$ZONE_SAC_COMPARE_VENV``), never in zone's: the first run, or any run with ``--setup``, creates
it and installs ``benchmarks/sac_compare_requirements.txt`` (sbx-rl, Stable-Baselines3 and the
CPU PyTorch it needs, rejax, gymnax, and zone's jax/flax/optax/distrax at zone's versions: all of
them co-install on one jax, 0.10.2) plus zone from this checkout (``pip install --no-deps -e``).
This launcher needs nothing but the standard library; it re-runs itself with the venv's Python,
one fresh process per (library, size), so that no library's compiled programs, thread pools or
memory are in another's way, and prints one table, then the results' JSON on the last line.

The task, identical for the three: zone's point-mass world (``PointMassDomain``: obs 6, actions 2
in [-1, 1]) towards the fixed goal ``GOAL``, horizon 1000 (the reference's), an episode ending on
success (within 0.05 of the goal) or at the horizon, then restarting at rest at the origin. One
environment. How each library drives it:

- zone: one jitted program, ``jax.lax.scan`` over steps of (act, world step, new episode where one
  ended, replay add, replay sample, ``SAC.update``), as ``benchmarks/sac_learning.py`` runs it.
  ``SAC.update`` is one compiled update with the twin critics stacked on one axis (vmapped).
- sbx: ``sbx.SAC("MlpPolicy", env).learn(...)``, the ordinary way: ``env`` a ``gymnasium.Env``
  whose ``reset`` and ``step`` call a jitted ``PointMassDomain`` reset/step and hand back numpy
  (Stable-Baselines3 wraps it in ``Monitor`` and ``DummyVecEnv``). Per step its Python loop runs
  a jitted policy sample, the environment, a numpy replay-buffer insert, a replay sample (PyTorch
  tensors, turned into numpy) and the jitted ``_train`` (one critic + actor + temperature update
  in a ``fori_loop`` of length ``gradient_steps`` = 1). Its critics are also vmapped (``nn.vmap``).
- rejax: ``rejax.SAC`` on a gymnax environment class wrapping ``PointMassDomain`` (``step_env``,
  ``reset_env``, ``observation_space``, ``action_space``, ``default_params``); its ``train`` is
  one jitted program (``lax.scan``/``fori_loop`` over train iterations: act, gymnax step with
  auto-reset, buffer extend, and from ``fill_buffer`` on ``num_epochs`` = 1 update).

Settings, the same for the three: one update per environment step once ``LEARNING_STARTS`` =
1,000 steps are in the buffer; batch = the size's; gamma 0.99; tau 0.005 with the target critics
moved after every update (zone's ``target_update_every`` set to 1 here, sbx's default every step,
rejax's ``target_update_freq`` 1 with ``polyak`` = 1 - tau); Adam at lr 1e-4 (zone's reference)
for actor, critics and temperature, betas (0.9, 0.999), eps 1e-8; temperature learned from 0.1
(sbx ``ent_coef="auto_0.1"``; rejax starts log alpha at 0, so a small subclass, ``RejaxSAC``,
sets its initial log alpha to log 0.1 and changes nothing else), target entropy -2; two critics;
actor and each critic ReLU MLPs of the size's hidden layers, the critics on concat(obs, action);
a replay buffer that holds every step of the run (``buffer_steps``: the same
capacity for all three; see rejax's sampling below). Sizes: ``reference`` = 2 x 1024, batch 1024
(zone's reference, CuSP's SAC); ``cpu`` = 2 x 256, batch 256.

What still differs between the three, none of it a change in an update's matrix work:

- update order: zone and sbx step the critics, then the actor against the stepped critics, then
  the temperature (sbx moves the target between its critic and actor steps, zone after all
  three); rejax steps the actor first (against the old critics), then the critics (their target
  from the stepped actor), then the temperature.
- losses' constants: critic loss mse(Q1) + mse(Q2) in zone, half that in sbx and rejax. The
  temperature: zone and rejax minimise alpha * (entropy - target) over log alpha, sbx
  log(alpha) * (entropy - target).
- the policy head: zone one Dense of 2 x A outputs split into mean and log-std, log-std
  tanh-rescaled into [-5, 2]; sbx and rejax two Dense heads, log-std clipped into [-20, 2] (sbx)
  or [-10, 2] (rejax). Initialisation: zone orthogonal (gain 1, the reference's), sbx and rejax
  flax's default lecun-normal.
- time limits: zone and sbx (Stable-Baselines3's ``handle_timeout_termination``) bootstrap across
  a horizon cut; rejax stores ``done`` = terminated or truncated and treats the cut as terminal.
- replay sampling: zone and sbx draw the batch uniformly with replacement; rejax without
  replacement (``jax.random.choice(..., replace=False, p=...)``, an argsort over every slot of
  the buffer at every update, so its cost grows with the capacity: the buffer is sized to the
  run, the smallest that holds it, which favours rejax).
- rejax's optimiser is ``chain(clip(max_grad_norm = inf), adam)``: the clip is an elementwise no-op.
- the first ``LEARNING_STARTS`` steps act uniformly at random in sbx (Stable-Baselines3's warm-up),
  with the policy in zone and rejax; they are outside the timing.

How it is timed (wall clock, after compilation and warm-up, ``--steps`` N per timed stretch, the
best of ``--repeats`` stretches):

- zone: a scan of the 1,000 learning-start steps without updates, then one compiled scan of N steps
  with updates, called once to compile and warm up and then ``repeats`` times timed.
- sbx: ``learn(LEARNING_STARTS + N)`` to fill the buffer, compile ``_train`` and warm up (N steps
  with updates), then ``learn(N, reset_num_timesteps=False)`` timed, ``repeats`` times. Each of
  these calls also pays Stable-Baselines3's ``_setup_learn`` (a few milliseconds).
- rejax: compiles whole training runs, so one program is built, ``train(train_state=ts)`` of
  ``total_timesteps`` = ``eval_freq`` = N (its periodic evaluation replaced by a no-op, the
  initial one skipped) and called on its own output: calls until ``fill_buffer`` is passed and one
  more with updates throughout (compilation and warm-up), then ``repeats`` timed calls, so no
  compilation is inside the timing and no two run lengths need subtracting.

Each measurement also counts the updates done in its timed stretch (one per step, checked), and
the process CPU time of that stretch (a steadier figure than wall time on a shared machine). The
zone measurement adds XLA's FLOP count of one update, and the launcher a 2048^3 matmul rate: their
ratio bounds the steps/s of any library doing the same arithmetic on this machine.

Reading the figures: the three updates are the same arithmetic (XLA counts 34.7 GFLOP per update
at ``reference``, 0.56 at ``cpu``, for zone and rejax alike), each compiled once with both critics
in one vmapped pass, so on a CPU, where the update is compute-bound, what separates the libraries
is the rest of a step: zone's and rejax's steps never leave the compiled program, sbx's go round
its Python loop (policy call, environment, numpy buffer, PyTorch sample, update call), about 1.5
to 2 ms a step here. The ``tiny`` size (2 x 16, batch 16; ``--sizes tiny``) shows that cost alone.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve()
REPO = HERE.parents[1]
REQUIREMENTS = HERE.with_name("sac_compare_requirements.txt")
DEFAULT_VENV = Path(os.environ.get("ZONE_SAC_COMPARE_VENV", "/tmp/zone-sac-compare-venv"))
STAMP = "zone-sac-compare.stamp"

# The task.
GOAL = (0.2, -0.15)
HORIZON = 1000
OBS_DIM, ACTION_DIM = 6, 2
# The settings shared by all three.
LEARNING_STARTS = 1000
GAMMA = 0.99
TAU = 0.005
LR = 1e-4
INIT_ALPHA = 0.1
SIZES = {
    # name: (hidden layers, batch, default timed steps)
    "reference": ((1024, 1024), 1024, 100),
    "cpu": ((256, 256), 256, 2000),
    # Not in the default list: networks so small that the loop's own cost (dispatch, host round
    # trips, the environment, the buffer) is most of a step.
    "tiny": ((16, 16), 16, 2000),
}
LIBRARIES = ("zone", "sbx", "rejax")
TARGET_RATIO = 1.5
VERSION_PACKAGES = ("jax", "jaxlib", "flax", "optax", "distrax", "numpy", "sbx-rl",
                    "stable-baselines3", "torch", "gymnasium", "rejax", "gymnax", "zone-rl")


# -- the environment ----------------------------------------------------------------------------


def venv_python(venv: Path) -> Path:
    return venv / "bin" / "python"


def setup_venv(venv: Path, force: bool) -> Path:
    """The venv's Python, creating the venv and installing the pinned requirements and zone
    (``--no-deps -e``) when ``force``, when it is missing, or when the requirements changed."""
    python = venv_python(venv)
    wanted = hashlib.sha256(REQUIREMENTS.read_bytes() + str(REPO).encode()).hexdigest()
    stamp = venv / STAMP
    if not force and python.exists() and stamp.exists() and stamp.read_text() == wanted:
        return python
    print(f"setting up {venv} (requirements {REQUIREMENTS.name}, zone from {REPO})",
          file=sys.stderr, flush=True)
    if force or not python.exists():
        subprocess.run([sys.executable, "-m", "venv", "--clear", str(venv)], check=True)
    pip = [str(python), "-m", "pip", "install", "--disable-pip-version-check", "-q"]
    subprocess.run(pip + ["-r", str(REQUIREMENTS)], check=True)
    subprocess.run(pip + ["--no-deps", "-e", str(REPO)], check=True)
    stamp.write_text(wanted)
    return python


# -- the measurements (run inside the venv) -----------------------------------------------------


def timed(stretch, updates_done, repeats: int) -> dict:
    """Runs ``stretch()`` (one timed stretch of steps) ``repeats`` times; ``updates_done()`` reads
    the learner's update counter. Returns the fastest stretch's wall seconds, its process CPU
    seconds (all threads) and the updates it did."""
    best = None
    for _ in range(repeats):
        before = updates_done()
        wall, cpu = time.perf_counter(), time.process_time()
        stretch()
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        if best is None or wall < best["seconds"]:
            best = {"seconds": wall, "cpu_seconds": cpu,
                    "updates_in_timed_stretch": updates_done() - before}
    return best


def size_settings(size: str):
    hidden, batch, _ = SIZES[size]
    return hidden, batch


def measure_zone(size: str, steps: int, repeats: int, buffer_steps: int) -> dict:
    import jax
    import jax.numpy as jnp

    from zone.envs.domains.point_mass import PointMassDomain
    from zone.learners import replay
    from zone.learners.sac import SAC, SACConfig

    hidden, batch = size_settings(size)
    config = SACConfig(hidden=hidden, batch_size=batch, actor_lr=LR, critic_lr=LR, alpha_lr=LR,
                       gamma=GAMMA, tau=TAU, target_update_every=1, init_temperature=INIT_ALPHA,
                       replay_capacity=buffer_steps, num_seed_steps=LEARNING_STARTS)
    sac = SAC(OBS_DIM, ACTION_DIM, config)
    world = PointMassDomain(horizon=HORIZON)
    goal = jnp.asarray(GOAL, jnp.float32)

    def step(carry, key, learn: bool):
        state, buffer, obs, world_state = carry
        act_key, world_key, sample_key, update_key = jax.random.split(key, 4)
        action = sac.act(act_key, state, obs[None])[0]
        next_obs, next_state, reward, done, info = world.step(world_key, world_state, action)
        # A horizon cut bootstraps (not_done 1), a success does not.
        buffer = replay.add(buffer, replay.Transition(
            obs[None], action[None], reward[None], next_obs[None],
            (1.0 - info["solved"].astype(jnp.float32))[None]))
        fresh_obs, fresh_state = world.reset_to_level(world_key, goal)
        obs, world_state = jax.tree_util.tree_map(lambda a, b: jnp.where(done, a, b),
                                                  (fresh_obs, fresh_state),
                                                  (next_obs, next_state))
        if learn:
            state, _ = sac.update(update_key, state, replay.sample(sample_key, buffer, batch))
        return (state, buffer, obs, world_state), None

    def program(learn: bool, length: int):
        return jax.jit(lambda carry, key: jax.lax.scan(lambda c, k: step(c, k, learn), carry,
                                                       jax.random.split(key, length))[0])

    init_key, seed_key, *keys = jax.random.split(jax.random.PRNGKey(0), 3 + repeats)
    obs, world_state = world.reset_to_level(init_key, goal)
    carry = (jax.jit(sac.init)(init_key), replay.init(buffer_steps, OBS_DIM, ACTION_DIM), obs,
             world_state)
    carry = jax.block_until_ready(program(False, LEARNING_STARTS)(carry, seed_key))
    learn = program(True, steps)
    run = {"carry": jax.block_until_ready(learn(carry, keys[0])), "keys": iter(keys[1:])}

    def stretch():
        run["carry"] = jax.block_until_ready(learn(run["carry"], next(run["keys"])))

    timing = timed(stretch, lambda: int(run["carry"][0].step), repeats)
    carry = run["carry"]
    # The arithmetic of one update, XLA's count (the same networks and batch as the other two).
    sample = replay.sample(jax.random.PRNGKey(1), carry[1], batch)
    cost = jax.jit(sac.update).lower(jax.random.PRNGKey(2), carry[0], sample).compile() \
        .cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    return {**timing, "buffer_filled": int(carry[1].size),
            "update_gflop": float(cost["flops"]) / 1e9 if cost and "flops" in cost else None}


def point_mass_gymnasium_env():
    """A gymnasium.Env over PointMassDomain: jitted reset and step, numpy out."""
    import gymnasium
    import jax
    import jax.numpy as jnp
    import numpy as np

    from zone.envs.domains.point_mass import PointMassDomain

    world = PointMassDomain(horizon=HORIZON)
    goal = jnp.asarray(GOAL, jnp.float32)

    @jax.jit
    def reset():
        return world.reset_to_level(jax.random.PRNGKey(0), goal)

    @jax.jit
    def step(state, action):
        obs, state, reward, _, info = world.step(jax.random.PRNGKey(0), state, action)
        return obs, state, reward, info["solved"], info["truncated"]

    class PointMassEnv(gymnasium.Env):
        metadata = {"render_modes": []}

        def __init__(self):
            self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
            self.action_space = gymnasium.spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
            self._state = None

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            obs, self._state = reset()
            return np.asarray(obs), {}

        def step(self, action):
            obs, self._state, reward, solved, truncated = step(
                self._state, jnp.asarray(action, jnp.float32))
            return np.asarray(obs), float(reward), bool(solved), bool(truncated), {}

    return PointMassEnv()


def measure_sbx(size: str, steps: int, repeats: int, buffer_steps: int) -> dict:
    import flax.linen as nn
    from sbx import SAC

    hidden, batch = size_settings(size)
    model = SAC("MlpPolicy", point_mass_gymnasium_env(), learning_rate=LR,
                buffer_size=buffer_steps, learning_starts=LEARNING_STARTS, batch_size=batch,
                tau=TAU, gamma=GAMMA, train_freq=1, gradient_steps=1, policy_delay=1,
                ent_coef=f"auto_{INIT_ALPHA}", target_entropy="auto",
                policy_kwargs={"net_arch": list(hidden), "activation_fn": nn.relu,
                               "n_critics": 2},
                seed=0, verbose=0, device="cpu")
    model.learn(total_timesteps=LEARNING_STARTS + steps)  # fill, compile, warm up
    timing = timed(lambda: model.learn(total_timesteps=steps, reset_num_timesteps=False),
                   lambda: model._n_updates, repeats)
    return {**timing, "buffer_filled": int(model.replay_buffer.size())}


def point_mass_gymnax_env():
    """A gymnax Environment (the 0.0.9 interface rejax 0.1.3 uses) over PointMassDomain."""
    import jax.numpy as jnp
    from gymnax.environments import environment, spaces

    from zone.envs.domains.point_mass import PointMassDomain

    world = PointMassDomain(horizon=HORIZON)

    class PointMassGymnax(environment.Environment):
        @property
        def default_params(self):
            return environment.EnvParams(max_steps_in_episode=HORIZON)

        def step_env(self, key, state, action, params):
            # done: success, or the world's own horizon (its info tells which; rejax reads done).
            obs, state, reward, done, info = world.step(key, state, action)
            return obs, state, reward, done, info

        def reset_env(self, key, params):
            return world.reset_to_level(key, jnp.asarray(GOAL, jnp.float32))

        @property
        def name(self):
            return "zone-point-mass"

        @property
        def num_actions(self):
            return ACTION_DIM

        def observation_space(self, params):
            return spaces.Box(-jnp.inf, jnp.inf, (OBS_DIM,), jnp.float32)

        def action_space(self, params):
            return spaces.Box(-1.0, 1.0, (ACTION_DIM,), jnp.float32)

    return PointMassGymnax()


def measure_rejax(size: str, steps: int, repeats: int, buffer_steps: int) -> dict:
    import jax
    import jax.numpy as jnp
    import rejax
    from flax.core.frozen_dict import FrozenDict
    from rejax.algos.algorithm import register_init

    class RejaxSAC(rejax.SAC):
        """rejax's SAC with log alpha starting at log(INIT_ALPHA) instead of 0."""

        @register_init
        def initialize_network_params(self, rng):
            params = super().initialize_network_params(rng)
            alpha = params["alpha_ts"]
            params["alpha_ts"] = alpha.replace(params=FrozenDict(
                {"log_alpha": jnp.log(jnp.asarray(INIT_ALPHA, jnp.float32))}))
            return params

    hidden, batch = size_settings(size)
    env = point_mass_gymnax_env()
    algo = RejaxSAC.create(
        env=env, env_params=env.default_params, total_timesteps=steps, eval_freq=steps,
        skip_initial_evaluation=True, num_envs=1, num_epochs=1, learning_rate=LR, gamma=GAMMA,
        polyak=1.0 - TAU, target_update_freq=1, batch_size=batch, buffer_size=buffer_steps,
        fill_buffer=LEARNING_STARTS, hidden_layer_sizes=hidden,
        agent_kwargs={"activation": "relu"})
    # No periodic evaluation (it would play 128 episodes of up to 1000 steps each call).
    algo = algo.replace(eval_callback=lambda algo, ts, rng: jnp.zeros(()))
    train = jax.jit(lambda ts: algo.train(train_state=ts)[0])

    ts = jax.jit(algo.init_state)(jax.random.PRNGKey(0))
    # Compile; run until the buffer passed fill_buffer, then one stretch with updates throughout.
    while int(ts.global_step) <= LEARNING_STARTS:
        ts = jax.block_until_ready(train(ts))
    run = {"ts": jax.block_until_ready(train(ts))}

    def stretch():
        run["ts"] = jax.block_until_ready(train(run["ts"]))

    timing = timed(stretch, lambda: int(run["ts"].critic_ts.step), repeats)
    return {**timing, "buffer_filled": int(run["ts"].replay_buffer.num_entries)}


MEASURES = {"zone": measure_zone, "sbx": measure_sbx, "rejax": measure_rejax}


def machine_info() -> dict:
    from importlib import metadata

    import jax

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f
                       if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    versions = {}
    for package in VERSION_PACKAGES:
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = None
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "jax_platform": jax.devices()[0].platform, "versions": versions,
            "matmul_gflops": matmul_rate()}


def matmul_rate(n: int = 2048, repeats: int = 5) -> float:
    """fp32 GFLOP/s of an n^3 matrix product under jit, the best of ``repeats``: the rate the
    updates' products can at best run at on this machine."""
    import jax

    a = jax.random.normal(jax.random.PRNGKey(0), (n, n))
    b = jax.random.normal(jax.random.PRNGKey(1), (n, n))
    product = jax.jit(lambda a, b: a @ b)
    jax.block_until_ready(product(a, b))
    best = math.inf
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(product(a, b))
        best = min(best, time.perf_counter() - start)
    return 2 * n**3 / best / 1e9


# -- the launcher -------------------------------------------------------------------------------


def run_child(python: Path, extra: list[str]) -> dict:
    """Runs this script under ``python`` with ``extra`` arguments; returns the JSON it prints on
    its ``RESULT`` line, or {"error": ...} with the tail of its output."""
    process = subprocess.run([str(python), str(HERE), *extra], cwd=REPO, text=True,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    for line in reversed(process.stdout.splitlines()):
        if line.startswith("RESULT "):
            return json.loads(line[len("RESULT "):])
    tail = "\n".join(process.stdout.splitlines()[-25:])
    return {"error": f"exit {process.returncode}: {tail}"}


def print_table(info: dict, results: list[dict]) -> None:
    v = info.get("versions", {})
    print(f"machine: {info.get('cpu')}, {info.get('cores')} cores, Python {info.get('python')}, "
          f"jax {v.get('jax')} on {info.get('jax_platform')}")
    print("versions: " + ", ".join(f"{k} {val}" for k, val in v.items()))
    print(f"task: zone PointMassDomain, goal {GOAL}, horizon {HORIZON}, 1 env, 1 update/step "
          f"after {LEARNING_STARTS} steps, gamma {GAMMA}, tau {TAU}, lr {LR:g}, alpha0 "
          f"{INIT_ALPHA}")
    header = (f"{'library':8s} {'size':10s} {'net':>8s} {'batch':>5s} {'steps':>6s} "
              f"{'seconds':>8s} {'steps/s':>9s} {'zone/this':>9s} {'CPU ms/step':>11s}")
    print(header)
    print("-" * len(header))
    for result in results:
        hidden, batch, _ = SIZES[result["size"]]
        net = "x".join([str(len(hidden)), str(hidden[0])])
        if "error" in result:
            print(f"{result['library']:8s} {result['size']:10s} {net:>8s} {batch:5d} "
                  f"failed: {result['error'].splitlines()[-1] if result['error'] else ''}")
            continue
        ratio = result.get("zone_ratio")
        ratio_text = "-" if ratio is None else f"{ratio:.2f}x"
        cpu_ms = 1e3 * result["cpu_seconds"] / result["steps"]
        print(f"{result['library']:8s} {result['size']:10s} {net:>8s} {batch:5d} "
              f"{result['steps']:6d} {result['seconds']:8.2f} {result['steps_per_s']:9.1f} "
              f"{ratio_text:>9s} {cpu_ms:11.2f}")
    peak = info.get("matmul_gflops")
    for result in results:
        if result.get("library") == "zone" and result.get("update_gflop") and peak:
            print(f"{result['size']}: one update is {result['update_gflop']:.3g} GFLOP (XLA's "
                  f"count); at the matmul peak measured here ({peak:.0f} GFLOP/s) no library "
                  f"doing that arithmetic passes {peak / result['update_gflop']:.1f} steps/s; "
                  f"zone runs at {result['steps_per_s'] * result['update_gflop']:.0f} GFLOP/s")
    for result in results:
        if result.get("library") != "zone" and result.get("zone_ratio") is not None:
            met = "met" if result["zone_ratio"] >= TARGET_RATIO else "NOT met"
            print(f"target zone >= {TARGET_RATIO}x {result['library']} at {result['size']}: "
                  f"{met} ({result['zone_ratio']:.2f}x)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="reference,cpu",
                        help=f"comma-separated, of {', '.join(SIZES)}")
    parser.add_argument("--steps", type=int, default=None,
                        help="environment steps per timed stretch (default: "
                             + ", ".join(f"{k} {v[2]}" for k, v in SIZES.items()) + ")")
    parser.add_argument("--repeats", type=int, default=1,
                        help="timed stretches per measurement; the best counts")
    parser.add_argument("--libraries", default=",".join(LIBRARIES))
    parser.add_argument("--setup", action="store_true",
                        help="(re)create the venv and install the pinned requirements first")
    parser.add_argument("--venv", type=Path, default=DEFAULT_VENV)
    # Internal: one measurement, or the machine's description, inside the venv.
    parser.add_argument("--measure", choices=LIBRARIES, help=argparse.SUPPRESS)
    parser.add_argument("--size", choices=list(SIZES), help=argparse.SUPPRESS)
    parser.add_argument("--buffer", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--info", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()

    if args.info:
        print("RESULT " + json.dumps(machine_info()), flush=True)
        return
    if args.measure:
        result = MEASURES[args.measure](args.size, args.steps, args.repeats, args.buffer)
        print("RESULT " + json.dumps(result), flush=True)
        return

    sizes = [s.strip() for s in args.sizes.split(",") if s.strip()]
    libraries = [name.strip() for name in args.libraries.split(",") if name.strip()]
    for name in sizes:
        if name not in SIZES:
            parser.error(f"unknown size {name!r}; choose from {', '.join(SIZES)}")
    for name in libraries:
        if name not in LIBRARIES:
            parser.error(f"unknown library {name!r}; choose from {', '.join(LIBRARIES)}")
    python = setup_venv(args.venv, args.setup)
    info = run_child(python, ["--info"])

    results = []
    for size in sizes:
        steps = args.steps or SIZES[size][2]
        # Every step of the longest run fits (rejax's warm-up rounds the learning starts up to
        # whole stretches); the same capacity for the three.
        buffer_steps = (math.ceil((LEARNING_STARTS + 1) / steps) + 1 + args.repeats) * steps
        zone_rate = None
        for library in libraries:
            print(f"measuring {library} at {size} ({steps} timed steps) ...", file=sys.stderr,
                  flush=True)
            started = time.perf_counter()
            result = run_child(python, ["--measure", library, "--size", size, "--steps",
                                        str(steps), "--repeats", str(args.repeats), "--buffer",
                                        str(buffer_steps)])
            result.update(library=library, size=size, steps=steps, buffer_steps=buffer_steps,
                          wall_s=round(time.perf_counter() - started, 1))
            if "error" not in result:
                result["steps_per_s"] = steps / result["seconds"]
                if library == "zone":
                    zone_rate = result["steps_per_s"]
                print(f"  {result['steps_per_s']:.1f} steps/s "
                      f"({result['updates_in_timed_stretch']} updates timed; "
                      f"{result['wall_s']} s in all)", file=sys.stderr, flush=True)
            else:
                print(f"  failed: {result['error']}", file=sys.stderr, flush=True)
            results.append(result)
        for result in results:
            if (result["size"] == size and "error" not in result and zone_rate is not None
                    and result["library"] != "zone"):
                result["zone_ratio"] = zone_rate / result["steps_per_s"]

    print_table(info, results)
    print(json.dumps({"machine": info, "goal": GOAL, "horizon": HORIZON,
                      "learning_starts": LEARNING_STARTS, "results": results}))


if __name__ == "__main__":
    main()
