"""The ant worlds on native MuJoCo: the physics stepped on the host, batched and threaded (the CPU
path), behind the same pure world interface as ``AntMJX``.

``AntNative`` is a world of ``zone.envs.base``: ``reset_to_level``, ``step`` and ``restart`` are
pure functions over a state pytree, so the compiled loops that drive every other world (rollouts,
Goal GAN's outer iteration, the evaluation) drive it unchanged, seeds vmapped and all. Its step
hands the physics to native MuJoCo through ``jax.pure_callback``: under ``vmap`` the callback
receives the whole batch in one call (``vmap_method="broadcast_all"``) and ``NativeBatch`` steps
it over a pool of threads. The bindings release the GIL inside every MuJoCo function (``Def`` in
MuJoCo's ``python/mujoco/functions.h``), so only the few Python lines per environment take turns.

The state carries MuJoCo's whole float64 physics state exactly: qpos, qvel and the constraint
solver's warm start ``qacc_warmstart`` (everything of ``mjSTATE_INTEGRATION`` that can differ
between two ants; the control is set by every step, and the goal marker collides with nothing),
as the bit patterns of the float64 values (two uint32 per value, since JAX computes in float32
and must not round them). A step is therefore a pure function of the state and the action,
whichever ``MjData`` of the pool computes it, and a resumed or repeated run reproduces its
trajectories bit for bit.

A step, per environment: the new control; the acceleration stage of the forward pass (the
``MjData`` already holds the forward pass at the state, see below); RK4; a full forward pass at
the new state and the contact forces (``mj_rnePostConstraint``) for the observation. That is
MuJoCo's ``mj_step`` followed by the reference's ``model.forward()``, without computing the
position and velocity stages twice. Each ``MjData`` of the pool remembers the state its last
forward pass was at; a row that arrives with a different state (the first step of a rollout, a
row the pool last stepped for another batch) is set and gets a forward pass first, which is
the same computation (``mj_forward`` reads the warm start and does not change it). The
semantics are those of ``zone.envs.goals.ant`` (see its docstring); the episode's rules run in
JAX on the float32 observation (``episode_outcome``), the physics in float64.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from zone.envs.goals.ant import (CONTACT_FORCE_CLIP, GOAL_SIZE, POSITION_SIZE, ROTATION_SIZE,
                                 SPATIAL_FORCE_SIZE, START_KEYFRAME, AntTask, AntWorld,
                                 episode_outcome, scale_action)

RK4_STAGES = 4
# A float64 is carried as two uint32 (its bit pattern).
WORDS_PER_FLOAT64 = 2


@struct.dataclass
class AntNativeState:
    """One ant episode: ``physics`` (2 * (nq + 2 nv),) uint32, the float64 qpos (15,), qvel (14,)
    and qacc_warmstart (14,) as bit patterns (read them with ``AntNative.qpos_qvel``); goal (2,)
    float32; time () int32."""

    physics: jax.Array
    goal: jax.Array
    time: jax.Array


class NativeBatch:
    """The host side: native MuJoCo stepping batches of ant states over a pool of threads.

    A pool of ``MjData`` grows to the largest batch seen; one batch is stepped at a time (a lock
    guards the pool, should two callbacks ever run at once). ``advance`` and ``observe`` take and
    return numpy arrays with any leading axes.

    Args:
        model: the compiled MuJoCo model (``zone.envs.goals.ant.build_model``).
        nthread: threads stepping a batch (default: the machine's cores); the calling thread is
            one of them.
    """

    def __init__(self, model: mujoco.MjModel, nthread: int | None = None):
        self.model = model
        nq, nv = model.nq, model.nv
        self._qpos, self._qvel, self._warm = slice(0, nq), slice(nq, nq + nv), slice(nq + nv, None)
        self.state_size = nq + 2 * nv
        contact_size = SPATIAL_FORCE_SIZE * model.nbody
        self._contact = slice(nq + nv, nq + nv + contact_size)
        rotation_end = self._contact.stop + ROTATION_SIZE
        self._rotation = slice(self._contact.stop, rotation_end)
        self._com = slice(rotation_end, rotation_end + POSITION_SIZE)
        self.physics_size = self._com.stop
        self._torso = model.body("torso").id
        self.nthread = nthread or os.cpu_count() or 1
        self._threads = ThreadPoolExecutor(self.nthread - 1) if self.nthread > 1 else None
        self._lock = threading.Lock()
        self._slots: list = []
        self._held = np.zeros((0, self.state_size))
        self._out_state = np.zeros((0, self.state_size))
        self._out_physics = np.zeros((0, self.physics_size))

    def _grow(self, size: int):
        """Enough ``MjData`` for ``size`` rows, each with the views its worker reads and writes
        (made once: each costs a Python call)."""
        if size <= len(self._slots):
            return
        model, torso = self.model, self._torso
        self._held = np.concatenate([self._held, np.full((size - len(self._held),
                                                          self.state_size), np.nan)])
        self._out_state = np.zeros((size, self.state_size))
        self._out_physics = np.zeros((size, self.physics_size))
        datas = [slot[0] for slot in self._slots]
        datas += [mujoco.MjData(model) for _ in range(size - len(datas))]
        self._slots = []
        for i, data in enumerate(datas):
            state, physics = self._out_state[i], self._out_physics[i]
            outputs = ((state[self._qpos], data.qpos), (state[self._qvel], data.qvel),
                       (state[self._warm], data.qacc_warmstart),
                       (physics[self._contact].reshape(model.nbody, SPATIAL_FORCE_SIZE),
                        data.cfrc_ext),
                       (physics[self._rotation], data.xmat[torso]),
                       (physics[self._com], data.subtree_com[torso]))
            inputs = (data.qpos, data.qvel, data.qacc_warmstart)
            self._slots.append((data, data.ctrl, inputs, outputs))

    def _work(self, rows, states, ctrl, stale, advance: bool):
        """Steps (or, without ``advance``, only evaluates) the rows of ``rows``, an iterator the
        workers share: each takes the next row when it is free, which balances the load when a
        core is busy with something else."""
        model, velocity_stage = self.model, mujoco.mjtStage.mjSTAGE_VEL
        for i in rows:
            data, data_ctrl, inputs, outputs = self._slots[i]
            if stale[i]:
                state = states[i]
                for destination, part in zip(inputs, (self._qpos, self._qvel, self._warm)):
                    destination[:] = state[part]
                mujoco.mj_forward(model, data)
            if advance:
                data_ctrl[:] = ctrl[i]
                mujoco.mj_forwardSkip(model, data, velocity_stage, 1)
                mujoco.mj_RungeKutta(model, data, RK4_STAGES)
                mujoco.mj_forward(model, data)
            mujoco.mj_rnePostConstraint(model, data)
            for destination, source in outputs:
                destination[:] = source

    def _run(self, bits: np.ndarray, ctrl: np.ndarray | None):
        leading = bits.shape[:-1]
        states = np.ascontiguousarray(bits, np.uint32).reshape(-1, WORDS_PER_FLOAT64
                                                               * self.state_size)
        states = states.view(np.float64)
        n = len(states)
        controls = (np.zeros((n, self.model.nu)) if ctrl is None
                    else np.asarray(ctrl, np.float64).reshape(n, -1))
        with self._lock:
            self._grow(n)
            stale = (states != self._held[:n]).any(axis=1)
            rows = iter(range(n))
            helpers = ([self._threads.submit(self._work, rows, states, controls, stale,
                                             ctrl is not None)
                        for _ in range(min(self.nthread, n) - 1)] if self._threads else [])
            self._work(rows, states, controls, stale, ctrl is not None)
            for helper in helpers:
                helper.result()
            self._held[:n] = self._out_state[:n]
            new_states = self._out_state[:n].copy()
            physics = self._out_physics[:n].astype(np.float32)
        physics[:, self._qpos] = new_states[:, self._qpos]
        physics[:, self._qvel] = new_states[:, self._qvel]
        np.clip(physics[:, self._contact], -CONTACT_FORCE_CLIP, CONTACT_FORCE_CLIP,
                out=physics[:, self._contact])
        return (new_states.view(np.uint32).reshape(leading + (-1,)),
                physics.reshape(leading + (self.physics_size,)))

    def advance(self, bits: np.ndarray, ctrl: np.ndarray):
        """One control step of each state: bits (..., 2 S) uint32 (S = nq + 2 nv float64 values),
        ctrl (..., nu) the motors' controls -> (the new states' bits (..., 2 S) uint32, the
        physics part of their observations (..., 131) float32)."""
        return self._run(bits, ctrl)

    def observe(self, bits: np.ndarray):
        """The forward pass at each state: bits (..., 2 S) uint32 -> (the same states with the
        pool's view of them, the physics part of their observations (..., 131) float32)."""
        return self._run(bits, None)


def to_bits(values: np.ndarray) -> np.ndarray:
    """float64 (..., S) -> their bit patterns (..., 2 S) uint32."""
    values = np.ascontiguousarray(values, np.float64)
    return values.view(np.uint32).reshape(values.shape[:-1] + (-1,))


def from_bits(bits) -> np.ndarray:
    """The inverse of ``to_bits``."""
    return np.ascontiguousarray(bits, np.uint32).view(np.float64)


class AntNative(AntWorld):
    """An ant world of ``ANT_TASKS`` on native MuJoCo (see the module's docstring).

    Args:
        task: a name in ``zone.envs.goals.ant.ANT_TASKS`` or an ``AntTask``.
        nthread: threads stepping a batch (default: the machine's cores).
    """

    def __init__(self, task: str | AntTask = "ant", nthread: int | None = None):
        super().__init__(task)
        model = self.model
        self.host = NativeBatch(model, nthread)
        self._ctrl_low = jnp.asarray(model.actuator_ctrlrange[:, 0], jnp.float32)
        self._ctrl_high = jnp.asarray(model.actuator_ctrlrange[:, 1], jnp.float32)
        # Every episode starts from the same pose at rest: its state and the physics part of its
        # observation are computed once, here, so that resets and restarts cost no physics.
        start = np.concatenate([model.key(START_KEYFRAME).qpos, np.zeros(2 * model.nv)])
        start_bits, start_physics = self.host.observe(to_bits(start))
        self._start_bits = jnp.asarray(start_bits)
        self._start_physics = jnp.asarray(start_physics)
        self._bits = jax.ShapeDtypeStruct(start_bits.shape, jnp.uint32)
        self._physics = jax.ShapeDtypeStruct(start_physics.shape, jnp.float32)

    def reset_to_level(self, key: jax.Array, goal: jax.Array):
        """Starts an episode towards ``goal`` (2,) from the start pose, at rest. ``key`` is unused:
        the reference's start has no noise."""
        del key
        goal = jnp.asarray(goal, jnp.float32)
        state = AntNativeState(physics=self._start_bits, goal=goal, time=jnp.zeros((), jnp.int32))
        return self.observation(self._start_physics, goal), state

    def restart(self, key: jax.Array, state: AntNativeState):
        """A new episode on the same goal."""
        return self.reset_to_level(key, state.goal)

    def set_state(self, state: AntNativeState, qpos: jax.Array, qvel: jax.Array):
        """The same episode moved to ``qpos`` (15,), ``qvel`` (14,) with a cold solver start:
        (obs, state)."""
        values = jnp.concatenate([jnp.asarray(qpos), jnp.asarray(qvel)])
        bits, physics = jax.pure_callback(self._observe_values, (self._bits, self._physics),
                                          values, vmap_method="broadcast_all")
        return self.observation(physics, state.goal), state.replace(physics=bits)

    def _observe_values(self, values: np.ndarray):
        """qpos and qvel (..., nq + nv) -> ``NativeBatch.observe`` of them with a zero warm
        start."""
        values = np.asarray(values, np.float64)
        warm = np.zeros(values.shape[:-1] + (self.model.nv,))
        return self.host.observe(to_bits(np.concatenate([values, warm], axis=-1)))

    def qpos_qvel(self, state: AntNativeState) -> tuple[np.ndarray, np.ndarray]:
        """The float64 qpos (..., 15) and qvel (..., 14) of (batched) states, on the host."""
        values = from_bits(np.asarray(state.physics))
        nq, nv = self.model.nq, self.model.nv
        return values[..., :nq], values[..., nq:nq + nv]

    def step(self, key: jax.Array, state: AntNativeState, action: jax.Array):
        """One control step (no auto-reset: call ``restart`` after ``done``).

        Returns:
            (obs (obs_dim,), state, reward () float32, done () bool, info) with ``info`` holding
            ``solved`` (the goal was reached) and ``truncated`` (the horizon cut the episode).
        """
        del key
        ctrl = scale_action(jnp.asarray(action, jnp.float32), self._ctrl_low, self._ctrl_high)
        bits, physics = jax.pure_callback(self.host.advance, (self._bits, self._physics),
                                          state.physics, ctrl, vmap_method="broadcast_all")
        time = state.time + 1
        nq, nv = self.model.nq, self.model.nv
        com_xy = physics[self._com_index:self._com_index + GOAL_SIZE]
        solved, terminated, truncated = episode_outcome(
            self.task, physics[:nq], physics[nq:nq + nv], com_xy, state.goal, time,
            self._goal_feasible(state.goal))
        state = AntNativeState(physics=bits, goal=state.goal, time=time)
        info = {"solved": solved, "truncated": truncated}
        return (self.observation(physics, state.goal), state, solved.astype(jnp.float32),
                terminated | truncated, info)
