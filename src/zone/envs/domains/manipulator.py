"""Du et al.'s (CuSP) manipulator goal domains ``reach`` and ``toss``: dm_control's planar
manipulator starting with the ball in its grasp, asked to bring the ball to a goal (x, z), as
pure worlds on ``zone.envs.mujoco_host``.

The reference is yuqingd/cusp (74b629e): ``envs/registry.py:53-66`` builds
``dmc2gym.make("manipulator", "bring_ball")`` (dmc2gym's default ``frame_skip`` 1; dm_control's
default ``fully_observable=True``, ``suite/manipulator.py:70-82``) wrapped in
``envs/SelfPlay.py``'s ``SelfPlayEnvManipulator`` (``:464-594``) as task ``reach`` or ``toss``.
The model is the installed dm_control's
``suite/manipulator.xml`` through its ``make_model(use_peg=False, insert=False)``
(``suite/manipulator.py:46-67``, loaded from the package, not copied): the arm, the ball and
the ball's target. The rules, with the reference's lines:

- Start at rest with the ball in the hand: qpos = qvel = 0 for the arm (``SelfPlay.py:476,
  499``; ``object_init_probs = [1, 0, 0]``, ``:479``); after a forward pass at qpos = 0 the ball's
  (x, z) is the ``grasp`` site's x, z and its angle pi - arctan2(xmat zx, xx) (``:486-492``): the
  arm stands straight up and the ball sits at (0, 0.915) (``BALL_START``). ``sim_update_qpos_qvel``
  (``:501-507``) then moves the ``target_ball`` body to the goal, sets its quaternion's qw, qy to
  0, writes qpos (the ball's joints ``ball_x, ball_z, ball_y``, ``manipulator.py:180``) and zero
  qvel, and runs a forward pass; dm_control's reset had zeroed the solver's warm start and the
  control (``mj_resetData``, ``mujoco/engine.py:306-318``). Here: the same start, computed once
  on the host.
- The target is a model field (``body_pos``), one per environment in the reference. Its geom is
  of class ``ghost`` (``manipulator.xml:52-54, 163-166``: contype = conaffinity = 0) and its body
  has no joint, so it touches nothing and moves nothing: the physics does not depend on where it
  is. The host's model keeps it where the XML has it and the observation's ``target_pos`` is
  computed from the goal: a child of the world without joints has its xpos = body_pos. Its
  quaternion (1, 0, 0, 0 after MuJoCo normalises the zeroed one) is read from the host's model,
  zeroed as the reference zeroes it (``build_model``).
- One action: clipped to [-1, 1] (``SelfPlay.py:548``), then dmc2gym's affine map from [-1, 1]
  onto the motors' ctrlrange (``wrappers.py`` ``DMCWrapper._convert_action``, in float64, back to
  float32), every ctrlrange being [-1, 1] (``manipulator.xml:203-209``): the identity except for
  actions of magnitude below 2^-29, which the float64 ``action + 1`` rounds (``dmc2gym_control``).
  The control is held for dm_control's ``_CONTROL_TIMESTEP = .01`` (``manipulator.py:32``): 10
  Euler steps of the model's 0.001 s (``manipulator.xml:16``).
- Observation (``full_state_with_goal``, what the SAC agents read, ``agents/sac_trainer.py:396``,
  ``SelfPlay.py:554``): dm_control's ``Bring.get_observation`` (``manipulator.py:252-263``) in its
  dict order, each value flattened (``SelfPlay.py:524``; dmc2gym's ``_flatten_obs`` alike):
  ``arm_pos`` (sin, cos of the 8 arm joints in ``_ARM_JOINTS`` order, ``:36-37, 133-136``: 16),
  ``arm_vel`` (8), ``touch`` (log1p of the 5 touch sensors, ``:40-41, 153-154``: 5), ``hand_pos``,
  ``object_pos`` (``body_2d_pose``: xpos x, z and xquat qw, qy, ``:142-151``: 4 each),
  ``object_vel`` (the ball's joints, x z y: 3), ``target_pos`` (4); then the goal (x, z): 46
  values. The goal is the last two and ``target_pos`` is the goal too: the state without the
  goal still shows it, as the reference's ``full_state`` does.
- Touch: the touch sensors read contact forces, an acceleration-stage quantity. dm_control's
  Euler step (``mujoco/engine.py:147-162`` installed; cusp's vendored ``engine.py:149-166`` with
  ``rl/control.py:101-102``) ends each physics step with ``mj_step1``, which does not recompute
  them: the observed touch is the one ``mj_step2`` computed in the control step's last physics
  step, at the state before its integration (9 ms into the step) and the step's control. The host
  reads what a forward pass at the new state computes, so the step runs as two host calls: 9
  physics steps, whose final forward pass is at that state and gives the touch, then 1. The
  trajectory is the same, bit for bit (a forward pass changes no state); the split costs three
  extra forward passes a step (about a quarter of the throughput).
- The achieved point is the ball's (x, z), ``body_2d_pose`` without orientation
  (``SelfPlay.py:522``). Reward: minus the L2 distance to the goal (``:561-562``, in float32 as
  the reference's ``torch.FloatTensor``); success: distance < 0.1, strictly (``:564``); the
  episode ends on success (``:577``) or at the horizon.
- Goals: the teacher's box, ``reach`` x in [-.25, .25], z in [.1, .6] (``SelfPlay.py:532``),
  ``toss`` x in [-.5, .5], z in [.5, 1.3] (``:534``). ``toss`` only: every goal set is replaced by
  (0, .915) with probability 0.1 (``set_goal``, ``:511-513``), for each training episode of each
  student (``sac_trainer.py:373-381``) and each evaluation episode, test goals included
  (``:152-162``); the replacement is the ball's start, reached at once. Here ``reset_to_level``
  draws it from its key (``replaced_goal``); the state keeps the proposed goal for ``restart``.
- Test cases (``get_test_cases``, ``SelfPlay.py:26-42``): ``random`` (uniform on the box,
  ``:88-89``) and ``random_OOD`` (``:99-106``): with probability .33 / .34 / .33 (thresholds .33
  and .67) a band of the full space (reach [-.4, .4] x [.1, .8], ``:67-71``; toss [-.6, .6] x
  [.5, 1.4], ``:62-66``) beside the box: left (x in [full low, box low], z in the box's range),
  right (x in [box high, full high]) or top (x in the box's range, z in [box high, full high]).
  The reference draws one band per evaluation episode for all its processes (one process,
  ``config/train.yaml:19``); here each goal draws its own. ``toss`` adds the fixed
  ``top_right_OOD`` (.6, 1.4), ``top_mid_OOD`` (0, 1.4) and ``top_left_OOD`` (-.6, 1.4)
  (``:37-38``; ``:118-129, 142-147``).
- Horizon: ``range(max_episode_steps - 1)`` steps per training episode with ``num_steps_bob =
  1000`` (``agents/sac_trainer.py:392``, ``config/train.yaml:29-30``): 999 (a field of
  ``ManipulatorTask``), bounded by dm_control's own limit, 10 s (``manipulator.py:33``): 1000.

The reference ran MuJoCo 2.0 with cusp's vendored dm_control, whose ``manipulator.py`` and
``manipulator.xml`` differ from the installed ones only in rendering (the background plane's
size, a camera) and in reading all sensors for ``touch`` (all five are the touch sensors). The
rules run in JAX on the float32 readout (the physics is float64, bit for bit dm_control's): the
sines and cosines of ``arm_pos`` and the log1p of ``touch`` are computed from float32 values,
within a few float32 roundings of the reference's, and a state within a float32 rounding of the
success boundary may be judged differently.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from zone.envs.base import Box, TaskWorld
from zone.envs.domains import cases
from zone.envs.mujoco_host import NativePhysics

# dm_control suite/manipulator.py:32-33, 36-37, 40-41, 180.
CONTROL_TIMESTEP = 0.01
TIME_LIMIT_STEPS = 1000
ARM_JOINTS = ("arm_root", "arm_shoulder", "arm_elbow", "arm_wrist", "finger", "fingertip",
              "thumb", "thumbtip")
TOUCH_SENSORS = ("palm_touch", "finger_touch", "thumb_touch", "fingertip_touch",
                 "thumbtip_touch")
BALL, HAND, TARGET, GRASP = "ball", "hand", "target_ball", "grasp"
BALL_JOINTS = ("ball_x", "ball_z", "ball_y")
# dmc2gym's action space over the motors' ctrlrange [-1, 1] (SelfPlay.py:548 clips to it).
ACTION_LIMIT = 1.0
GOAL_SIZE = 2
# Row-major 3x3 xmat entries and xpos / xquat components (dm_control's named columns).
XMAT_XX, XMAT_ZX = 0, 6
X, Z = 0, 2
QW, QY = 0, 2
XPOS_SIZE, XQUAT_SIZE = 3, 4
# body_2d_pose: x, z, qw, qy.
POSE_SIZE = 4
# SelfPlay.py:564: success below this distance, strictly.
SUCCESS_DISTANCE = 0.1
# SelfPlay.py:511-513: toss replaces a goal by the ball's start with this probability.
TOSS_REPLACEMENT_PROBABILITY = 0.1
TOSS_REPLACEMENT_GOAL = (0.0, 0.915)
# SelfPlay.py:101-105: random_OOD's band is left below .33, right below .67, else top.
OOD_BAND_THRESHOLDS = (0.33, 0.67)
LEFT, RIGHT, TOP = 0, 1, 2
# The ball's (x, z) at the start (the grasp site with the arm straight up); the tests check it.
BALL_START = (0.0, 0.915)
OBSERVATION_SIZE = 46


def _top_right(low, high):
    return (high[0], high[1])


def _top_mid(low, high):
    return ((low[0] + high[0]) / 2, high[1])


def _top_left(low, high):
    return (low[0], high[1])


# SelfPlay.py:118-129, 142-147: the fixed test goals on the full space's edges.
FIXED_TEST_GOALS = {"top_right_OOD": _top_right, "top_mid_OOD": _top_mid,
                    "top_left_OOD": _top_left}


@dataclass(frozen=True)
class ManipulatorTask:
    """The goal domain's settings; goals are the ball's (x, z).

    name: "reach" or "toss".
    goal_low, goal_high: the teacher's box (``SelfPlay.py:532, 534``).
    full_low, full_high: the full space whose bands beside the box are ``random_OOD``
        (``SelfPlay.py:62-71``).
    fixed_test_cases: names of the fixed test goals (``FIXED_TEST_GOALS``).
    replacement_probability, replacement_goal: a goal set is replaced by ``replacement_goal``
        with this probability (toss's ``set_goal``; 0 for reach).
    horizon: steps per episode, at most dm_control's 1000.
    """

    name: str
    goal_low: tuple[float, float]
    goal_high: tuple[float, float]
    full_low: tuple[float, float]
    full_high: tuple[float, float]
    fixed_test_cases: tuple[str, ...] = ()
    replacement_probability: float = 0.0
    replacement_goal: tuple[float, float] = TOSS_REPLACEMENT_GOAL
    horizon: int = 999

    def __post_init__(self):
        if not 1 <= self.horizon <= TIME_LIMIT_STEPS:
            raise ValueError(f"horizon must be in [1, {TIME_LIMIT_STEPS}] (dm_control's time "
                             f"limit), got {self.horizon}")
        unknown = set(self.fixed_test_cases) - set(FIXED_TEST_GOALS)
        if unknown:
            raise ValueError(f"unknown fixed test cases {sorted(unknown)}")

    @property
    def fixed_test_goals(self) -> tuple[tuple[float, float], ...]:
        """The fixed test goals (x, z), in ``fixed_test_cases`` order."""
        return tuple(FIXED_TEST_GOALS[name](self.full_low, self.full_high)
                     for name in self.fixed_test_cases)


REACH = ManipulatorTask("reach", goal_low=(-0.25, 0.1), goal_high=(0.25, 0.6),
                        full_low=(-0.4, 0.1), full_high=(0.4, 0.8))
TOSS = ManipulatorTask("toss", goal_low=(-0.5, 0.5), goal_high=(0.5, 1.3),
                       full_low=(-0.6, 0.5), full_high=(0.6, 1.4),
                       fixed_test_cases=("top_right_OOD", "top_mid_OOD", "top_left_OOD"),
                       replacement_probability=TOSS_REPLACEMENT_PROBABILITY)
TASKS = {"reach": REACH, "toss": TOSS}


def build_model() -> mujoco.MjModel:
    """The installed dm_control's bring_ball model (the ball and its target, no peg or cup),
    with the target's qw, qy zeroed as the reference zeroes them (no physical effect)."""
    from dm_control.suite import manipulator

    xml, assets = manipulator.make_model(use_peg=False, insert=False)
    model = mujoco.MjModel.from_xml_string(xml, assets)
    model.body(TARGET).quat[[QW, QY]] = 0.0
    return model


def substeps(model: mujoco.MjModel) -> int:
    """Physics steps per control step (dm_control's ``n_sub_steps``: 10)."""
    steps = CONTROL_TIMESTEP / model.opt.timestep
    if not np.isclose(steps, round(steps)) or round(steps) < 2:
        raise ValueError(f"control step {CONTROL_TIMESTEP} is no multiple (> 1) of "
                         f"{model.opt.timestep}")
    return round(steps)


def start_qpos(model: mujoco.MjModel) -> np.ndarray:
    """The reference's start qpos (nq,): zeros, the ball in the grasp (``SelfPlay.py:486-492``)."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    site = data.site(GRASP)
    qpos = np.zeros(model.nq)
    qpos[[model.joint(name).qposadr[0] for name in BALL_JOINTS]] = (
        site.xpos[X], site.xpos[Z], np.pi - np.arctan2(site.xmat[XMAT_ZX], site.xmat[XMAT_XX]))
    return qpos


def touch_rows(model: mujoco.MjModel) -> list[int]:
    """The sensordata rows of the touch sensors, in dm_control's order."""
    return [int(model.sensor(name).adr[0]) for name in TOUCH_SENSORS]


def readout(model: mujoco.MjModel) -> tuple:
    """The host's readout: qpos (nq), qvel (nv), the hand's and the ball's xpos (6), the hand's,
    the ball's and the target's xquat (12), the touch sensors (5): 45 values."""
    bodies = [model.body(name).id for name in (HAND, BALL)]
    return (("qpos", None), ("qvel", None), ("xpos", bodies),
            ("xquat", bodies + [model.body(TARGET).id]), ("sensordata", touch_rows(model)))


def dmc2gym_control(action: jax.Array) -> jax.Array:
    """dmc2gym's map of a clipped action onto ctrlrange [-1, 1]: ``((a + 1) / 2) * 2 - 1`` in
    float64, back to float32. Only ``a + 1`` rounds, and only for |a| < 2^-29: onto multiples of
    2^-52 above 1 (a > 0) and 2^-53 below (a < 0), ties to even; the result is +0 where it
    vanishes."""
    above = jnp.round(action * 2.0**52) * 2.0**-52
    below = jnp.round(action * 2.0**53) * 2.0**-53
    control = jnp.where(action >= 0, above, below)
    return jnp.where(control == 0, jnp.zeros_like(control), control)


def replaced_goal(key: jax.Array, goal: jax.Array, probability: float,
                  replacement) -> jax.Array:
    """The goal an episode plays: ``replacement`` with ``probability``, else ``goal`` (2,)
    (toss's ``set_goal``)."""
    goal = jnp.asarray(goal, jnp.float32)
    if probability == 0:
        return goal
    replace = jax.random.uniform(key) < probability
    return jnp.where(replace, jnp.asarray(replacement, jnp.float32), goal)


def ood_bands(task: ManipulatorTask) -> tuple[np.ndarray, np.ndarray]:
    """random_OOD's left, right and top bands (``SelfPlay.py:101-106``): (low (3, 2), high
    (3, 2))."""
    (bx0, bz0), (bx1, bz1) = task.goal_low, task.goal_high
    (fx0, _), (fx1, fz1) = task.full_low, task.full_high
    low = np.array([[fx0, bz0], [bx1, bz0], [bx0, bz1]], np.float32)
    high = np.array([[bx0, bz1], [fx1, bz1], [bx1, fz1]], np.float32)
    return low, high


def random_ood(task: ManipulatorTask) -> cases.GoalSampler:
    """random_OOD's sampler: each of the n goals picks its band (left below .33, right below .67,
    else top) and is uniform on it."""
    band_low, band_high = ood_bands(task)

    def sample(key: jax.Array, n: int) -> jax.Array:
        band_key, goal_key = jax.random.split(key)
        choice = jax.random.uniform(band_key, (n,))
        band = jnp.searchsorted(jnp.asarray(OOD_BAND_THRESHOLDS, jnp.float32), choice,
                                side="right")
        return jax.random.uniform(goal_key, (n, GOAL_SIZE), minval=jnp.asarray(band_low)[band],
                                  maxval=jnp.asarray(band_high)[band])

    return sample


@struct.dataclass
class ManipulatorState:
    """One episode: ``physics`` (2 S,) uint32 the float64 state's bits (``mujoco_host``), goal
    (2,) float32 the goal played, proposed (2,) float32 the goal asked for (they differ where
    toss replaced it), time () int32."""

    physics: jax.Array
    goal: jax.Array
    proposed: jax.Array
    time: jax.Array


class ManipulatorDomain(TaskWorld):
    """CuSP's reach or toss goal world (see the module's docstring): pure ``reset_to_level``,
    ``step`` and ``restart`` over one environment (vmap it); equal settings compare and hash
    equal.

    Args:
        task: the settings (``REACH``, ``TOSS``, or either with another horizon).
        nthread: threads stepping a batch (default: the machine's cores).
    """

    def __init__(self, task: ManipulatorTask, nthread: int | None = None):
        self.task = task
        self.model = build_model()
        model = self.model
        steps, spec = substeps(model), readout(model)
        # The last physics step's host, whose readout is the observation's but for the touch,
        # and the host of the steps before it, whose final forward pass gives the touch.
        self.native = NativePhysics(model, spec, 1, nthread)
        self.host = self.native.host
        self._leading = NativePhysics(model, (("sensordata", touch_rows(model)),), steps - 1,
                                      nthread)
        self.substeps = steps
        self._qpos_arm = np.array([model.joint(name).qposadr[0] for name in ARM_JOINTS])
        self._qvel_arm = np.array([model.joint(name).dofadr[0] for name in ARM_JOINTS])
        self._qvel_ball = np.array([model.joint(name).dofadr[0] for name in BALL_JOINTS])
        self._xpos = model.nq + model.nv
        self._xquat = self._xpos + 2 * XPOS_SIZE
        self._touch = slice(self._xquat + 3 * XQUAT_SIZE, self._xquat + 3 * XQUAT_SIZE
                            + len(TOUCH_SENSORS))
        # The ball's xpos in the readout and its (x, z) in the observation (after arm_pos,
        # arm_vel, touch and hand_pos).
        self._ball_xpos = self._xpos + XPOS_SIZE + np.array([X, Z])
        ball_obs = 3 * len(ARM_JOINTS) + len(TOUCH_SENSORS) + POSE_SIZE
        self._ball_xz = slice(ball_obs, ball_obs + GOAL_SIZE)
        self.observation_space = Box((OBSERVATION_SIZE,))
        self.action_space = Box((model.nu,), -ACTION_LIMIT, ACTION_LIMIT)
        self.start_qpos = start_qpos(model)
        self._start_bits, self._start_readout = self.native.start(self.start_qpos,
                                                                  np.zeros(model.nv))

    def observation(self, readout: jax.Array, goal: jax.Array) -> jax.Array:
        """The reference's ``full_state_with_goal`` (46,) from the readout (45,) and the played
        goal (x, z) (2,)."""
        nq, nv = self.model.nq, self.model.nv
        qpos, qvel = readout[:nq], readout[nq:nq + nv]
        arm = qpos[self._qpos_arm]
        xpos = readout[self._xpos:self._xquat].reshape(-1, XPOS_SIZE)[:, (X, Z)]
        xquat = readout[self._xquat:self._touch.start].reshape(-1, XQUAT_SIZE)[:, (QW, QY)]
        return jnp.concatenate([
            jnp.stack([jnp.sin(arm), jnp.cos(arm)], axis=-1).ravel(), qvel[self._qvel_arm],
            jnp.log1p(readout[self._touch]), xpos[0], xquat[0], xpos[1], xquat[1],
            qvel[self._qvel_ball], goal, xquat[2], goal])

    def achieved(self, obs: jax.Array) -> jax.Array:
        """The ball's (x, z) in observations (..., 46): (..., 2)."""
        return obs[..., self._ball_xz]

    def outcome(self, ball_xz: jax.Array, goal: jax.Array):
        """(solved () bool, reward () float32) with the ball at (x, z) (2,) for a goal (2,)."""
        distance = jnp.linalg.norm(ball_xz - goal)
        return distance < SUCCESS_DISTANCE, -distance

    def reset_to_level(self, key: jax.Array, goal: jax.Array):
        """An episode towards ``goal`` (x, z) (2,) from the ball-in-hand start; with toss, the goal
        played is (0, .915) with probability 0.1, drawn from ``key``: (obs (46,), state)."""
        proposed = jnp.asarray(goal, jnp.float32)
        played = replaced_goal(key, proposed, self.task.replacement_probability,
                               self.task.replacement_goal)
        state = ManipulatorState(physics=self._start_bits, goal=played, proposed=proposed,
                                 time=jnp.zeros((), jnp.int32))
        return self.observation(self._start_readout, played), state

    def restart(self, key: jax.Array, state: ManipulatorState):
        """A new episode on the same proposed goal (the replacement drawn again)."""
        return self.reset_to_level(key, state.proposed)

    def set_state(self, state: ManipulatorState, qpos: jax.Array, qvel: jax.Array):
        """The same episode moved to qpos (11,), qvel (11,) with a cold solver start: (obs,
        state). The touch there is a forward pass's with the control the host's data last held
        (a forward pass sets no control)."""
        bits, readout = self.native.set_state(qpos, qvel)
        return self.observation(readout, state.goal), state.replace(physics=bits)

    def qpos_qvel(self, state: ManipulatorState) -> tuple[np.ndarray, np.ndarray]:
        """The float64 qpos (..., 11) and qvel (..., 11) of (batched) states, on the host."""
        parts = self.host.unpack(np.asarray(state.physics))
        return parts["qpos"], parts["qvel"]

    def step(self, key: jax.Array, state: ManipulatorState, action: jax.Array):
        """One control step (no auto-reset).

        Returns:
            (obs (46,), state, reward () float32, done () bool, info) with ``info`` holding
            ``solved`` and ``truncated`` (the horizon cut the episode).
        """
        del key
        ctrl = dmc2gym_control(jnp.clip(jnp.asarray(action, jnp.float32), -ACTION_LIMIT,
                                        ACTION_LIMIT))
        bits, touch = self._leading.advance(state.physics, ctrl)
        bits, readout = self.native.advance(bits, ctrl)
        readout = readout.at[self._touch].set(touch)
        time = state.time + 1
        solved, reward = self.outcome(readout[self._ball_xpos], state.goal)
        truncated = ~solved & (time >= self.task.horizon)
        state = state.replace(physics=bits, time=time)
        return (self.observation(readout, state.goal), state, reward, solved | truncated,
                {"solved": solved, "truncated": truncated})

    def task_metrics(self, goals: jax.Array) -> dict:
        """Of goals (K, 2): their mean distance from the ball's start ("goal_distance"), mean
        height ("goal_z") and share inside the teacher's box ("goal_in_box")."""
        goals = jnp.asarray(goals, jnp.float32)
        inside = jnp.all((goals >= jnp.asarray(self.task.goal_low))
                         & (goals <= jnp.asarray(self.task.goal_high)), axis=-1)
        return {"goal_distance": jnp.linalg.norm(goals - jnp.asarray(BALL_START), axis=-1).mean(),
                "goal_z": goals[:, 1].mean(), "goal_in_box": inside.mean()}

    def test_cases(self) -> tuple[cases.TestCase, ...]:
        """CuSP's evaluation cases (``get_test_cases``): ``random_OOD``, toss's fixed
        ``top_right_OOD`` (.6, 1.4), ``top_mid_OOD`` (0, 1.4) and ``top_left_OOD`` (-.6, 1.4),
        and ``random``."""
        fixed = tuple(cases.TestCase(name, True, cases.fixed(goal)) for name, goal
                      in zip(self.task.fixed_test_cases, self.task.fixed_test_goals))
        return (cases.TestCase("random_OOD", True, random_ood(self.task)), *fixed,
                cases.in_domain(self.task.goal_low, self.task.goal_high))

    def in_domain_goals(self, key: jax.Array, n: int) -> jax.Array:
        """n goals (n, 2) uniform on the teacher's box."""
        return jax.random.uniform(key, (n, GOAL_SIZE), minval=jnp.asarray(self.task.goal_low),
                                  maxval=jnp.asarray(self.task.goal_high))

    def sample_test_goals(self, key: jax.Array, n: int) -> jax.Array:
        """The test goals (n + C, 2): n random_OOD goals, then the C fixed cases."""
        fixed = jnp.asarray(self.task.fixed_test_goals, jnp.float32).reshape(-1, GOAL_SIZE)
        return jnp.concatenate([random_ood(self.task)(key, n), fixed])


def make(name: str, horizon: int | None = None, nthread: int | None = None) -> ManipulatorDomain:
    """The ``reach`` or ``toss`` domain with episodes of ``horizon`` steps (None: 999)."""
    if name not in TASKS:
        raise ValueError(f"unknown manipulator task {name!r}; known: {', '.join(TASKS)}")
    task = TASKS[name] if horizon is None else dataclasses.replace(TASKS[name], horizon=horizon)
    return ManipulatorDomain(task, nthread)
