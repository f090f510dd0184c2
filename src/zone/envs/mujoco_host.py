"""Native MuJoCo on the host behind pure JAX worlds: batches of exact physics states stepped over a
pool of threads, for any model (the CPU path of the ants, the dm_control walker, ...).

A world built on this module keeps its physics state in its JAX state as ``bits``: MuJoCo's
float64 qpos, qvel, act (when the model has actuator activations, ``na > 0``) and the constraint
solver's warm start ``qacc_warmstart`` (everything of ``mjSTATE_INTEGRATION`` that can differ
between two environments of one model; the control is set by every step), as the bit patterns of
the float64 values, two uint32 per value, since JAX computes in float32 and must not round them.
A step is therefore a pure function of the state and the control, whichever ``MjData`` of the
pool computes it, and a resumed or repeated run reproduces its trajectories bit for bit. (The
data's ``time`` is not carried: a model whose dynamics read the time would need it.)

``NativeBatch`` is the host side. One control step of an environment is: the new control; the
acceleration stage of the forward pass (the ``MjData`` already holds the forward pass at the
state, see below) and the model's integrator; ``substeps - 1`` further physics steps at the same
control; a full forward pass at the new state (and ``mj_rnePostConstraint`` when the readout
asks for the contact or interaction forces it computes). That is ``substeps`` of MuJoCo's
``mj_step`` followed by ``mj_forward``, without computing the first position and velocity stages
twice and without MuJoCo's checks for diverged states inside the step (an ``mj_step`` that finds
one resets the data; here the state stays as it is, non-finite, for the world's rules to see).
Each ``MjData`` of the pool remembers the state its last forward pass was at; a row that arrives
with a different state (the first step of a rollout, a row the pool last stepped for another
batch) is set and gets a forward pass first, which is the same computation (``mj_forward`` reads
the warm start and does not change it).

After the step, a *readout* (a few ``MjData`` fields and rows, say the torso's ``xmat``) is
written into one float32 vector per environment, in the readout's order; the world builds its
observation from it in JAX. The bindings release the GIL inside every MuJoCo function (``Def``
in MuJoCo's ``python/mujoco/functions.h``), so only the few Python lines per environment take
turns: the per-row work is a loop over (destination, source) views made once per ``MjData``.

``NativePhysics`` is the JAX side: ``advance``, ``observe`` and ``set_state`` are
``jax.pure_callback`` calls into a ``NativeBatch`` with their result shapes declared; under
``vmap`` the callback receives the whole batch at once (``vmap_method="broadcast_all"``). The
control's dtype and scaling are the world's, in JAX: the host takes the control as given.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

# A float64 is carried as two uint32 (its bit pattern).
WORDS_PER_FLOAT64 = 2
RK4_STAGES = 4
# The MjData fields that only mj_rnePostConstraint computes (the forward pass leaves them stale).
POST_CONSTRAINT_FIELDS = frozenset({"cacc", "cfrc_int", "cfrc_ext"})
# The state's parts, in the order the bits carry them (``act`` has size 0 when na == 0).
STATE_FIELDS = ("qpos", "qvel", "act", "qacc_warmstart")

# One entry of a readout: an MjData field and the rows of it to read (None: all of them; a row
# of a 1-D field such as qpos or sensordata is one value).
ReadoutEntry = tuple[str, Sequence[int] | None]


def to_bits(values: np.ndarray) -> np.ndarray:
    """float64 (..., S) -> their bit patterns (..., 2 S) uint32."""
    values = np.ascontiguousarray(values, np.float64)
    return values.view(np.uint32).reshape(values.shape[:-1] + (-1,))


def from_bits(bits) -> np.ndarray:
    """The inverse of ``to_bits``: (..., 2 S) uint32 -> (..., S) float64."""
    return np.ascontiguousarray(bits, np.uint32).view(np.float64)


def _integrator(model: mujoco.MjModel):
    """The function ``mj_step`` integrates the model's ``opt.integrator`` with, as f(m, d)."""
    integrator = mujoco.mjtIntegrator(model.opt.integrator)
    if integrator == mujoco.mjtIntegrator.mjINT_EULER:
        return mujoco.mj_Euler
    if integrator == mujoco.mjtIntegrator.mjINT_RK4:
        return lambda m, d: mujoco.mj_RungeKutta(m, d, RK4_STAGES)
    if integrator in (mujoco.mjtIntegrator.mjINT_IMPLICIT, mujoco.mjtIntegrator.mjINT_IMPLICITFAST):
        return mujoco.mj_implicit
    raise ValueError(f"unsupported integrator {integrator!r}")


def _runs(rows: Sequence[int]) -> list[slice]:
    """Rows as slices of consecutive indices (a slice of an MjData field is a view; a list of
    rows would be a copy)."""
    runs: list[slice] = []
    for row in rows:
        row = int(row)
        if runs and runs[-1].stop == row:
            runs[-1] = slice(runs[-1].start, row + 1)
        else:
            runs.append(slice(row, row + 1))
    return runs


def _readout_views(data: mujoco.MjData, readout: Sequence[ReadoutEntry]) -> list[np.ndarray]:
    """The source views of ``readout`` in ``data``, in its order, each C-contiguous."""
    views = []
    for field, rows in readout:
        array = getattr(data, field)
        for part in ([slice(None)] if rows is None else _runs(rows)):
            view = array[part]
            assert np.shares_memory(view, array) and view.flags.c_contiguous
            views.append(view)
    return views


def readout_size(model: mujoco.MjModel, readout: Sequence[ReadoutEntry]) -> int:
    """P: the number of float32 values ``readout`` writes per environment."""
    return sum(view.size for view in _readout_views(mujoco.MjData(model), readout))


class NativeBatch:
    """The host side: native MuJoCo stepping batches of states over a pool of threads.

    A pool of ``MjData`` grows to the largest batch seen; one batch is stepped at a time (a lock
    guards the pool, should two callbacks ever run at once). ``advance`` and ``observe`` take and
    return numpy arrays with any leading axes. S = nq + nv + na + nv float64 values per state
    (qpos, qvel, act, qacc_warmstart; ``state_parts`` has their slices), P = ``readout_size``.

    Args:
        model: the compiled MuJoCo model.
        readout: the (field, rows) entries written, in order, into each environment's float32
            readout after a step (rows None: the whole field).
        substeps: physics steps (of ``model.opt.timestep``) per control step.
        nthread: threads stepping a batch (default: the machine's cores); the calling thread is
            one of them.
    """

    def __init__(self, model: mujoco.MjModel, readout: Sequence[ReadoutEntry],
                 substeps: int = 1, nthread: int | None = None):
        if substeps < 1:
            raise ValueError(f"substeps must be at least 1, got {substeps}")
        self.model = model
        self.readout = tuple((field, None if rows is None else tuple(int(r) for r in rows))
                             for field, rows in readout)
        self.substeps = substeps
        sizes = [model.nq, model.nv, model.na, model.nv]
        ends = np.cumsum(sizes)
        self.state_parts = {field: slice(end - size, end)
                            for field, size, end in zip(STATE_FIELDS, sizes, ends.tolist())}
        self.state_size = int(ends[-1])
        self.readout_size = readout_size(model, self.readout)
        self._post_constraint = any(field in POST_CONSTRAINT_FIELDS for field, _ in self.readout)
        self._integrate = _integrator(model)
        self.nthread = nthread or os.cpu_count() or 1
        self._threads = ThreadPoolExecutor(self.nthread - 1) if self.nthread > 1 else None
        self._lock = threading.Lock()
        self._slots: list = []
        self._held = np.zeros((0, self.state_size))
        self._out_state = np.zeros((0, self.state_size))
        self._out_readout = np.zeros((0, self.readout_size), np.float32)

    def _grow(self, size: int):
        """Enough ``MjData`` for ``size`` rows, each with the (destination, source) views its
        worker reads and writes (made once: each costs a Python call)."""
        if size <= len(self._slots):
            return
        self._held = np.concatenate([self._held, np.full((size - len(self._held),
                                                          self.state_size), np.nan)])
        self._out_state = np.zeros((size, self.state_size))
        self._out_readout = np.zeros((size, self.readout_size), np.float32)
        datas = [slot[0] for slot in self._slots]
        datas += [mujoco.MjData(self.model) for _ in range(size - len(datas))]
        parts = [(field, self.state_parts[field]) for field in STATE_FIELDS
                 if self.state_parts[field].stop > self.state_parts[field].start]
        self._slots = []
        for i, data in enumerate(datas):
            state, readout = self._out_state[i], self._out_readout[i]
            # (the data's array, the part of the state it holds), to set a stale row.
            inputs = tuple((getattr(data, field), part) for field, part in parts)
            outputs = [(state[part], getattr(data, field)) for field, part in parts]
            offset = 0
            for view in _readout_views(data, self.readout):
                outputs.append((readout[offset:offset + view.size].reshape(view.shape), view))
                offset += view.size
            self._slots.append((data, data.ctrl, inputs, tuple(outputs)))

    def _work(self, rows, states, ctrl, stale, advance: bool):
        """Steps (or, without ``advance``, only evaluates) the rows of ``rows``, an iterator the
        workers share: each takes the next row when it is free, which balances the load when a
        core is busy with something else."""
        model, integrate, extra_substeps = self.model, self._integrate, self.substeps - 1
        velocity_stage, no_stage = mujoco.mjtStage.mjSTAGE_VEL, mujoco.mjtStage.mjSTAGE_NONE
        post_constraint = self._post_constraint
        for i in rows:
            data, data_ctrl, inputs, outputs = self._slots[i]
            if stale[i]:
                state = states[i]
                for destination, part in inputs:
                    destination[:] = state[part]
                mujoco.mj_forward(model, data)
            if advance:
                data_ctrl[:] = ctrl[i]
                mujoco.mj_forwardSkip(model, data, velocity_stage, 1)
                integrate(model, data)
                for _ in range(extra_substeps):
                    mujoco.mj_forwardSkip(model, data, no_stage, 1)
                    integrate(model, data)
                mujoco.mj_forward(model, data)
            if post_constraint:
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
            readout = self._out_readout[:n].copy()
        return (new_states.view(np.uint32).reshape(leading + (-1,)),
                readout.reshape(leading + (self.readout_size,)))

    def advance(self, bits: np.ndarray, ctrl: np.ndarray):
        """One control step of each state: bits (..., 2 S) uint32, ctrl (..., nu) the actuators'
        controls -> (the new states' bits (..., 2 S) uint32, their readouts (..., P) float32)."""
        return self._run(bits, ctrl)

    def observe(self, bits: np.ndarray):
        """The forward pass at each state: bits (..., 2 S) uint32 -> (the same states' bits
        (..., 2 S) uint32, their readouts (..., P) float32)."""
        return self._run(bits, None)

    def pack(self, qpos, qvel, act=None) -> np.ndarray:
        """The bits (..., 2 S) uint32 of states at qpos (..., nq), qvel (..., nv) and act
        (..., na; default zeros) with a cold solver start (a zero warm start)."""
        qpos, qvel = np.asarray(qpos, np.float64), np.asarray(qvel, np.float64)
        leading = qpos.shape[:-1]
        act = np.zeros(leading + (self.model.na,)) if act is None else np.asarray(act, np.float64)
        warm = np.zeros(leading + (self.model.nv,))
        return to_bits(np.concatenate([qpos, qvel, act, warm], axis=-1))

    def unpack(self, bits) -> dict[str, np.ndarray]:
        """The float64 parts of states' bits (..., 2 S): {"qpos": (..., nq), "qvel": (..., nv),
        "act": (..., na), "qacc_warmstart": (..., nv)}."""
        values = from_bits(bits)
        return {field: values[..., part] for field, part in self.state_parts.items()}


class NativePhysics:
    """The JAX side of a ``NativeBatch``: its calls as ``jax.pure_callback``s with declared result
    shapes, for a pure world to step one environment (vmap it: the host gets the whole batch).

    Args:
        model, readout, substeps, nthread: those of ``NativeBatch``.

    Attributes:
        host: the ``NativeBatch``.
    """

    def __init__(self, model: mujoco.MjModel, readout: Sequence[ReadoutEntry],
                 substeps: int = 1, nthread: int | None = None):
        self.host = NativeBatch(model, readout, substeps, nthread)
        self._shapes = (jax.ShapeDtypeStruct((WORDS_PER_FLOAT64 * self.host.state_size,),
                                             jnp.uint32),
                        jax.ShapeDtypeStruct((self.host.readout_size,), jnp.float32))

    def start(self, qpos, qvel, act=None) -> tuple[jax.Array, jax.Array]:
        """A start state computed now, on the host, once (so that resets cost no physics):
        qpos (nq,), qvel (nv,), act (na,) or None -> (bits (2 S,) uint32, readout (P,) float32)."""
        bits, readout = self.host.observe(self.host.pack(qpos, qvel, act))
        return jnp.asarray(bits), jnp.asarray(readout)

    def advance(self, bits: jax.Array, ctrl: jax.Array) -> tuple[jax.Array, jax.Array]:
        """One control step: bits (2 S,) uint32, ctrl (nu,) -> (bits (2 S,), readout (P,))."""
        return jax.pure_callback(self.host.advance, self._shapes, bits, ctrl,
                                 vmap_method="broadcast_all")

    def observe(self, bits: jax.Array) -> tuple[jax.Array, jax.Array]:
        """The readout at a state: bits (2 S,) uint32 -> (bits (2 S,), readout (P,))."""
        return jax.pure_callback(self.host.observe, self._shapes, bits,
                                 vmap_method="broadcast_all")

    def set_state(self, qpos: jax.Array, qvel: jax.Array) -> tuple[jax.Array, jax.Array]:
        """A state at qpos (nq,), qvel (nv,) with zero activations and a cold solver start:
        (bits (2 S,) uint32, readout (P,) float32)."""
        values = jnp.concatenate([jnp.asarray(qpos), jnp.asarray(qvel)])
        return jax.pure_callback(self._observe_values, self._shapes, values,
                                 vmap_method="broadcast_all")

    def _observe_values(self, values: np.ndarray):
        """qpos and qvel (..., nq + nv), as any float -> ``NativeBatch.observe`` of them."""
        values = np.asarray(values, np.float64)
        nq = self.host.model.nq
        return self.host.observe(self.host.pack(values[..., :nq], values[..., nq:]))
