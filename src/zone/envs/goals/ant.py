"""Goal GAN's ant worlds: the free Ant and the Ant in the U-maze, with an MJX backend (pure JAX).

The worlds are rllab-curriculum's ``GoalExplorationEnv(normalize(AntEnv()))`` (free, run by
``curriculum/experiments/goals/goal_ant/ant_gan_algo.py``) and
``GoalExplorationEnv(normalize(AntMazeEnv()))`` (maze, ``maze_ant/maze_ant_gan_algo.py``), both
over the ant of ``curriculum/envs/maze/maze_ant/ant_target_env.py``:

- Actions in [-1, 1]^8, mapped affinely onto the motors' control range [-150, 150] and clipped
  (rllab's ``NormalizedEnv``); the motors have gear 1, so the control is the joint torque.
- One MuJoCo step per action (no ``frame_skip`` in the model): RK4 at dt 0.02.
- Start at the model's ``start`` keyframe, at rest, with no noise (``random_init_state`` is off).
- Observation (``ant_target_env.AntEnv.get_current_obs``, then the goal wrapper):
  qpos (15), qvel (14), contact forces ``cfrc_ext`` clipped to [-1, 1] (15 bodies x 6 = 90; the
  reference's goal marker counts as a body), the torso's rotation matrix (9), the torso subtree's
  centre of mass (3): 131 values; the free Ant then appends the centre of mass's (x, y)
  (``append_transformed_obs``) and both append the goal: 135 (free) and 133 (maze).
- The goal is compared with ``obs[-3:-1]`` of the ant's own observation: the (x, y) of the torso
  subtree's centre of mass, i.e. of the whole ant, not of the torso's frame.
- Reward 1 and the episode ends when that point is strictly within ``eps`` of the goal (and, in
  the maze, the goal is in free space: ``only_feasible``); the episode ends with reward 0 when the
  state is not finite or the torso's height leaves [0.3, 1.0]; it is cut at ``horizon`` steps.
- The maze's walls are box geoms of height 1 colliding with the ant (``maze_env.py`` with its
  defaults ``maze_height=0.5``, ``maze_size_scaling=2``); no manual collision rule
  (``AntMazeEnv`` leaves ``MANUAL_COLLISION`` off).

The observation needs the physics evaluated at the state after the step (rllab's
``forward_dynamics`` calls ``model.forward()`` after stepping), so each step here is a MuJoCo step,
a forward pass at the new state and ``rne_postconstraint`` for the contact forces (the reference
ran MuJoCo 1.31, whose forward pass filled ``cfrc_ext``; today only that call does).

Two backends implement the world interface of ``zone.envs.base`` over one environment (vmap
it), on the shared ``AntWorld``: ``AntMJX`` here, the physics in MJX (the GPU path), and
``zone.envs.goals.native.AntNative``, the physics in native MuJoCo on the host (the CPU path).
"""

from __future__ import annotations

import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from importlib import resources

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from zone.envs.base import Box, TaskWorld
from zone.envs.goals import maps

ANT_XML = "ant.xml"
TORSO = "torso"
START_KEYFRAME = "start"

# ant_target_env.AntEnv.step: the episode continues while 0.3 <= torso z <= 1.0 (inclusive).
HEALTHY_Z_MIN, HEALTHY_Z_MAX = 0.3, 1.0
# ant_target_env.AntEnv.get_current_obs: np.clip(cfrc_ext, -1, 1).
CONTACT_FORCE_CLIP = 1.0
SPATIAL_FORCE_SIZE = 6
ROTATION_SIZE = 9
POSITION_SIZE = 3
GOAL_SIZE = 2
HEIGHT_INDEX = 2  # qpos[2]: the free joint's z, the torso's height

# maze_env.py's MazeEnv defaults, which AntMazeEnv() keeps (its class attributes MAZE_HEIGHT = 2
# and MAZE_SIZE_SCALING = 3.0 are overwritten by the constructor): a wall block is
# maze_height * scale tall, standing on the floor.
MAZE_HEIGHT = 0.5
WALL_RGBA = "0.4 0.4 0.4 0.5"

# maze_evaluate.py's tile_space with sampling_res 0 (ant_gan_algo.py): one coverage goal per unit
# square of the goal box, at its centre.
FREE_COVERAGE_SPACING = 1.0


@dataclass(frozen=True)
class AntTask:
    """The goal-reaching task Goal GAN sets on an ant world.

    goal_low, goal_high: the (2,) corners of the goal box (``goal_center -/+ goal_range``).
    eps: ``terminal_eps``: the goal is reached when the L2 distance is strictly below it.
    horizon: ``horizon``, the training episodes' ``max_path_length``.
    maze: the ``zone.envs.goals.maps`` layout the ant walks in (None: the open floor).
    only_feasible: a goal outside the maze's free space can never be reached.
    append_com: the observation carries the centre of mass's (x, y) before the goal
        (``append_transformed_obs``).
    eval_horizon: the coverage evaluation's episode length (``max_path_length = 400``, hard-coded
        in ``maze_evaluate.py``'s ``test_policy_parallel``).
    eval_episodes: rollouts per coverage goal (``n_traj``).
    physics_options: MuJoCo ``<option>`` attributes set over the model's, as (name, value)
        pairs. The reference's friction cone, MuJoCo's default "pyramidal", is anisotropic and MJX
        orients the pyramids of floor contacts differently from native MuJoCo, so the backends'
        trajectories part once a foot slides: (("cone", "elliptic"),) makes them agree.
    """

    goal_low: tuple[float, float]
    goal_high: tuple[float, float]
    eps: float
    horizon: int
    maze: str | None = None
    only_feasible: bool = False
    append_com: bool = False
    eval_horizon: int = 400
    eval_episodes: int = 3
    physics_options: tuple[tuple[str, str], ...] = ()

    def coverage_goals(self) -> np.ndarray:
        """(G, 2) float32: the coverage evaluation's goals (free Ant: the centres of the unit
        squares of the goal box, a 10 x 10 grid over [-4.5, 4.5]^2; maze: 4 x 4 per free cell)."""
        if self.maze is not None:
            return maps.get(self.maze).coverage_goals()
        axes = [np.arange(low + FREE_COVERAGE_SPACING / 2, high, FREE_COVERAGE_SPACING)
                for low, high in zip(self.goal_low, self.goal_high)]
        x, y = np.meshgrid(*axes, indexing="ij")
        return np.stack([x.ravel(), y.ravel()], axis=-1).astype(np.float32)


ANT_TASKS = {
    # ant_gan.py: goal_range 5 around (0, 0), terminal_eps 0.5, horizon 500.
    "ant": AntTask(goal_low=(-5.0, -5.0), goal_high=(5.0, 5.0), eps=0.5, horizon=500,
                   append_com=True),
    # maze_ant_gan.py: maze_id 0, goal_range 5 around (2, 2), terminal_eps 1, horizon 500,
    # only_feasible True.
    "ant-maze": AntTask(goal_low=(-3.0, -3.0), goal_high=(7.0, 7.0), eps=1.0, horizon=500,
                        maze="u-maze", only_feasible=True),
}


def get_task(task: str | AntTask) -> AntTask:
    """The task called ``task`` in ``ANT_TASKS`` (or ``task`` itself)."""
    if isinstance(task, AntTask):
        return task
    if task not in ANT_TASKS:
        raise ValueError(f"unknown ant task {task!r}; known: {sorted(ANT_TASKS)}")
    return ANT_TASKS[task]


def model_xml(task: AntTask) -> str:
    """The MJCF of the task's world: ``assets/ant.xml``, plus the maze's walls as box geoms of the
    world body (so they take the model's default geom settings, as the reference's do)."""
    root = ElementTree.fromstring(resources.files(__package__).joinpath("assets", ANT_XML)
                                  .read_text())
    option = root.find("option")
    for name, value in task.physics_options:
        option.set(name, value)
    if task.maze is not None:
        layout = maps.get(task.maze)
        half_height = MAZE_HEIGHT * layout.scale / 2
        worldbody = root.find("worldbody")
        for index, (x_min, x_max, y_min, y_max) in enumerate(layout.wall_boxes().tolist()):
            ElementTree.SubElement(
                worldbody, "geom", name=f"wall_{index}", type="box",
                pos=f"{(x_min + x_max) / 2} {(y_min + y_max) / 2} {half_height}",
                size=f"{(x_max - x_min) / 2} {(y_max - y_min) / 2} {half_height}",
                contype="1", conaffinity="1", rgba=WALL_RGBA)
    return ElementTree.tostring(root, encoding="unicode")


def build_model(task: str | AntTask) -> mujoco.MjModel:
    """The compiled MuJoCo model of the task's world (both backends are built from it)."""
    return mujoco.MjModel.from_xml_string(model_xml(get_task(task)))


def observation_size(model: mujoco.MjModel, task: AntTask) -> int:
    """qpos + qvel + contact forces + torso rotation + centre of mass (+ its x, y) + goal."""
    physics = model.nq + model.nv + SPATIAL_FORCE_SIZE * model.nbody + ROTATION_SIZE + POSITION_SIZE
    return physics + (GOAL_SIZE if task.append_com else 0) + GOAL_SIZE


def scale_action(action, ctrl_low, ctrl_high):
    """rllab's NormalizedEnv: [-1, 1] onto [ctrl_low, ctrl_high] affinely, then clipped."""
    return jnp.clip(ctrl_low + (action + 1.0) * 0.5 * (ctrl_high - ctrl_low), ctrl_low, ctrl_high)


@struct.dataclass
class AntState:
    """One ant episode: ``data`` the mjx.Data of the forward pass at the current state (qpos
    (15,), qvel (14,), the solver's warm start ...; change its state only through
    ``AntMJX.set_state``, which redoes that pass), goal (2,), time () int32."""

    data: object
    goal: jax.Array
    time: jax.Array


def episode_outcome(task: AntTask, qpos, qvel, com_xy, goal, time, goal_feasible):
    """How a step ended, for one environment: (solved, terminated, truncated), bool ().

    solved: the centre of mass's (x, y) strictly within ``eps`` of the goal, and the goal
    feasible (``goal_feasible``, bool ()); terminated: solved, or the state non-finite or the
    torso's height outside [0.3, 1.0]; truncated: ``time`` reached the horizon and nothing else
    ended the episode.
    """
    solved = (jnp.linalg.norm(com_xy - goal) < task.eps) & goal_feasible
    height = qpos[HEIGHT_INDEX]
    healthy = (jnp.isfinite(qpos).all() & jnp.isfinite(qvel).all()
               & (height >= HEALTHY_Z_MIN) & (height <= HEALTHY_Z_MAX))
    terminated = solved | ~healthy
    return solved, terminated, ~terminated & (time >= task.horizon)


class AntWorld(TaskWorld):
    """What both ant backends share, from the task alone: the spaces, the goal box, the episode
    limit, the coverage grid, and the predicates Goal GAN's loop asks of a goal world.

    Worlds are compared and hashed by their class and task, so an equal world built again (the
    evaluation's, a resumed run's) reuses the programs compiled for the first.
    """

    def __init__(self, task: str | AntTask):
        self.task = get_task(task)
        self.model = build_model(self.task)
        self._torso = self.model.body(TORSO).id
        self.observation_space = Box((observation_size(self.model, self.task),))
        self.action_space = Box((self.model.nu,), -1.0, 1.0)
        self.layout = maps.get(self.task.maze) if self.task.maze is not None else None
        # The centre of mass's (x, y) in the observation: after qpos, qvel, the contact forces
        # and the torso's rotation (see the module's docstring).
        self._com_index = (self.model.nq + self.model.nv + SPATIAL_FORCE_SIZE * self.model.nbody
                           + ROTATION_SIZE)

    @property
    def eps(self) -> float:
        return self.task.eps

    def coverage_goals(self) -> np.ndarray:
        """(G, 2) float32: the coverage evaluation's grid (``AntTask.coverage_goals``)."""
        return self.task.coverage_goals()

    def task_metrics(self, goals: jax.Array) -> dict:
        """Mean distance of goals (K, 2) from the start and the share in reachable space."""
        return goal_metrics(self.task, goals)

    def achieved(self, obs: jax.Array) -> jax.Array:
        """The goal coordinates observations (..., obs_dim) have reached: the ant's centre of
        mass's (x, y) (..., 2)."""
        return obs[..., self._com_index:self._com_index + GOAL_SIZE]

    def position(self, state) -> np.ndarray:
        """The (x, y) a picture of the episode draws (2,): the torso's."""
        return np.asarray(self.qpos_qvel(state)[0][..., :GOAL_SIZE])

    def feasible(self, goals: jax.Array) -> jax.Array:
        """Whether goals (..., 2) can be reached: in the maze's free space (everywhere on the
        open floor)."""
        goals = jnp.asarray(goals)
        if self.layout is None:
            return jnp.ones(goals.shape[:-1], bool)
        return self.layout.feasible(goals)

    def _goal_feasible(self, goal: jax.Array) -> jax.Array:
        """Whether reaching ``goal`` (2,) counts: a goal in a wall never does, where the task
        plays only feasible goals."""
        if not self.task.only_feasible:
            return jnp.ones((), bool)
        return self.layout.feasible(goal)

    def observation(self, physics: jax.Array, goal: jax.Array) -> jax.Array:
        """The observation (obs_dim,) float32 from its physics part (131,) and the goal (2,)."""
        parts = [physics]
        if self.task.append_com:
            parts.append(physics[self._com_index:self._com_index + GOAL_SIZE])
        parts.append(goal)
        return jnp.concatenate(parts).astype(jnp.float32)


class AntMJX(AntWorld):
    """An ant world of ``ANT_TASKS`` in MJX: pure functions, jit/vmap/scan-able (the GPU path;
    on a CPU MJX's contacts make it slow, about 600 steps/s).

    Args:
        task: a name in ``ANT_TASKS`` or an ``AntTask``.
    """

    def __init__(self, task: str | AntTask = "ant"):
        # MJX is an optional dependency: only this backend needs it.
        from mujoco import mjx

        super().__init__(task)
        self._mjx = mjx
        self._mx = mjx.put_model(self.model)
        self._data0 = mjx.make_data(self._mx)
        start = self.model.key(START_KEYFRAME)
        # The physics runs in JAX's default float (float32, or float64 under jax.enable_x64).
        self._dtype = self._data0.qpos.dtype
        self._start_qpos = jnp.asarray(start.qpos, self._dtype)
        self._start_mocap = jnp.asarray(start.mpos.reshape(-1, POSITION_SIZE), self._dtype)
        self._ctrl_low = jnp.asarray(self.model.actuator_ctrlrange[:, 0], self._dtype)
        self._ctrl_high = jnp.asarray(self.model.actuator_ctrlrange[:, 1], self._dtype)
        # Every episode starts from the same pose at rest, so its forward pass is done once,
        # here: resets and restarts cost no physics (the goal marker, all a goal changes, moves
        # nothing; its position in the data catches up at the first step's forward pass).
        self._start_data = jax.jit(self._physics)(self._data0.replace(qpos=self._start_qpos))

    def qpos_qvel(self, state: AntState) -> tuple[np.ndarray, np.ndarray]:
        """The qpos (..., 15) and qvel (..., 14) of (batched) states, on the host."""
        return np.asarray(state.data.qpos), np.asarray(state.data.qvel)

    def _physics(self, data):
        """Forward pass and contact forces at ``data``'s state."""
        data = self._mjx.forward(self._mx, data)
        return self._mjx.rne_postconstraint(self._mx, data)

    def _observe(self, data, goal: jax.Array) -> jax.Array:
        # cfrc_ext lives in the JAX implementation's own fields since MJX 3.3.
        contact = jnp.clip(data._impl.cfrc_ext, -CONTACT_FORCE_CLIP, CONTACT_FORCE_CLIP)
        physics = jnp.concatenate([data.qpos, data.qvel, contact.ravel(),
                                   data.xmat[self._torso].ravel(), data.subtree_com[self._torso]])
        return self.observation(physics, goal)

    def reset_to_level(self, key: jax.Array, goal: jax.Array) -> tuple[jax.Array, AntState]:
        """Starts an episode towards ``goal`` (2,) from the start pose, at rest. ``key`` is unused:
        the reference's start has no noise."""
        del key
        goal = jnp.asarray(goal, self._dtype)
        # The reference's goal marker shows the goal in renders; nothing collides with it.
        data = self._start_data.replace(mocap_pos=self._start_mocap.at[0, :GOAL_SIZE].set(goal))
        return self._observe(data, goal), AntState(data=data, goal=goal,
                                                   time=jnp.zeros((), jnp.int32))

    def restart(self, key: jax.Array, state: AntState) -> tuple[jax.Array, AntState]:
        """A new episode on the same goal."""
        return self.reset_to_level(key, state.goal)

    def set_state(self, state: AntState, qpos: jax.Array, qvel: jax.Array):
        """The same episode moved to ``qpos`` (15,), ``qvel`` (14,): (obs, state)."""
        data = self._physics(state.data.replace(qpos=jnp.asarray(qpos, self._dtype),
                                                qvel=jnp.asarray(qvel, self._dtype)))
        return self._observe(data, state.goal), state.replace(data=data)

    def step(self, key: jax.Array, state: AntState, action: jax.Array):
        """One control step (no auto-reset: call ``restart`` after ``done``).

        Returns:
            (obs (obs_dim,), state, reward () float32, done () bool, info) with ``info`` holding
            ``solved`` (the goal was reached) and ``truncated`` (the horizon cut the episode).
        """
        del key
        mjx = self._mjx
        ctrl = scale_action(jnp.asarray(action, self._dtype), self._ctrl_low, self._ctrl_high)
        data = state.data.replace(ctrl=ctrl)
        # The positions and velocities are those of the last forward pass: only the stages that
        # the new control changes are recomputed before integrating (MuJoCo's step would redo the
        # whole forward pass, to the same result).
        data = mjx.solve(self._mx, mjx.fwd_acceleration(self._mx,
                                                        mjx.fwd_actuation(self._mx, data)))
        data = self._physics(mjx.rungekutta4(self._mx, data))
        time = state.time + 1
        solved, terminated, truncated = episode_outcome(
            self.task, data.qpos, data.qvel, data.subtree_com[self._torso, :GOAL_SIZE],
            state.goal, time, self._goal_feasible(state.goal))
        state = AntState(data=data, goal=state.goal, time=time)
        info = {"solved": solved, "truncated": truncated}
        return (self._observe(data, state.goal), state, solved.astype(jnp.float32),
                terminated | truncated, info)


def goal_metrics(task: AntTask, goals) -> dict:
    """Mean distance of goals (K, 2) from the ant's start (the origin) and the share of them the
    ant can reach (in the maze's free space; all of them on the open floor)."""
    goals = jnp.asarray(goals, jnp.float32)
    feasible = (maps.get(task.maze).feasible(goals) if task.only_feasible
                else jnp.ones(goals.shape[:1], bool))
    return {"goal_distance": jnp.linalg.norm(goals, axis=-1).mean(),
            "goal_feasible": feasible.mean()}
