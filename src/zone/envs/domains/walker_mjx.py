"""The CuSP walker goal domain of ``zone.envs.domains.walker`` with its physics in MJX: pure JAX,
compiled end to end with the loop that drives it (the GPU path).

The world is ``WalkerDomain``'s, rule for rule (see that module's docstring): the same model
(``build_model``), the same control step (``substeps`` Euler steps of the model's 0.0025 s per
``CONTROL_TIMESTEP``), the same standing start at rest with a zero warm start, the same readout
(``walker.readout``'s entries, read here from the ``mjx.Data``) and, from it, the same
observation, success rule, reward and horizon, which ``WalkerMJX`` takes from a ``WalkerDomain``
of the same task rather than restating them (that domain's native physics is never stepped).

What differs is the arithmetic: MJX computes in JAX's default float (float32; float64 under
``jax.enable_x64``) where native MuJoCo computes in float64, and its collision and constraint
code is its own. One control step from the same state agrees closely (``tests/test_walker_mjx.py``
states the tolerances), and free-running trajectories of the two backends part slowly, as any two
floating-point integrations of a contact-rich system do, with one exception at the start: the
standing pose puts both feet exactly on the floor, which float64 rounds to a gap (+4e-17 m, no
contact) and float32 to a penetration (-5e-8 m, two contacts per foot from the first substep), so
in float32 the first step from the start differs from native's (about 1 rad/s in the joint
velocities, 1 cm in qpos); under ``jax.enable_x64`` MJX sees the gap too.

The reference's pyramidal friction cone is kept: the ant's caveat
(``zone.envs.goals.ant.AntTask.physics_options``: the backends orient the pyramids of floor
contacts differently) does not bite here. The walker moves in the x-z plane, so the tangents of a
floor contact, which either backend builds from a capsule's axis, lie along x and y (in one order
or the other), and so do its pyramid's edges, in both.

The state carries only what a step reads and cannot recompute: MuJoCo's ``mjSTATE_INTEGRATION``
less the time, which no walker dynamics read (the native host's bits leave it out too), i.e.
qpos, qvel, act (empty: the walker's motors have no activations) and the solver's warm start. A
step rebuilds an ``mjx.Data`` from them, runs ``substeps`` of ``mjx.step`` (each a full forward
pass and an Euler step) and then only the kinematics at the new state, all the observation reads;
the native host's full forward pass after a step, kept there for its next step, would be wasted
here.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from zone.envs.base import TaskWorld
from zone.envs.domains import cases
from zone.envs.domains.walker import (ACTION_LIMIT, ROOT_ZX, WalkerDomain, WalkerTask,
                                      readout, substeps)


@struct.dataclass
class WalkerMJXState:
    """One episode: the physics qpos (9,), qvel (9,), act (0,) and qacc_warmstart (9,) in MJX's
    float (float32 unless x64), goal (2,) float32 as (x, z), time () int32 (steps taken)."""

    qpos: jax.Array
    qvel: jax.Array
    act: jax.Array
    qacc_warmstart: jax.Array
    goal: jax.Array
    time: jax.Array


class WalkerMJX(TaskWorld):
    """CuSP's walker goal world in MJX (see the module's docstring): pure ``reset_to_level``,
    ``step`` and ``restart`` over one environment (vmap it), jit/vmap/scan-able; equal settings
    compare and hash equal. The public surface is ``WalkerDomain``'s.

    Args:
        task: the settings.

    Attributes:
        rules: the ``WalkerDomain`` of the same task whose pure functions (observation, outcome,
            goal samplers, test cases) this world calls.
    """

    def __init__(self, task: WalkerTask = WalkerTask()):
        # MJX is an optional dependency: only this backend needs it.
        from mujoco import mjx

        self.task = task
        # One thread: its native physics only computes the start once, in its constructor.
        self.rules = WalkerDomain(task, nthread=1)
        self.model = self.rules.model
        self.observation_space = self.rules.observation_space
        self.action_space = self.rules.action_space
        self._mjx = mjx
        self._mx = mjx.put_model(self.model)
        self._data0 = mjx.make_data(self._mx)
        self._substeps = substeps(self.model)
        # walker.readout's (field, rows) entries with the rows as index arrays (None: all).
        self._readout = tuple((field, None if rows is None else np.asarray(rows))
                              for field, rows in readout(self.model))
        # The physics runs in JAX's default float (float32, or float64 under jax.enable_x64).
        self._dtype = self._data0.qpos.dtype
        # Every episode starts from the same pose at rest with a cold solver (qpos = qvel = 0, a
        # zero warm start: WalkerDomain's start): its readout is computed once, so resets cost
        # no physics.
        start = self._data0.replace(qpos=jnp.zeros_like(self._data0.qpos),
                                    qvel=jnp.zeros_like(self._data0.qvel))
        self._start = self._physics_state(start)
        self._start_readout = jax.jit(self._kinematic_readout)(start)

    def observation(self, readout: jax.Array, goal: jax.Array) -> jax.Array:
        """The reference's ``full_state_with_goal`` (28,) from the readout (77,) and the goal (x, z)
        (2,): ``WalkerDomain.observation``."""
        return self.rules.observation(readout, goal)

    def achieved(self, obs: jax.Array) -> jax.Array:
        """The (x, z) observations (..., 28) have reached (..., 2)."""
        return self.rules.achieved(obs)

    def outcome(self, root_zx: jax.Array, goal: jax.Array):
        """(solved () bool, reward () float32) at the root's (z, x) (2,) for a goal (x, z) (2,):
        ``WalkerDomain.outcome``."""
        return self.rules.outcome(root_zx, goal)

    def _physics_state(self, data) -> dict:
        """The state's physics fields of an ``mjx.Data``: qpos (9,), qvel (9,), act (0,),
        qacc_warmstart (9,)."""
        return {"qpos": data.qpos, "qvel": data.qvel, "act": data.act,
                "qacc_warmstart": data.qacc_warmstart}

    def _data(self, state: WalkerMJXState):
        """An ``mjx.Data`` at the state's physics (its derived fields not yet computed)."""
        return self._data0.replace(qpos=state.qpos, qvel=state.qvel, act=state.act,
                                   qacc_warmstart=state.qacc_warmstart)

    def _kinematic_readout(self, data) -> jax.Array:
        """The native host's readout (77,) float32 at ``data``'s qpos and qvel: the kinematics
        (all the readout needs: body frames, no forces) and then ``walker.readout``'s entries, in
        order."""
        data = self._mjx.kinematics(self._mx, data)
        parts = [getattr(data, field) if rows is None else getattr(data, field)[rows]
                 for field, rows in self._readout]
        return jnp.concatenate([part.ravel() for part in parts]).astype(jnp.float32)

    def reset_to_level(self, key: jax.Array, goal: jax.Array):
        """An episode towards ``goal`` (x, z) (2,) from the standing start; ``key`` is unused (no
        start noise): (obs (28,), state)."""
        del key
        goal = jnp.asarray(goal, jnp.float32)
        state = WalkerMJXState(**self._start, goal=goal, time=jnp.zeros((), jnp.int32))
        return self.observation(self._start_readout, goal), state

    def restart(self, key: jax.Array, state: WalkerMJXState):
        """A new episode on the same goal."""
        return self.reset_to_level(key, state.goal)

    def set_state(self, state: WalkerMJXState, qpos: jax.Array, qvel: jax.Array):
        """The same episode moved to qpos (9,), qvel (9,) with a cold solver start: (obs, state)."""
        state = state.replace(qpos=jnp.asarray(qpos, self._dtype),
                              qvel=jnp.asarray(qvel, self._dtype),
                              act=self._start["act"], qacc_warmstart=self._start["qacc_warmstart"])
        return self.observation(self._kinematic_readout(self._data(state)), state.goal), state

    def qpos_qvel(self, state: WalkerMJXState) -> tuple[np.ndarray, np.ndarray]:
        """The qpos (..., 9) and qvel (..., 9) of (batched) states, on the host."""
        return np.asarray(state.qpos), np.asarray(state.qvel)

    def step(self, key: jax.Array, state: WalkerMJXState, action: jax.Array):
        """One control step (no auto-reset): the clipped action held for ``substeps`` MJX steps.

        Returns:
            (obs (28,), state, reward () float32, done () bool, info) with ``info`` holding
            ``solved`` and ``truncated`` (the horizon cut the episode).
        """
        del key
        mjx, model = self._mjx, self._mx
        ctrl = jnp.clip(jnp.asarray(action, self._dtype), -ACTION_LIMIT, ACTION_LIMIT)
        data = jax.lax.fori_loop(0, self._substeps, lambda _, data: mjx.step(model, data),
                                 self._data(state).replace(ctrl=ctrl))
        readout = self._kinematic_readout(data)
        time = state.time + 1
        solved, reward = self.outcome(readout[:len(ROOT_ZX)], state.goal)
        truncated = ~solved & (time >= self.task.horizon)
        state = WalkerMJXState(**self._physics_state(data), goal=state.goal, time=time)
        return (self.observation(readout, state.goal), state, reward, solved | truncated,
                {"solved": solved, "truncated": truncated})

    def task_metrics(self, goals: jax.Array) -> dict:
        """Mean x and |z| of goals (K, 2): ``WalkerDomain.task_metrics``."""
        return self.rules.task_metrics(goals)

    def test_cases(self) -> tuple[cases.TestCase, ...]:
        """CuSP's walker evaluation cases: ``WalkerDomain.test_cases``."""
        return self.rules.test_cases()

    def in_domain_goals(self, key: jax.Array, n: int) -> jax.Array:
        """n goals (n, 2) uniform on the teacher's box."""
        return self.rules.in_domain_goals(key, n)

    def sample_test_goals(self, key: jax.Array, n: int) -> jax.Array:
        """The test goals (n + C, 2): n uniform on the out-of-domain box, then the C fixed
        cases."""
        return self.rules.sample_test_goals(key, n)
