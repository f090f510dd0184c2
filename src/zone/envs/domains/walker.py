"""Du et al.'s (CuSP) walker goal domain on native MuJoCo: dm_control's planar walker reaching a
goal (x, z) of its root, a pure world on ``zone.envs.mujoco_host``.

The reference is yuqingd/cusp: ``envs/registry.py`` builds ``dmc2gym.make("walker", "walk")``
wrapped in ``envs/SelfPlay.py``'s ``SelfPlayEnvWalker``; the model is the installed dm_control's
``suite/walker.xml`` (loaded from the package, not copied). The rules, with the reference's lines:

- Start standing at rest: qpos = qvel = 0 (``SelfPlay.py:369-370`` ``set_init_qpos_qvel``, set by
  ``sim_update_qpos_qvel`` at ``:227-230`` after dm_control's randomised reset, then a forward
  pass): no start noise, zero warm start.
- One action: clipped to [-1, 1] (``SelfPlay.py:425``; dmc2gym's affine map onto the motors'
  ctrlrange [-1, 1] is the identity), held for ``_CONTROL_TIMESTEP = .025`` (dm_control
  ``suite/walker.py:30``), i.e. 10 physics steps of the model's 0.0025 s Euler.
- The achieved point is qpos[:2] = (rootz, rootx) (``SelfPlay.py:385``; the root's slide joints
  are ordered z, x in walker.xml: a displacement from the standing pose). The teacher's goal is
  (x, z); ``set_goal`` swaps it to (z, x) (``SelfPlay.py:374-377``) and that is what is compared
  and observed.
- Success: |dz| < 0.5 and |dx| < 0.1, strictly, in that (z, x) order (``SelfPlay.py:435-438``);
  the episode ends on success (``:452``). Reward: minus the L2 distance, every step (``:446``).
- Observation (``full_state_with_goal``, what the SAC agents read, ``agents/sac_trainer.py:396``):
  (rootz, rootx) (2), dm_control's ``orientations`` (the xx, xz entries of the 7 bodies' xmat: 14),
  ``height`` (the torso's z: 1), ``velocity`` (qvel: 9), the goal as (z, x) (2): 28 values.
- Goals: the teacher's box x in [-1, 10], z in [-0.2, 0.2] (``SelfPlay.py:399``); the test goals
  ``random_OOD`` uniform on x in [12, 20], z in [-0.2, 0.2] (``:57-58``, ``:94-98``) and the fixed
  ``top_right_OOD`` (20, 0.2) and ``right_mid_OOD`` (20, 0) (``:36``, ``:124-129``, ``:154-159``).
- Horizon: ``range(max_episode_steps - 1)`` steps per episode with ``num_steps_bob = 1000``
  (``agents/sac_trainer.py:392``, ``config/train.yaml:29-30``): 999 (a field of ``WalkerTask``).

The reference compares in float64; here the rules run in JAX on the float32 readout (the physics
itself is float64, bit for bit dm_control's), so a state within a float32 rounding of a success
boundary may be judged differently.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from zone.envs.base import Box, TaskWorld
from zone.envs.domains import cases
from zone.envs.mujoco_host import NativePhysics

WALKER_XML = "walker.xml"
TORSO = "torso"
# dm_control suite/walker.py:30.
CONTROL_TIMESTEP = 0.025
# dmc2gym's action space over the motors' ctrlrange [-1, 1] (SelfPlay.py:425 clips to it).
ACTION_LIMIT = 1.0
GOAL_SIZE = 2
# qpos[:2] is (rootz, rootx): the reference's achieved point, in its (z, x) order.
ROOT_ZX = (0, 1)
# dm_control walker's orientations: the 'xx' and 'xz' entries of each row-major 3x3 xmat.
XMAT_XX, XMAT_XZ = 0, 2
XMAT_SIZE = 9
XPOS_SIZE = 3
Z = 2
# SelfPlay.py:435-438: |dz| < .5 and |dx| < .1.
SUCCESS_TOLERANCE_ZX = (0.5, 0.1)


@dataclass(frozen=True)
class WalkerTask:
    """The goal domain's settings; goals are (x, z) of the root, in the teacher's order.

    goal_low, goal_high: the teacher's box (``SelfPlay.py:399``).
    test_low, test_high: the out-of-domain test box (``SelfPlay.py:57``).
    test_cases: the fixed test goals (``top_right_OOD``, ``right_mid_OOD``).
    horizon: steps per episode.
    """

    goal_low: tuple[float, float] = (-1.0, -0.2)
    goal_high: tuple[float, float] = (10.0, 0.2)
    test_low: tuple[float, float] = (12.0, -0.2)
    test_high: tuple[float, float] = (20.0, 0.2)
    test_cases: tuple[tuple[float, float], ...] = ((20.0, 0.2), (20.0, 0.0))
    horizon: int = 999


def build_model() -> mujoco.MjModel:
    """The installed dm_control's walker model."""
    from dm_control.suite import common

    return mujoco.MjModel.from_xml_string(common.read_model(WALKER_XML), common.ASSETS)


def substeps(model: mujoco.MjModel) -> int:
    """Physics steps per control step (dm_control's ``n_sub_steps``: 10)."""
    steps = CONTROL_TIMESTEP / model.opt.timestep
    if not np.isclose(steps, round(steps)):
        raise ValueError(f"control step {CONTROL_TIMESTEP} is no multiple of {model.opt.timestep}")
    return round(steps)


def readout(model: mujoco.MjModel) -> tuple:
    """The host's readout: qpos[:2] (2), the xmat of bodies 1.. (63), the torso's xpos (3), qvel
    (nv): 77 values for the walker."""
    return (("qpos", ROOT_ZX), ("xmat", range(1, model.nbody)), ("xpos", [model.body(TORSO).id]),
            ("qvel", None))


@struct.dataclass
class WalkerState:
    """One episode: ``physics`` (2 S,) uint32 the float64 state's bits (``mujoco_host``), goal (2,)
    float32 as (x, z), time () int32."""

    physics: jax.Array
    goal: jax.Array
    time: jax.Array


class WalkerDomain(TaskWorld):
    """CuSP's walker goal world (see the module's docstring): pure ``reset_to_level``, ``step``
    and ``restart`` over one environment (vmap it); equal settings compare and hash equal.

    Args:
        task: the settings.
        nthread: threads stepping a batch (default: the machine's cores).
    """

    def __init__(self, task: WalkerTask = WalkerTask(), nthread: int | None = None):
        self.task = task
        self.model = build_model()
        model = self.model
        self.native = NativePhysics(model, readout(model), substeps(model), nthread)
        self.host = self.native.host
        nbody_rotations = (model.nbody - 1) * XMAT_SIZE
        self._xmat = slice(len(ROOT_ZX), len(ROOT_ZX) + nbody_rotations)
        self._height = self._xmat.stop + Z
        self._qvel = slice(self._xmat.stop + XPOS_SIZE, self._xmat.stop + XPOS_SIZE + model.nv)
        self.observation_space = Box((len(ROOT_ZX) + 2 * (model.nbody - 1) + 1 + model.nv
                                      + GOAL_SIZE,))
        self.action_space = Box((model.nu,), -ACTION_LIMIT, ACTION_LIMIT)
        self._start_bits, self._start_readout = self.native.start(np.zeros(model.nq),
                                                                  np.zeros(model.nv))

    def observation(self, readout: jax.Array, goal: jax.Array) -> jax.Array:
        """The reference's ``full_state_with_goal`` (28,) from the readout (77,) and the goal (x, z)
        (2,)."""
        rotations = readout[self._xmat].reshape(-1, XMAT_SIZE)[:, (XMAT_XX, XMAT_XZ)].ravel()
        return jnp.concatenate([readout[:len(ROOT_ZX)], rotations, readout[self._height, None],
                                readout[self._qvel], goal[::-1]])

    def achieved(self, obs: jax.Array) -> jax.Array:
        """The (x, z) observations (..., 28) have reached (the teacher's order) (..., 2)."""
        return obs[..., ROOT_ZX[::-1]]

    def outcome(self, root_zx: jax.Array, goal: jax.Array):
        """(solved () bool, reward () float32) at the root's (z, x) (2,) for a goal (x, z) (2,):
        ``SelfPlay.py``'s rule, in its (z, x) order."""
        delta = root_zx - goal[::-1]
        solved = jnp.all(jnp.abs(delta) < jnp.asarray(SUCCESS_TOLERANCE_ZX, jnp.float32))
        return solved, -jnp.linalg.norm(delta)

    def reset_to_level(self, key: jax.Array, goal: jax.Array):
        """An episode towards ``goal`` (x, z) (2,) from the standing start; ``key`` is unused (no
        start noise): (obs (28,), state)."""
        del key
        goal = jnp.asarray(goal, jnp.float32)
        state = WalkerState(physics=self._start_bits, goal=goal, time=jnp.zeros((), jnp.int32))
        return self.observation(self._start_readout, goal), state

    def restart(self, key: jax.Array, state: WalkerState):
        """A new episode on the same goal."""
        return self.reset_to_level(key, state.goal)

    def set_state(self, state: WalkerState, qpos: jax.Array, qvel: jax.Array):
        """The same episode moved to qpos (9,), qvel (9,) with a cold solver start: (obs, state)."""
        bits, readout = self.native.set_state(qpos, qvel)
        return self.observation(readout, state.goal), state.replace(physics=bits)

    def qpos_qvel(self, state: WalkerState) -> tuple[np.ndarray, np.ndarray]:
        """The float64 qpos (..., 9) and qvel (..., 9) of (batched) states, on the host."""
        parts = self.host.unpack(np.asarray(state.physics))
        return parts["qpos"], parts["qvel"]

    def step(self, key: jax.Array, state: WalkerState, action: jax.Array):
        """One control step (no auto-reset).

        Returns:
            (obs (28,), state, reward () float32, done () bool, info) with ``info`` holding
            ``solved`` and ``truncated`` (the horizon cut the episode).
        """
        del key
        ctrl = jnp.clip(jnp.asarray(action, jnp.float32), -ACTION_LIMIT, ACTION_LIMIT)
        bits, readout = self.native.advance(state.physics, ctrl)
        time = state.time + 1
        solved, reward = self.outcome(readout[:len(ROOT_ZX)], state.goal)
        truncated = ~solved & (time >= self.task.horizon)
        state = WalkerState(physics=bits, goal=state.goal, time=time)
        return (self.observation(readout, state.goal), state, reward, solved | truncated,
                {"solved": solved, "truncated": truncated})

    def task_metrics(self, goals: jax.Array) -> dict:
        """Mean x and |z| of goals (K, 2) (the distance walked and the height asked for)."""
        goals = jnp.asarray(goals, jnp.float32)
        return {"goal_x": goals[:, 0].mean(), "goal_abs_z": jnp.abs(goals[:, 1]).mean()}

    def test_cases(self) -> tuple[cases.TestCase, ...]:
        """CuSP's walker evaluation cases (``get_test_cases``): ``random_OOD``, the fixed
        ``top_right_OOD`` (20, 0.2) and ``right_mid_OOD`` (20, 0), and ``random``."""
        top_right, right_mid = self.task.test_cases
        return (cases.TestCase("random_OOD", True,
                               cases.uniform(self.task.test_low, self.task.test_high)),
                cases.TestCase("top_right_OOD", True, cases.fixed(top_right)),
                cases.TestCase("right_mid_OOD", True, cases.fixed(right_mid)),
                cases.in_domain(self.task.goal_low, self.task.goal_high))

    def in_domain_goals(self, key: jax.Array, n: int) -> jax.Array:
        """n goals (n, 2) uniform on the teacher's box."""
        return jax.random.uniform(key, (n, GOAL_SIZE), minval=jnp.asarray(self.task.goal_low),
                                  maxval=jnp.asarray(self.task.goal_high))

    def sample_test_goals(self, key: jax.Array, n: int) -> jax.Array:
        """The test goals (n + C, 2): n uniform on the out-of-domain box, then the C fixed
        cases."""
        random = jax.random.uniform(key, (n, GOAL_SIZE), minval=jnp.asarray(self.task.test_low),
                                    maxval=jnp.asarray(self.task.test_high))
        return jnp.concatenate([random, jnp.asarray(self.task.test_cases, jnp.float32)])
