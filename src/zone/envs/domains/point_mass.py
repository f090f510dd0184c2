"""Du et al. (2022)'s point-mass goal domain (yuqingd/cusp, ``env_name=point_mass``) in pure JAX.

What the reference runs (paths in yuqingd/cusp at 74b629e unless named otherwise):

- The world is dm_control's ``point_mass`` ``easy`` task through dmc2gym
  (``envs/registry.py:40-42``), wrapped in ``SelfPlayEnvPointMass`` (``envs/SelfPlay.py:240-355``)
  that sets the goal, the reward, the success rule and the episode end. cusp's vendored
  ``dm_control/dm_control/suite/point_mass.py`` and ``point_mass.xml`` are dm_control's unmodified
  for this task (the vendored copy only adds maze tasks, ``point_mass.py:33-103``); the goal
  handling is all in ``SelfPlay.py``.
- The model (``point_mass.xml``): a sphere of mass 0.3 (line 28) on two slide joints x and y
  (26-27) with damping 1 and limits +-0.29 (11: ``limited="true" range="-.29 .29"``); two motors
  of gear 0.1 on fixed tendons that are the joints themselves (12, 34-48), control range [-1, 1],
  clamped by MuJoCo (``ctrllimited``); Euler at dt 0.02 with contacts disabled (6-8), so the
  walls drawn at +-0.3 exert nothing. Gravity is along z, which the joints cannot move.
- One physics step per action: ``easy`` gives no control timestep (``point_mass.py:41-47``), so
  dm_control's ``control.Environment`` takes one substep (``dm_control/rl/control.py:67`` and
  ``:100-101``; installed dm_control 1.0.52: ``rl/control.py:72, 106``), and dmc2gym's
  ``frame_skip`` defaults to 1 (denisyarats/dmc2gym ``dmc2gym/__init__.py:14``). For Euler,
  dm_control's step is ``mj_step2`` after the ``mj_step1`` of the previous step or the reset's
  ``forward`` (``dm_control/mujoco/engine.py:154-166``): exactly one ``mj_step``.
- Actions: ``SelfPlay.py:299`` clips them to [-1, 1]; dmc2gym's map from its [-1, 1] onto the
  task's [-1, 1] is the identity (``dmc2gym/wrappers.py:116-123``, in float32); the control is
  the motor's input, force = 0.1 * control.
- Start at rest at the origin: the wrapper's reset overwrites dm_control's random joint
  positions with zeros and zero velocity (``SelfPlay.py:269-270, 227-230, 328-346``).
- Observation: ``full_state_with_goal`` = (x, y, vx, vy, goal_x, goal_y) (``SelfPlay.py:305``),
  what both agents read (``agents/sac_trainer.py:30, 396``); (x, y, vx, vy) is dm_control's
  position then velocity (``point_mass.py:159-164``) flattened in that order
  (``dmc2gym/wrappers.py:29-34``).
- The goal is the mass's (x, y) (``SelfPlay.py:301, 313``). Teacher box [-0.25, 0.25]^2: the
  ``goal_state`` space (``SelfPlay.py:291``), from which DR draws goals uniformly
  (``baselines.py:87``) and the ``random`` test case too (``SelfPlay.py:89``).
- Test goals (``random_OOD``, ``SelfPlay.py:90-93``): each coordinate's magnitude uniform in
  [0.25, 0.3], its sign negative with probability 1/2, the two coordinates independent.
- Reward minus the L2 distance from (x, y) to the goal after the step (``SelfPlay.py:313-314``);
  success when that distance is below 0.05, strictly (316); the episode ends on success or at
  the time limit (326).
- Horizon: ``max_episode_steps = num_steps_bob`` (``train.py:84-97``, ``registry.py:41``),
  default 1000 (``config/train.yaml:30``); the README's example runs ``num_steps_bob=100``
  (``README.md:25``). dmc2gym's gym ``TimeLimit`` ends episodes there (``dmc2gym/__init__.py:26,
  50``), which evaluation runs to (``sac_trainer.py:169``); training episodes stop one step
  earlier (``sac_trainer.py:392``: ``range(max_episode_steps - 1)``), which this world does not
  copy: ``max_steps`` is the evaluation's limit. dm_control's own limit, 20 s = 1000 steps
  (``point_mass.py:29``), also ends episodes, so horizons above 1000 are refused.

How long a test goal takes: the joint damping gives a terminal speed of gear * 1 / damping =
0.1 per second per axis (``TERMINAL_SPEED``; 0.14 along a diagonal), reached with time constant
mass / damping = 0.3 s. A test goal has both coordinates of magnitude >= 0.25, so from rest under
a full push on both axes (no control moves a coordinate faster) success takes
``NEAREST_TEST_GOAL_STEPS`` = 123 steps for the nearest, (0.25, 0.25), and
``FARTHEST_TEST_GOAL_STEPS`` = 148 for the farthest, (0.3, 0.3): about 3 s. The README's 100-step
horizon cannot reach any test goal; the default 1000 leaves the student time for detours.

The joint limits bind: test goals reach 0.3, beyond the joints' 0.29, and a push towards them
drives the joint into its limit. MuJoCo's limit is a soft constraint; ``limit_force`` solves
MuJoCo's constraint problem for it exactly (one row per joint, the two joints decoupled), with
MuJoCo's default ``solreflimit`` (0.02, 1) and ``solimplimit`` (0.9, 0.95, 0.001, 0.5, 2). Under a
full push the mass rests ~6e-5 past the limit.

The reference ran MuJoCo 2.0 (cusp's vendored ``dm_control/setup.py:36``: ``mujoco200``); the
tests compare with dm_control 1.0.52 on MuJoCo 4.0.1. The semantics used here (Euler with joint
damping integrated implicitly, ctrl clamping, soft limits with ``refsafe`` time constants and the
``dof_invweight0`` regulariser) are MuJoCo's since before 2.0.

Shapes: ``qpos``, ``qvel``, ``goal`` (2,), observations (6,), actions (2,); batch with ``vmap``.
The physics follows the dtype of the state: float32 by default, float64 under ``jax.enable_x64``.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
from flax import struct

from zone.envs.base import Box
from zone.envs.domains import cases

# point_mass.xml: <option timestep="0.02">, the sphere's mass=".3", the joints' damping="1" and
# range="-.29 .29", the motors' gear=".1" and ctrlrange="-1 1".
TIMESTEP = 0.02
MASS = 0.3
DAMPING = 1.0
JOINT_RANGE = 0.29
GEAR = 0.1
CONTROL_LIMIT = 1.0
# Physics steps per action: dm_control's default for a task without a control timestep, and
# dmc2gym's default frame_skip.
N_SUB_STEPS = 1
# Per axis, under a full control: the motor's force balances the damping.
TERMINAL_SPEED = GEAR * CONTROL_LIMIT / DAMPING

# MuJoCo's default solreflimit (timeconst, dampratio) and solimplimit (d0, dmax, width, midpoint,
# power), which point_mass.xml leaves as they are.
SOLREF_TIMECONST, SOLREF_DAMPRATIO = 0.02, 1.0
SOLIMP_D0, SOLIMP_DMAX, SOLIMP_WIDTH, SOLIMP_MIDPOINT, SOLIMP_POWER = 0.9, 0.95, 0.001, 0.5, 2.0
# MuJoCo raises a time constant below two timesteps to two timesteps (its "refsafe" default).
LIMIT_TIMECONST = max(SOLREF_TIMECONST, 2 * TIMESTEP)
LIMIT_DAMPING = 2.0 / (SOLIMP_DMAX * LIMIT_TIMECONST)
LIMIT_STIFFNESS = 1.0 / (SOLIMP_DMAX**2 * LIMIT_TIMECONST**2 * SOLREF_DAMPRATIO**2)
# A limit row's J M^-1 J^T, exact and equal to MuJoCo's estimate (dof_invweight0): the joints
# are orthogonal slides of one body, so the mass matrix is MASS times the identity.
LIMIT_INVERSE_MASS = 1.0 / MASS

# SelfPlay.py: the goal_state box, the random_OOD magnitudes, the success distance.
GOAL_BOUND = 0.25
TEST_GOAL_MAGNITUDE = (0.25, 0.3)
SUCCESS_DISTANCE = 0.05
GOAL_SIZE = 2
# config/train.yaml: num_steps_bob, the episode limit; dm_control's 20 s point_mass time limit.
DEFAULT_HORIZON = 1000
DM_CONTROL_TIME_LIMIT_STEPS = 1000
# Steps from rest, both axes at full control, to success on the nearest and the farthest test
# goals (tests/test_point_mass_domain.py checks them).
NEAREST_TEST_GOAL_STEPS = 123
FARTHEST_TEST_GOAL_STEPS = 148

OBSERVATION_SIZE = 6
ACTION_SIZE = 2


@struct.dataclass
class PointMassState:
    """qpos, qvel, goal: (2,) float; time: () int32, steps taken in the episode."""

    qpos: jax.Array
    qvel: jax.Array
    goal: jax.Array
    time: jax.Array


def _impedance(violation: jax.Array) -> jax.Array:
    """MuJoCo's solimp impedance at a limit violation (>= 0, same shape out)."""
    ratio = jnp.clip(violation / SOLIMP_WIDTH, 0.0, 1.0)
    rising = ratio**SOLIMP_POWER / SOLIMP_MIDPOINT ** (SOLIMP_POWER - 1)
    falling = 1 - (1 - ratio) ** SOLIMP_POWER / (1 - SOLIMP_MIDPOINT) ** (SOLIMP_POWER - 1)
    shape = jnp.where(ratio <= SOLIMP_MIDPOINT, rising, falling)
    return SOLIMP_D0 + shape * (SOLIMP_DMAX - SOLIMP_D0)


def limit_force(qpos: jax.Array, qvel: jax.Array, free_acceleration: jax.Array) -> jax.Array:
    """MuJoCo's joint-limit force (``qfrc_constraint``, (2,)) at joint positions and velocities
    (2,), given the joints' acceleration without it (``qacc_smooth``, (2,)).

    A joint past its limit (signed distance ``dist < 0``) gets one row, Jacobian ``-sign(q)``;
    MuJoCo minimises m/2 (a - a0)^2 + 1/(2R) min(J a - aref, 0)^2 over the acceleration a, whose
    minimiser has the force max(aref - J a0, 0) / (1/m + R) along J. Joints within their range
    get none."""
    jacobian = -jnp.sign(qpos)
    dist = JOINT_RANGE - jnp.abs(qpos)
    imp = _impedance(-dist)
    reference = -LIMIT_DAMPING * jacobian * qvel - LIMIT_STIFFNESS * imp * dist
    regulariser = (1 - imp) / imp * LIMIT_INVERSE_MASS
    force = (jnp.maximum(reference - jacobian * free_acceleration, 0.0)
             / (LIMIT_INVERSE_MASS + regulariser))
    return jnp.where(dist < 0, jacobian * force, 0.0)


def physics_step(qpos: jax.Array, qvel: jax.Array, control: jax.Array
                 ) -> tuple[jax.Array, jax.Array]:
    """One action's physics: ``N_SUB_STEPS`` MuJoCo Euler steps with the control (2,) held;
    returns (qpos, qvel) (2,) each."""
    force = GEAR * jnp.clip(control, -CONTROL_LIMIT, CONTROL_LIMIT)
    for _ in range(N_SUB_STEPS):
        smooth_force = force - DAMPING * qvel
        # MuJoCo finds the limit force from qacc_smooth, in which the damping is explicit.
        constraint = limit_force(qpos, qvel, smooth_force / MASS)
        # MuJoCo's Euler integrates the joint damping implicitly: (M + h B) qacc = forces.
        acceleration = (smooth_force + constraint) / (MASS + TIMESTEP * DAMPING)
        # Semi-implicit: the position moves with the new velocity.
        qvel = qvel + TIMESTEP * acceleration
        qpos = qpos + TIMESTEP * qvel
    return qpos, qvel


def sample_test_goals(key: jax.Array, n: int) -> jax.Array:
    """(n, 2) float32: cusp's ``random_OOD`` test goals, each coordinate's magnitude uniform in
    ``TEST_GOAL_MAGNITUDE`` and its sign a fair coin."""
    magnitude_key, sign_key = jax.random.split(key)
    low, high = TEST_GOAL_MAGNITUDE
    magnitudes = jax.random.uniform(magnitude_key, (n, GOAL_SIZE), minval=low, maxval=high)
    return jnp.where(jax.random.bernoulli(sign_key, shape=(n, GOAL_SIZE)), -magnitudes,
                     magnitudes)


def in_domain_goals(key: jax.Array, n: int) -> jax.Array:
    """(n, 2) float32: goals uniform in the teacher's box (cusp's ``random`` test case and DR)."""
    return jax.random.uniform(key, (n, GOAL_SIZE), minval=-GOAL_BOUND, maxval=GOAL_BOUND)


@dataclass(frozen=True)
class PointMassDomain:
    """cusp's goal-conditioned point mass as a world (see ``zone.envs.base``).

    Args:
        horizon: the episode limit in steps, 1 .. 1000; None: the reference's default
            (``DEFAULT_HORIZON``, 1000).

    Hashable and compared by its settings, so it can be a static argument of ``jit``.
    """

    horizon: int | None = None

    observation_space = Box((OBSERVATION_SIZE,))
    action_space = Box((ACTION_SIZE,), -CONTROL_LIMIT, CONTROL_LIMIT)
    goal_low = (-GOAL_BOUND, -GOAL_BOUND)
    goal_high = (GOAL_BOUND, GOAL_BOUND)
    sample_test_goals = staticmethod(sample_test_goals)
    in_domain_goals = staticmethod(in_domain_goals)

    def __post_init__(self):
        if not 1 <= self.max_steps <= DM_CONTROL_TIME_LIMIT_STEPS:
            raise ValueError(f"horizon {self.horizon}: dm_control's time limit allows 1 .. "
                             f"{DM_CONTROL_TIME_LIMIT_STEPS} steps")

    @property
    def max_steps(self) -> int:
        return DEFAULT_HORIZON if self.horizon is None else self.horizon

    def example_observation(self) -> jax.Array:
        """Zeros (6,) float32."""
        return jnp.zeros(self.observation_space.shape, jnp.float32)

    def observe(self, state: PointMassState) -> jax.Array:
        """(x, y, vx, vy, goal_x, goal_y) (6,)."""
        return jnp.concatenate([state.qpos, state.qvel, state.goal])

    def reset_to_level(self, key: jax.Array, goal: jax.Array
                       ) -> tuple[jax.Array, PointMassState]:
        """Starts an episode at rest at the origin towards ``goal`` (2,). ``key`` is unused: the
        reference's start is deterministic."""
        del key
        goal = jnp.asarray(goal)
        goal = goal.astype(jnp.promote_types(goal.dtype, jnp.float32))
        state = PointMassState(qpos=jnp.zeros_like(goal), qvel=jnp.zeros_like(goal), goal=goal,
                               time=jnp.zeros((), jnp.int32))
        return self.observe(state), state

    def restart(self, key: jax.Array, state: PointMassState
                ) -> tuple[jax.Array, PointMassState]:
        """A new episode on ``state``'s goal."""
        return self.reset_to_level(key, state.goal)

    def achieved(self, obs: jax.Array) -> jax.Array:
        """The goal coordinates observations (..., 6) have reached: their (x, y) (..., 2)."""
        return obs[..., :GOAL_SIZE]

    def feasible(self, goals: jax.Array) -> jax.Array:
        """Whether goals (..., 2) can be reached: closer than ``SUCCESS_DISTANCE`` to the square
        the joint limits allow (the limits' soft give, ~6e-5, left out)."""
        outside = jnp.maximum(jnp.abs(goals) - JOINT_RANGE, 0.0)
        return jnp.linalg.norm(outside, axis=-1) < SUCCESS_DISTANCE

    def distance(self, state: PointMassState) -> jax.Array:
        """() L2 distance from (x, y) to the goal: success is ``distance < SUCCESS_DISTANCE``."""
        return jnp.linalg.norm(state.qpos - state.goal, axis=-1)

    def step(self, key: jax.Array, state: PointMassState, action: jax.Array):
        """One step; no automatic reset (``zone.envs.base.with_new_episodes`` restarts).

        Returns:
            (obs (6,), state, reward () float32, done () bool, info) with ``info`` holding
            ``solved`` (the goal was reached) and ``truncated`` (the time limit ended it).
        """
        del key
        qpos, qvel = physics_step(state.qpos, state.qvel,
                                  jnp.asarray(action, state.qpos.dtype))
        state = state.replace(qpos=qpos, qvel=qvel, time=state.time + 1)
        distance = self.distance(state)
        solved = distance < SUCCESS_DISTANCE
        truncated = ~solved & (state.time >= self.max_steps)
        info = {"solved": solved, "truncated": truncated}
        return (self.observe(state), state, (-distance).astype(jnp.float32), solved | truncated,
                info)

    def test_cases(self) -> tuple[cases.TestCase, ...]:
        """CuSP's point-mass evaluation cases (``get_test_cases``): ``random_OOD`` and
        ``random``."""
        return (cases.TestCase("random_OOD", True, sample_test_goals),
                cases.in_domain(self.goal_low, self.goal_high))

    def task_metrics(self, goals: jax.Array) -> dict:
        """Of a batch of goals (K, 2): mean distance from the start ("goal_distance") and the
        share inside the teacher's box ("goal_in_box")."""
        return {"goal_distance": jnp.linalg.norm(goals, axis=-1).mean(),
                "goal_in_box": jnp.all(jnp.abs(goals) <= GOAL_BOUND, axis=-1).mean()}
