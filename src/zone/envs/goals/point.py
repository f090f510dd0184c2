"""rllab-curriculum's point mass in a maze, the world of Goal GAN's maze experiments, in pure JAX.

What the reference runs (``curriculum/envs/maze/point_env.py``, ``point_maze_env.py``,
``maze_env.py``, ``curriculum/envs/goal_env.py``, rllab's ``normalized_env.py`` and
``mujoco_env.py``, the model ``vendor/mujoco_models/point2.xml``; ``assets/point.xml`` is the same
point written afresh):

- A sphere of radius 0.1 and density 100 (mass 0.419) on two slide joints x and y, no damping or
  armature, its centre 0.1 above the floor; RK4 with a 0.02 s step, one MuJoCo step per action.
  The floor touches the sphere at distance exactly 0, which MuJoCo excludes from the contact
  constraints: it exerts nothing.
- Actions in [-1, 1] are mapped affinely onto the actuators' control range [-2, 2] and clipped
  to it (rllab's ``NormalizedEnv``); the motors' gear is 1, so the control is the force.
- The maze's wall blocks (2 x 2 x 1 boxes) are MuJoCo geoms that collide with the sphere
  (``maze_env.py`` gives them contype and conaffinity 1, the sphere has contype 1), so the walls
  push back with MuJoCo's soft contacts: this module solves MuJoCo's contact problem for a sphere
  against axis-aligned boxes (pyramidal friction cone, friction 1, MuJoCo's default solver
  parameters) at every RK4 stage, as ``mj_step`` does.
- On top of the physics, ``MazeEnv.step`` (``MANUAL_COLLISION``) undoes a step whose new centre
  lies in a wall cell (bounds inclusive): x, y go back to the old position and the new velocity is
  kept.
- Observation (x, y, vx, vy, goal_x, goal_y): joint positions and velocities after that rule, and
  the goal (``GoalExplorationEnv`` appends it).
- Reward 1 when the L2 distance from (x, y) to the goal is below ``eps`` (strictly) and the goal is
  feasible (``only_feasible``), and the episode then ends (``terminate_env``); 0 otherwise.
- The inner ``PointEnv`` also ends the episode, with reward 0, when the 3-D distance between the
  sphere's centre and the target body (a second body whose joints hold the goal, its centre 0.01
  higher) is below 0.1, unless the wall rule undid the step. For a feasible goal the reward rule
  has fired first; it matters only for goals in walls.
- Episodes start at rest at the origin and last at most ``horizon`` steps.

Shapes: ``qpos``, ``qvel``, ``goal`` (2,), observations (6,), actions (2,); batch with ``vmap``.
Everything follows the dtype of the state, so the same code runs in float32 (the default) and,
under ``jax.enable_x64``, in float64.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from zone.envs.base import Box
from zone.envs.goals import maps

# point2.xml: the sphere ``pointbody`` (size 0.1, pos z 0.1, default density 100) and the
# target body (pos z .01, its sphere at z 0.1 above it).
SPHERE_RADIUS = 0.1
SPHERE_DENSITY = 100.0
POINT_MASS = SPHERE_DENSITY * 4.0 / 3.0 * math.pi * SPHERE_RADIUS**3
SPHERE_HEIGHT = 0.1
TARGET_HEIGHT = 0.11
TIMESTEP = 0.02
# point2.xml's motors: ctrlrange -2 2, gear 1.
CONTROL_LIMIT = 2.0
# maze_env.py: a wall block is maze_height (0.5) * maze_size_scaling (2) tall, from the floor up.
WALL_TOP = 1.0
# point_env.py: PointEnv's reward_dist_threshold, its own end-of-episode distance.
TARGET_TOUCH_DISTANCE = 0.1

# MuJoCo's contact parameters for these geoms: point2.xml's default friction (1 0.5 0.5, the
# first is the sliding one), and MuJoCo's defaults for what neither file sets: solref
# (0.02, 1), solimp (0.9, 0.95, 0.001, 0.5, 2), impratio 1, pyramidal cones.
FRICTION = 1.0
SOLREF_TIMECONST, SOLREF_DAMPRATIO = 0.02, 1.0
SOLIMP_D0, SOLIMP_DMAX, SOLIMP_WIDTH, SOLIMP_MIDPOINT, SOLIMP_POWER = 0.9, 0.95, 0.001, 0.5, 2.0
IMPRATIO = 1.0
# MuJoCo raises a time constant below two timesteps to two timesteps (its "refsafe" default).
TIMECONST = max(SOLREF_TIMECONST, 2 * TIMESTEP)
CONTACT_DAMPING = 2.0 / (SOLIMP_DMAX * TIMECONST)
CONTACT_STIFFNESS = 1.0 / (SOLIMP_DMAX**2 * TIMECONST**2 * SOLREF_DAMPRATIO**2)
# MuJoCo's body_invweight0 of the sphere: the mean of its inverse mass over the three
# translation axes, of which the slide joints move two.
BODY_INVWEIGHT = 2.0 / (3.0 * POINT_MASS)
# The regulariser of a pyramid edge is (1 - imp) / imp times this: MuJoCo's diagonal estimate
# (1 + mu^2) * invweight, scaled by 2 mu^2 / impratio for pyramidal cones.
EDGE_REGULARISER_SCALE = 2.0 * FRICTION**2 / IMPRATIO * (1.0 + FRICTION**2) * BODY_INVWEIGHT
# Newton iterations on the contact problem and the step sizes its line search tries; the problem
# is a convex piecewise quadratic in two unknowns, solved exactly once the active rows settle
# (five iterations sufficed on 1,500 random contact states; three more for margin).
NEWTON_ITERATIONS = 8
LINE_SEARCH_STEPS = 0.5 ** np.arange(4)
# MuJoCo's RK4 (mj_RungeKutta), the classic tableau: how far ahead, in steps, stages 2 to 4
# evaluate the derivative of the one before, and the stages' weights.
RK4_AHEAD = (0.5, 0.5, 1.0)
RK4_WEIGHTS = (1 / 6, 1 / 3, 1 / 3, 1 / 6)


@struct.dataclass
class PointState:
    """qpos, qvel, goal: (2,) float; time: () int32, steps taken in the episode."""

    qpos: jax.Array
    qvel: jax.Array
    goal: jax.Array
    time: jax.Array


def sphere_box_contacts(qpos: jax.Array, wall_boxes: jax.Array) -> tuple[jax.Array, jax.Array]:
    """MuJoCo's sphere-box collision of the point with each of some wall blocks.

    Args:
        qpos: (2,) the sphere's (x, y); its centre is at height ``SPHERE_HEIGHT``.
        wall_boxes: (W, 4) (x_min, x_max, y_min, y_max), each block spanning z in [0, WALL_TOP].

    Returns:
        dist (W,): signed distance between the surfaces (negative: penetration);
        normal (W, 3): unit contact normal from the sphere into the block.
    """
    lower, upper = wall_boxes[:, 0::2], wall_boxes[:, 1::2]
    nearest = jnp.clip(qpos, lower, upper)
    offset = nearest - qpos
    length = jnp.linalg.norm(offset, axis=-1)
    inside = (length == 0)[:, None]
    outside_normal = jnp.concatenate(
        [offset / jnp.where(inside, 1.0, length[:, None]), jnp.zeros_like(length)[:, None]], -1)
    # A centre inside a block leaves through the nearest face, the floor-level bottom included.
    depths = jnp.concatenate([
        qpos - lower, upper - qpos,
        jnp.broadcast_to(jnp.array([SPHERE_HEIGHT, WALL_TOP - SPHERE_HEIGHT], qpos.dtype),
                         (wall_boxes.shape[0], 2)),
    ], axis=-1)
    # Into the block from its x_min, y_min, x_max, y_max, bottom and top faces (depths' order).
    face_normals = jnp.array([[1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]],
                             qpos.dtype)
    inside_normal = face_normals[jnp.argmin(depths, axis=-1)]
    dist = jnp.where(inside[:, 0], -jnp.min(depths, axis=-1), length) - SPHERE_RADIUS
    return dist, jnp.where(inside, inside_normal, outside_normal)


def _impedance(depth: jax.Array) -> jax.Array:
    """MuJoCo's solimp impedance at a penetration depth (>= 0)."""
    ratio = jnp.clip(depth / SOLIMP_WIDTH, 0.0, 1.0)
    rising = ratio**SOLIMP_POWER / SOLIMP_MIDPOINT ** (SOLIMP_POWER - 1)
    falling = 1 - (1 - ratio) ** SOLIMP_POWER / (1 - SOLIMP_MIDPOINT) ** (SOLIMP_POWER - 1)
    shape = jnp.where(ratio <= SOLIMP_MIDPOINT, rising, falling)
    return SOLIMP_D0 + shape * (SOLIMP_DMAX - SOLIMP_D0)


def _pyramid_rows(dist, normal, is_wall, qvel):
    """The constraint rows of the contacts with candidate blocks (C,): Jacobians (C * 4, 2),
    reference accelerations (C * 4,), inverse regularisers (C * 4,), zero for blocks that are not
    walls or do not touch."""
    # Each contact's pyramid has the edges J_n +- mu J_t for its two tangents t, where J maps
    # the joints' velocity to the block's velocity relative to the sphere.
    normal_rows = -normal[:, :2]
    vertical = jnp.abs(normal[:, 2:]) > 0.5
    # Through a side face one tangent is vertical, which the x, y joints cannot move, and the
    # other is the normal turned by 90 degrees; through the bottom face (a centre deep inside
    # a block) the tangents are x and y.
    tangent_a = jnp.where(vertical, jnp.array([1.0, 0.0], qvel.dtype), 0.0)
    tangent_b = jnp.where(vertical, jnp.array([0.0, 1.0], qvel.dtype),
                          jnp.stack([-normal[:, 1], normal[:, 0]], -1))
    jacobians = jnp.stack([normal_rows + FRICTION * tangent_a, normal_rows - FRICTION * tangent_a,
                           normal_rows + FRICTION * tangent_b, normal_rows - FRICTION * tangent_b],
                          1)
    touching = is_wall & (dist < 0)
    depth = jnp.where(touching, -dist, 0.0)
    imp = _impedance(depth)
    velocity = jacobians @ qvel
    reference = -CONTACT_DAMPING * velocity + CONTACT_STIFFNESS * imp[:, None] * depth[:, None]
    inverse_regulariser = jnp.where(touching, imp / ((1 - imp) * EDGE_REGULARISER_SCALE), 0.0)
    inverse_regulariser = jnp.broadcast_to(inverse_regulariser[:, None], velocity.shape)
    return jacobians.reshape(-1, 2), reference.reshape(-1), inverse_regulariser.reshape(-1)


def _solve_contacts(free_acceleration, jacobians, reference, weights):
    """MuJoCo's constraint problem in acceleration space:
    argmin_a  m/2 |a - a_free|^2 + sum_i w_i/2 min(J_i a - aref_i, 0)^2  (a (2,)), by Newton's
    method with a line search. Written out per coordinate: with two unknowns and a handful of
    rows, small matrix products cost more than they compute."""
    jx, jy = jacobians[:, 0], jacobians[:, 1]
    free_x, free_y = free_acceleration[0], free_acceleration[1]
    steps = jnp.asarray(LINE_SEARCH_STEPS, free_acceleration.dtype)

    def cost(ax, ay):
        residual = jnp.minimum(ax[..., None] * jx + ay[..., None] * jy - reference, 0.0)
        return (0.5 * POINT_MASS * ((ax - free_x) ** 2 + (ay - free_y) ** 2)
                + 0.5 * jnp.sum(weights * residual**2, -1))

    def newton(acceleration, _):
        ax, ay = acceleration
        residual = ax * jx + ay * jy - reference
        active = jnp.where(residual < 0, weights, 0.0)
        gx = POINT_MASS * (ax - free_x) + jnp.sum(active * residual * jx)
        gy = POINT_MASS * (ay - free_y) + jnp.sum(active * residual * jy)
        h_xx = POINT_MASS + jnp.sum(active * jx * jx)
        h_xy = jnp.sum(active * jx * jy)
        h_yy = POINT_MASS + jnp.sum(active * jy * jy)
        determinant = h_xx * h_yy - h_xy**2
        dx = -(h_yy * gx - h_xy * gy) / determinant
        dy = -(h_xx * gy - h_xy * gx) / determinant
        costs = cost(ax + steps * dx, ay + steps * dy)
        best = jnp.argmin(costs)
        improves = costs[best] < cost(ax, ay)
        return jnp.where(improves, jnp.stack([ax + steps[best] * dx, ay + steps[best] * dy]),
                         acceleration), None

    return jax.lax.scan(newton, free_acceleration, None, NEWTON_ITERATIONS)[0]


def nearby_walls(qpos: jax.Array, layout: maps.MazeMap) -> tuple[jax.Array, jax.Array]:
    """The 2 x 2 cells around the grid corner nearest to ``qpos`` (2,): the only cells a disc of
    radius 0.1 can overlap. Returns their boxes (4, 4) (x_min, x_max, y_min, y_max) and whether
    each is a wall (4,); cells beyond the layout are not."""
    robot_i, robot_j = layout.robot_cell
    height, width = len(layout.rows), len(layout.rows[0])
    walls = np.pad(np.array([[cell == maps.WALL for cell in row] for row in layout.rows]), 1)
    # In these grid coordinates cell j spans [j, j + 1) of ``column`` and cell i [i, i + 1) of
    # ``row``; the nearest grid line is round(column), between cells round(column) - 1 and it.
    column = qpos[0] / layout.scale + robot_j + 0.5
    row = qpos[1] / layout.scale + robot_i + 0.5
    first_j = jnp.clip(jnp.round(column).astype(jnp.int32) - 1, -1, width - 1)
    first_i = jnp.clip(jnp.round(row).astype(jnp.int32) - 1, -1, height - 1)
    cell_j = first_j + jnp.array([0, 1, 0, 1])
    cell_i = first_i + jnp.array([0, 0, 1, 1])
    centre_x = (cell_j - robot_j).astype(qpos.dtype) * layout.scale
    centre_y = (cell_i - robot_i).astype(qpos.dtype) * layout.scale
    half = layout.scale / 2
    boxes = jnp.stack([centre_x - half, centre_x + half, centre_y - half, centre_y + half], -1)
    return boxes, jnp.asarray(walls)[cell_i + 1, cell_j + 1]


def acceleration(qpos: jax.Array, qvel: jax.Array, force: jax.Array,
                 layout: maps.MazeMap | None) -> jax.Array:
    """The joints' acceleration (2,) under the motor force (2,) and, in a maze ``layout``, the
    walls' contact forces: MuJoCo's ``qacc``. ``layout`` None: free flight."""
    free_acceleration = force / POINT_MASS
    if layout is None:
        return free_acceleration
    boxes, is_wall = nearby_walls(qpos, layout)
    dist, normal = sphere_box_contacts(qpos, boxes)
    rows = _pyramid_rows(dist, normal, is_wall, qvel)
    return _solve_contacts(free_acceleration, *rows)


def rk4_step(qpos: jax.Array, qvel: jax.Array, force: jax.Array,
             layout: maps.MazeMap | None) -> tuple[jax.Array, jax.Array]:
    """One MuJoCo RK4 step of ``TIMESTEP`` with the force held over it, in a maze ``layout``
    with wall contacts or (None) in free flight; returns (qpos, qvel)."""
    stage_velocities = [qvel]
    stage_accelerations = [acceleration(qpos, qvel, force, layout)]
    for ahead in RK4_AHEAD:
        stage_qpos = qpos + ahead * TIMESTEP * stage_velocities[-1]
        stage_qvel = qvel + ahead * TIMESTEP * stage_accelerations[-1]
        stage_velocities.append(stage_qvel)
        stage_accelerations.append(acceleration(stage_qpos, stage_qvel, force, layout))
    new_qpos = qpos + TIMESTEP * sum(w * v for w, v in zip(RK4_WEIGHTS, stage_velocities))
    new_qvel = qvel + TIMESTEP * sum(w * a for w, a in zip(RK4_WEIGHTS, stage_accelerations))
    return new_qpos, new_qvel


def action_to_force(action: jax.Array) -> jax.Array:
    """rllab's NormalizedEnv: [-1, 1] onto the control range [-2, 2], then clipped to it."""
    low, high = -CONTROL_LIMIT, CONTROL_LIMIT
    return jnp.clip(low + (action + 1.0) * 0.5 * (high - low), low, high)


@dataclass(frozen=True)
class PointMaze:
    """The point mass in one of the Goal GAN mazes, as a world (see ``zone.envs.base``).

    Args:
        maze: "u-maze" or "spiral" (``maps.get``).
        max_steps: the episode limit; None: the task's horizon (200 U-maze, 500 spiral).
        eps: the success distance; None: the task's (0.3).
        wall_contacts: True (what the reference runs): the walls push back with MuJoCo's
            contacts, and the step-undo rule applies on top; False: the step-undo rule alone,
            walls without physics (cheaper by far; what FACTS.md describes).

    Hashable and compared by these settings, so it can be a static argument of ``jit``.
    """

    maze: str = "u-maze"
    max_steps: int | None = None
    eps: float | None = None
    wall_contacts: bool = True
    layout: maps.MazeMap = field(init=False, repr=False, compare=False)
    task: maps.GoalTask = field(init=False, repr=False, compare=False)

    observation_space = Box((6,))
    action_space = Box((2,), -1.0, 1.0)

    def __post_init__(self):
        layout, task = maps.get(self.maze), maps.POINT_TASKS[self.maze]
        object.__setattr__(self, "layout", layout)
        object.__setattr__(self, "task", task)
        if self.max_steps is None:
            object.__setattr__(self, "max_steps", task.horizon)
        if self.eps is None:
            object.__setattr__(self, "eps", task.eps)

    def example_observation(self) -> jax.Array:
        """Zeros (6,) float32."""
        return jnp.zeros(self.observation_space.shape, jnp.float32)

    def observe(self, state: PointState) -> jax.Array:
        """(x, y, vx, vy, goal_x, goal_y)."""
        return jnp.concatenate([state.qpos, state.qvel, state.goal])

    def reset_to_level(self, key: jax.Array, goal: jax.Array) -> tuple[jax.Array, PointState]:
        """Starts an episode at rest at the origin towards ``goal`` (2,). ``key`` is unused: the
        reference's start is deterministic."""
        del key
        goal = jnp.asarray(goal)
        goal = goal.astype(jnp.promote_types(goal.dtype, jnp.float32))
        state = PointState(qpos=jnp.zeros_like(goal), qvel=jnp.zeros_like(goal), goal=goal,
                           time=jnp.zeros((), jnp.int32))
        return self.observe(state), state

    def restart(self, key: jax.Array, state: PointState) -> tuple[jax.Array, PointState]:
        """A new episode on ``state``'s goal."""
        return self.reset_to_level(key, state.goal)

    @property
    def goal_low(self) -> tuple[float, float]:
        return self.task.goal_low

    @property
    def goal_high(self) -> tuple[float, float]:
        return self.task.goal_high

    def coverage_goals(self) -> np.ndarray:
        """(G, 2) float32: the coverage evaluation's grid, 4 x 4 goals per free cell."""
        return self.layout.coverage_goals()

    def achieved(self, obs: jax.Array) -> jax.Array:
        """The goal coordinates observations (..., 6) have reached: their (x, y) (..., 2)."""
        return obs[..., :2]

    def position(self, state: PointState) -> np.ndarray:
        """The (x, y) a picture of the episode draws (2,): the point's."""
        return np.asarray(state.qpos)

    def feasible(self, goals: jax.Array) -> jax.Array:
        """Whether goals (..., 2) lie in the free space (the reference's ``is_feasible``)."""
        return self.layout.feasible(goals)

    def distance(self, state: PointState) -> jax.Array:
        """() L2 distance from (x, y) to the goal: success is ``distance < eps``."""
        return jnp.linalg.norm(state.qpos - state.goal, axis=-1)

    def step(self, key: jax.Array, state: PointState, action: jax.Array):
        """One step; no automatic reset (the episode-replay wrapper restarts episodes).

        Returns:
            (obs (6,), state, reward () float32, done () bool, info) with ``info`` holding
            ``solved`` (the goal was reached) and ``truncated`` (the time limit ended it).
        """
        del key
        force = action_to_force(jnp.asarray(action, state.qpos.dtype))
        qpos, qvel = rk4_step(state.qpos, state.qvel, force,
                              self.layout if self.wall_contacts else None)
        undone = self.layout.in_wall(qpos)
        target_offset = jnp.append(qpos - state.goal, TARGET_HEIGHT - SPHERE_HEIGHT)
        touches_target = ~undone & (jnp.linalg.norm(target_offset) < TARGET_TOUCH_DISTANCE)
        state = state.replace(qpos=jnp.where(undone, state.qpos, qpos), qvel=qvel,
                              time=state.time + 1)
        solved = self.distance(state) < self.eps
        if self.task.only_feasible:
            solved = solved & self.layout.feasible(state.goal)
        ended = solved | touches_target
        truncated = ~ended & (state.time >= self.max_steps)
        info = {"solved": solved, "truncated": truncated}
        return (self.observe(state), state, solved.astype(jnp.float32), ended | truncated, info)

    def task_metrics(self, goals: jax.Array) -> dict:
        """Of a batch of goals (K, 2): mean distance from the start ("goal_distance") and the
        share inside the free space ("goal_feasible")."""
        return {"goal_distance": jnp.linalg.norm(goals, axis=-1).mean(),
                "goal_feasible": self.layout.feasible(goals).mean()}
