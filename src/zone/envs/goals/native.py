"""The ant worlds on native MuJoCo: the physics stepped on the host, batched and threaded (the CPU
path), behind the same pure world interface as ``AntMJX``.

``AntNative`` is a world of ``zone.envs.base``: ``reset_to_level``, ``step`` and ``restart`` are
pure functions over a state pytree, so the compiled loops that drive every other world (rollouts,
Goal GAN's outer iteration, the evaluation) drive it unchanged, seeds vmapped and all. Its step
hands the physics to native MuJoCo through ``zone.envs.mujoco_host`` (see its docstring: the
exact float64 state carried as bits, the pool of threads, the stale-row check): one physics step
per action (RK4 at dt 0.02), then the forward pass and the contact forces
(``mj_rnePostConstraint``) at the new state, which is MuJoCo's ``mj_step`` followed by the
reference's ``model.forward()``. The ant has no actuator activations and its goal marker collides
with nothing, so the state is qpos, qvel and the solver's warm start.

The host reads out the physics part of the observation (``READOUT``: qpos, qvel, the contact
forces, the torso's rotation and its subtree's centre of mass); the contact forces' clip and the
episode's rules (``episode_outcome``) run in JAX on that float32 readout. The semantics are those
of ``zone.envs.goals.ant`` (see its docstring).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from zone.envs.goals.ant import (CONTACT_FORCE_CLIP, GOAL_SIZE, SPATIAL_FORCE_SIZE,
                                 START_KEYFRAME, TORSO, AntTask, AntWorld, episode_outcome,
                                 scale_action)
from zone.envs.mujoco_host import NativePhysics

# One physics step per action: the model has no frame_skip.
SUBSTEPS = 1


def readout(model) -> tuple:
    """The host's readout of the ant's model: the observation's physics part (131 values), in
    ``ant_target_env.AntEnv.get_current_obs``'s order (the contact forces unclipped)."""
    torso = [model.body(TORSO).id]
    return (("qpos", None), ("qvel", None), ("cfrc_ext", None), ("xmat", torso),
            ("subtree_com", torso))


@struct.dataclass
class AntNativeState:
    """One ant episode: ``physics`` (2 * (nq + 2 nv),) uint32, the float64 qpos (15,), qvel (14,)
    and qacc_warmstart (14,) as bit patterns (read them with ``AntNative.qpos_qvel``); goal (2,)
    float32; time () int32."""

    physics: jax.Array
    goal: jax.Array
    time: jax.Array


class AntNative(AntWorld):
    """An ant world of ``ANT_TASKS`` on native MuJoCo (see the module's docstring).

    Args:
        task: a name in ``zone.envs.goals.ant.ANT_TASKS`` or an ``AntTask``.
        nthread: threads stepping a batch (default: the machine's cores).

    Attributes:
        native: the ``zone.envs.mujoco_host.NativePhysics`` its steps call.
        host: its ``NativeBatch``, stepping the batches.
    """

    def __init__(self, task: str | AntTask = "ant", nthread: int | None = None):
        super().__init__(task)
        model = self.model
        self.native = NativePhysics(model, readout(model), SUBSTEPS, nthread)
        self.host = self.native.host
        self._ctrl_low = jnp.asarray(model.actuator_ctrlrange[:, 0], jnp.float32)
        self._ctrl_high = jnp.asarray(model.actuator_ctrlrange[:, 1], jnp.float32)
        self._contact = slice(model.nq + model.nv,
                              model.nq + model.nv + SPATIAL_FORCE_SIZE * model.nbody)
        # Every episode starts from the same pose at rest: its state and the physics part of its
        # observation are computed once, here, so that resets and restarts cost no physics.
        self._start_bits, self._start_physics = self.native.start(
            model.key(START_KEYFRAME).qpos, np.zeros(model.nv))

    def _physics_part(self, readout: jax.Array) -> jax.Array:
        """The observation's physics part (131,) from the host's readout (131,): the contact
        forces clipped (``np.clip(cfrc_ext, -1, 1)``)."""
        contact = jnp.clip(readout[self._contact], -CONTACT_FORCE_CLIP, CONTACT_FORCE_CLIP)
        return readout.at[self._contact].set(contact)

    def reset_to_level(self, key: jax.Array, goal: jax.Array):
        """Starts an episode towards ``goal`` (2,) from the start pose, at rest. ``key`` is unused:
        the reference's start has no noise."""
        del key
        goal = jnp.asarray(goal, jnp.float32)
        state = AntNativeState(physics=self._start_bits, goal=goal, time=jnp.zeros((), jnp.int32))
        return self.observation(self._physics_part(self._start_physics), goal), state

    def restart(self, key: jax.Array, state: AntNativeState):
        """A new episode on the same goal."""
        return self.reset_to_level(key, state.goal)

    def set_state(self, state: AntNativeState, qpos: jax.Array, qvel: jax.Array):
        """The same episode moved to ``qpos`` (15,), ``qvel`` (14,) with a cold solver start:
        (obs, state)."""
        bits, physics = self.native.set_state(qpos, qvel)
        return (self.observation(self._physics_part(physics), state.goal),
                state.replace(physics=bits))

    def qpos_qvel(self, state: AntNativeState) -> tuple[np.ndarray, np.ndarray]:
        """The float64 qpos (..., 15) and qvel (..., 14) of (batched) states, on the host."""
        parts = self.host.unpack(np.asarray(state.physics))
        return parts["qpos"], parts["qvel"]

    def step(self, key: jax.Array, state: AntNativeState, action: jax.Array):
        """One control step (no auto-reset: call ``restart`` after ``done``).

        Returns:
            (obs (obs_dim,), state, reward () float32, done () bool, info) with ``info`` holding
            ``solved`` (the goal was reached) and ``truncated`` (the horizon cut the episode).
        """
        del key
        ctrl = scale_action(jnp.asarray(action, jnp.float32), self._ctrl_low, self._ctrl_high)
        bits, physics = self.native.advance(state.physics, ctrl)
        physics = self._physics_part(physics)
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
