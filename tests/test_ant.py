"""The ant worlds (zone.envs.goals.ant, .native): the model against the reference's parameters
and hand-worked masses, the episode rules on hand-set states, the maze's walls, and the MJX
backend against native MuJoCo on the same actions."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from zone.envs.goals import maps
from zone.envs.goals.ant import ANT_TASKS, AntMJX, build_model, episode_outcome
from zone.envs.base import with_new_episodes
from zone.envs.goals.native import AntNative

QPOS, QVEL = slice(0, 15), slice(15, 29)
CONTACT = slice(29, 119)
COM = slice(128, 131)
# rllab-curriculum's ant_target.xml (init_qpos) and rllab's NormalizedEnv over ctrlrange +-150.
START_QPOS = np.array([0, 0, 0.55, 1, 0, 0, 0, 0, 1, 0, -1, 0, -1, 0, 1], float)
CTRL_LIMIT = 150.0
DENSITY = 5.0
LEG_RADIUS = 0.08


def capsule_mass(length, radius=LEG_RADIUS):
    return DENSITY * (math.pi * radius ** 2 * length + 4 / 3 * math.pi * radius ** 3)


def test_model_has_the_reference_parameters():
    model = build_model("ant")
    assert model.nu == 8
    np.testing.assert_array_equal(model.actuator_ctrlrange, [[-CTRL_LIMIT, CTRL_LIMIT]] * 8)
    np.testing.assert_array_equal(model.actuator_gear[:, 0], 1.0)
    assert [model.joint(model.actuator_trnid[i, 0]).name for i in range(8)] == [
        "hip_4", "ankle_4", "hip_1", "ankle_1", "hip_2", "ankle_2", "hip_3", "ankle_3"]
    assert model.opt.timestep == 0.02
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert model.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    np.testing.assert_array_equal(model.key("start").qpos, START_QPOS)
    # Inertia from the geoms at density 5: a sphere of radius 0.25 and, per leg, capsules of
    # radius 0.08 along (0.2, 0.2), (0.2, 0.2) and (0.4, 0.4).
    short, long = math.hypot(0.2, 0.2), math.hypot(0.4, 0.4)
    torso = DENSITY * 4 / 3 * math.pi * 0.25 ** 3
    ant = torso + 4 * (2 * capsule_mass(short) + capsule_mass(long))
    assert model.body_subtreemass[model.body("torso").id] == pytest.approx(ant, rel=1e-9)
    # The legs have 1 N m s damping and armature 1; the free joint neither.
    np.testing.assert_array_equal(model.dof_damping, [0] * 6 + [1] * 8)
    np.testing.assert_array_equal(model.dof_armature, [0] * 6 + [1] * 8)


def native_reset(world, goals):
    """vmapped reset: (obs (B, obs_dim), state)."""
    goals = jnp.asarray(goals, jnp.float32)
    return jax.vmap(world.reset_to_level)(jax.random.split(jax.random.key(0), len(goals)), goals)


def native_step(world, state, actions):
    """vmapped step of a batch: (obs, state, reward, done, solved, truncated)."""
    keys = jax.random.split(jax.random.key(0), len(actions))
    obs, state, reward, done, info = jax.vmap(world.step)(keys, state,
                                                          jnp.asarray(actions, jnp.float32))
    return obs, state, reward, done, info["solved"], info["truncated"]


def native_set_state(world, state, qpos, qvel):
    return jax.vmap(world.set_state)(state, jnp.asarray(qpos), jnp.asarray(qvel))


def test_observation_layout_matches_the_reference():
    # ant_target_env.AntEnv.get_current_obs: qpos[:-2] (15: the free joint 7, 8 hinges; the
    # goal marker's 2 slide joints dropped), qvel[:-2] (14), clip(cfrc_ext) of 15 bodies (world,
    # torso, 4 x 3 leg bodies, the marker) x 6 = 90, torso xmat 9, torso com_subtree 3: 131.
    # GoalExplorationEnv appends obs[-3:-1] (append_transformed_obs, the free Ant only) and the
    # goal: 131 + 2 + 2 = 135 (ant_gan_algo.py); 131 + 2 = 133 (maze_ant_gan_algo.py).
    env, maze = AntNative("ant", nthread=1), AntNative("ant-maze", nthread=1)
    assert env.observation_space.shape == (135,)
    assert maze.observation_space.shape == (133,)
    assert env.action_space.low == -1.0 and env.action_space.high == 1.0
    goals = np.array([[1.5, -2.0], [0.0, 3.0]])
    obs, _ = native_reset(env, goals)
    data = mujoco.MjData(env.model)
    data.qpos[:] = START_QPOS
    mujoco.mj_forward(env.model, data)
    mujoco.mj_rnePostConstraint(env.model, data)
    torso = env.model.body("torso").id
    expected = np.concatenate([data.qpos, data.qvel, np.clip(data.cfrc_ext, -1, 1).ravel(),
                               data.xmat[torso], data.subtree_com[torso],
                               data.subtree_com[torso, :2], goals[0]])
    np.testing.assert_allclose(obs[0], expected, rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(obs[1, -2:], goals[1])
    np.testing.assert_array_equal(env.achieved(obs), np.tile(data.subtree_com[torso, :2], (2, 1))
                                  .astype(np.float32))
    assert native_reset(maze, goals[:1])[0][0, -2:].tolist() == goals[0].tolist()


# Actions whose controls are exact in float32 (multiples of 75 within +-150, and beyond the
# range, clipped), so that the world's float32 scaling gives MuJoCo the reference's controls.
EXACT_ACTIONS = np.array([-1.5, -1.0, -0.5, 0.0, 0.5, 1.0, 1.5])


def native_rollout(world, goals, actions):
    """A scan of vmapped steps from a reset: the per-step (obs, state) after each step."""
    @jax.jit
    def run(goals, actions):
        _, state = native_reset(world, goals)

        def step(state, step_actions):
            obs, state, *_ = native_step(world, state, step_actions)
            return state, (obs, state)

        return jax.lax.scan(step, state, actions)[1]

    return run(jnp.asarray(goals, jnp.float32), jnp.asarray(actions, jnp.float32))


def test_native_step_is_mujoco_step_then_forward():
    # Bit for bit: the world's float64 state after each step is MuJoCo's mj_step from the same
    # state and control, the observation its forward pass (float32).
    env = AntNative("ant", nthread=2)
    actions = np.random.default_rng(0).choice(EXACT_ACTIONS, (20, 3, 8))
    obs, states = native_rollout(env, np.zeros((3, 2)), actions)
    qpos, qvel = env.qpos_qvel(states)
    torso = env.model.body("torso").id
    for i in range(3):
        data = mujoco.MjData(env.model)
        data.qpos[:] = START_QPOS
        for t in range(20):
            data.ctrl[:] = np.clip(CTRL_LIMIT * actions[t, i], -CTRL_LIMIT, CTRL_LIMIT)
            mujoco.mj_step(env.model, data)
            np.testing.assert_array_equal(qpos[t, i], data.qpos)
            np.testing.assert_array_equal(qvel[t, i], data.qvel)
            mujoco.mj_forward(env.model, data)
            np.testing.assert_array_equal(obs[t, i, COM], data.subtree_com[torso]
                                          .astype(np.float32))


def test_native_steps_do_not_depend_on_the_pool():
    # The pool's MjData hold whatever their last batch left: a batch stepped after a different
    # one (other goals, more environments, its rows in another order) gives the same bits.
    env = AntNative("ant", nthread=2)
    rng = np.random.default_rng(3)
    actions = rng.uniform(-1, 1, (15, 3, 8))
    goals = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    first = native_rollout(env, goals, actions)
    native_rollout(env, rng.uniform(-3, 3, (5, 2)), rng.uniform(-1, 1, (15, 5, 8)))
    again = native_rollout(env, goals, actions)
    order = np.array([2, 0, 1])
    permuted = native_rollout(env, goals[order], actions[:, order])
    for a, b, c in zip(jax.tree_util.tree_leaves(first), jax.tree_util.tree_leaves(again),
                       jax.tree_util.tree_leaves(permuted)):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(np.asarray(a)[:, order], c)


def test_termination_success_and_truncation_native():
    task = dataclasses.replace(ANT_TASKS["ant"], horizon=3)
    env = AntNative(task, nthread=1)
    goals = np.array([[3.0, 0.0], [3.0, 0.0], [0.0, 3.0], [0.0, -3.0], [-3.0, 0.0]])
    _, state = native_reset(env, goals)
    qpos, qvel = np.tile(START_QPOS, (5, 1)), np.zeros((5, 14))
    qpos[0, :2] = [2.6, 0.0]   # 0.4 from its goal: within eps 0.5
    qpos[1, :2] = [2.4, 0.0]   # 0.6 from its goal
    qpos[2, 2] = 1.5           # torso above 1.0
    qvel[3, 0] = np.nan        # non-finite
    _, state = native_set_state(env, state, qpos, qvel)
    _, state, reward, done, solved, truncated = native_step(env, state, np.zeros((5, 8)))
    assert solved.tolist() == [True, False, False, False, False]
    assert reward.tolist() == [1.0, 0.0, 0.0, 0.0, 0.0]
    assert done.tolist() == [True, False, True, True, False]
    assert not truncated.any()
    for _ in range(2):
        _, state, reward, done, solved, truncated = native_step(env, state, np.zeros((5, 8)))
    # The horizon of 3 cuts the episodes that nothing else ended, with reward 0.
    assert truncated.tolist() == [False, True, False, False, True]
    assert done[np.array([1, 4])].all() and reward[np.array([1, 4])].tolist() == [0.0, 0.0]


def test_replay_restarts_ended_episodes_on_their_goal():
    task = dataclasses.replace(ANT_TASKS["ant"], horizon=2)
    env = AntNative(task, nthread=1)
    goals = jnp.array([[4.0, 0.0], [0.0, 4.0]])
    first, state = native_reset(env, goals)
    step = jax.vmap(with_new_episodes(env))
    keys = jax.random.split(jax.random.key(0), 2)
    _, state, *_ = step(keys, state, jnp.full((2, 8), 0.5))
    obs, state, _, done, info = step(keys, state, jnp.full((2, 8), 0.5))
    assert done.all() and info["truncated"].all()
    np.testing.assert_array_equal(obs, first)
    assert state.time.tolist() == [0, 0]
    np.testing.assert_array_equal(state.goal, goals)


def test_episode_rule_boundaries():
    # The rules MJX traces, on hand-set values: reached is strictly within eps, healthy height
    # inclusive of 0.3 and 1.0, truncation only when nothing else ended the episode.
    task = ANT_TASKS["ant"]
    qvel, goal = jnp.zeros(14), jnp.zeros(2)

    def outcome(height, com_xy, time=1, feasible=True):
        qpos = jnp.asarray(START_QPOS).at[2].set(height)
        return [bool(x) for x in episode_outcome(task, qpos, qvel, jnp.asarray(com_xy), goal,
                                                 time, jnp.asarray(feasible))]

    assert outcome(0.55, [0.5, 0.0]) == [False, False, False]
    assert outcome(0.55, [0.3, 0.39]) == [True, True, False]
    assert outcome(0.55, [0.3, 0.39], feasible=False) == [False, False, False]
    assert outcome(0.3, [2.0, 0.0]) == [False, False, False]
    assert outcome(1.0, [2.0, 0.0]) == [False, False, False]
    assert outcome(0.2999, [2.0, 0.0]) == [False, True, False]
    assert outcome(1.0001, [2.0, 0.0]) == [False, True, False]
    assert outcome(0.55, [2.0, 0.0], time=500) == [False, False, True]
    assert outcome(0.55, [0.0, 0.1], time=500) == [True, True, False]
    assert outcome(0.1, [2.0, 0.0], time=500) == [False, True, False]


def test_maze_goal_must_be_feasible():
    env = AntNative("ant-maze", nthread=1)
    layout = maps.get("u-maze")
    # The ant 0.1 above the start, both goals within eps 1 of it: one in the wall block above
    # the start cell, one in free space.
    goals = np.array([[0.0, 1.05], [0.5, 0.5]])
    assert not bool(layout.feasible(jnp.asarray(goals[0])))
    assert bool(layout.feasible(jnp.asarray(goals[1])))
    _, state = native_reset(env, goals)
    qpos = np.tile(START_QPOS, (2, 1))
    qpos[:, 1] = 0.1
    _, state = native_set_state(env, state, qpos, np.zeros((2, 14)))
    _, _, reward, done, solved, _ = native_step(env, state, np.zeros((2, 8)))
    assert solved.tolist() == [False, True] and done.tolist() == [False, True]


def test_maze_ant_cannot_walk_through_a_wall():
    # Pushed at 6 m/s from the start cell towards the wall block above it, the ant stops short
    # of the wall's face; on the open floor the same push carries it well past.
    wall_face = min(y_min for x_min, x_max, y_min, y_max in maps.get("u-maze").wall_boxes()
                    if x_min <= 0.0 <= x_max and y_min > 0.0)
    assert wall_face == 1.0
    reach = {}
    for task in ("ant-maze", "ant"):
        env = AntNative(task, nthread=1)
        _, state = native_reset(env, np.array([[0.0, 4.0]]))
        qvel = np.zeros((1, 14))
        qvel[0, 1] = 6.0
        _, state = native_set_state(env, state, START_QPOS[None], qvel)
        com_y = []
        for _ in range(60):
            obs, state, *_ = native_step(env, state, np.zeros((1, 8)))
            com_y.append(float(obs[0, COM][1]))
        reach[task] = max(com_y)
    assert reach["ant-maze"] < wall_face
    assert reach["ant"] > wall_face + 1.0


def test_task_settings_and_coverage_goals():
    free, maze = ANT_TASKS["ant"], ANT_TASKS["ant-maze"]
    assert (free.goal_low, free.goal_high, free.eps, free.horizon) == ((-5, -5), (5, 5), 0.5, 500)
    assert (maze.goal_low, maze.goal_high, maze.eps, maze.horizon) == ((-3, -3), (7, 7), 1.0, 500)
    grid = free.coverage_goals()
    assert grid.shape == (100, 2)
    np.testing.assert_allclose(np.unique(grid[:, 0]), np.arange(-4.5, 5.0, 1.0))
    assert maze.coverage_goals().shape == (7 * 16, 2)
    metrics = AntNative("ant-maze", nthread=1).task_metrics(
        np.array([[2.4, 3.2], [0.0, 2.0]]))
    assert float(metrics["goal_distance"]) == pytest.approx(3.0)
    assert float(metrics["goal_feasible"]) == 0.5


def test_mjx_matches_native_step_by_step():
    # A native rollout of 4 environments x 30 steps of random actions over the whole range
    # (one from a hand-set state, one solved at once, all cut by a horizon of 20), and MJX's
    # reset and its step from each of the rollout's states with the same action.
    # Free-running trajectories of the two part after a few steps, for three reasons: MJX's RK4
    # integrates the free joint's quaternion differently from MuJoCo's (about 1e-6 in
    # orientation per step at 2 rad/s; with Euler they agree to 1e-15); a contact near the
    # detection margin (0.02) then exists in one and not the other, a jump of about 0.3 m/s in
    # a joint velocity (measured: at step 8 of this rollout, even with MJX in float64); and the
    # reference's pyramidal friction cone is oriented differently for floor contacts by the two
    # (MJX takes a fixed tangent frame, MuJoCo one along the capsule), which parts them as soon
    # as a foot slides. The elliptic cone has no orientation, so the test uses it.
    # What is left per step: MJX's float32 against MuJoCo's float64, the RK4 difference and the
    # constraint solver's tolerance. Largest errors measured: 1e-4 in qpos, 7e-4 in qvel, 6e-3
    # in the clipped contact forces, 2e-4 in the rest; the tolerances are 5-10x those. A contact
    # force also jumps from 0 where a contact crosses the margin in one backend only (one
    # (step, environment) of the 120 here): at most 2 may differ there.
    num_envs, num_steps = 4, 30
    task = dataclasses.replace(ANT_TASKS["ant"], physics_options=(("cone", "elliptic"),),
                               horizon=20)
    goals = np.array([[0.3, 0.0], [0.0, 2.0], [-2.0, 0.0], [0.0, -2.0]])
    actions = np.random.default_rng(1).uniform(-1, 1, (num_steps, num_envs, 8))
    env = AntNative(task, nthread=1)
    first, state = native_reset(env, goals)
    qpos, qvel = np.tile(START_QPOS, (num_envs, 1)), np.zeros((num_envs, 14))
    qvel[1, :3] = [0.5, -0.5, 0.5]
    before, state = native_set_state(env, state, qpos, qvel)
    states, outputs = [], []
    for t in range(num_steps):
        states.append(np.asarray(before))
        obs, state, *flags = native_step(env, state, actions[t])
        outputs.append([np.asarray(x) for x in (obs, *flags)])
        before = obs
    native_obs, reward, done, solved, truncated = (np.stack(x) for x in zip(*outputs))
    assert solved[0, 0] and truncated[-1].any() and not truncated[:19].any()

    world = AntMJX(task)

    @jax.jit
    def one_step(goal, qpos, qvel, time, action):
        key = jax.random.key(0)
        reset_obs, state = world.reset_to_level(key, goal)
        _, state = world.set_state(state, qpos, qvel)
        obs, state, reward, done, info = world.step(key, state.replace(time=time), action)
        restart_obs, restarted = world.restart(key, state)
        return (reset_obs, restart_obs, restarted.time, obs, reward, done, info["solved"],
                info["truncated"])

    times = np.repeat(np.arange(num_steps), num_envs)
    flat = lambda x: np.reshape(x, (num_steps * num_envs,) + np.shape(x)[2:])
    states = flat(states)
    result = jax.device_get(jax.vmap(one_step)(
        np.tile(goals, (num_steps, 1)), states[:, QPOS], states[:, QVEL], times, flat(actions)))
    mjx_first, mjx_obs = result[0][:num_envs], result[3]
    np.testing.assert_allclose(mjx_first, first, atol=1e-5)
    # A restart after any step is the episode's start on the same goal.
    np.testing.assert_array_equal(result[1], result[0])
    assert not result[2].any()
    native_obs = flat(native_obs)
    np.testing.assert_allclose(mjx_obs[:, QPOS], native_obs[:, QPOS], atol=5e-4)
    np.testing.assert_allclose(mjx_obs[:, QVEL], native_obs[:, QVEL], atol=5e-3)
    np.testing.assert_allclose(mjx_obs[:, 119:], native_obs[:, 119:], atol=1e-3)
    contact_error = np.abs(mjx_obs[:, CONTACT] - native_obs[:, CONTACT]).max(axis=1)
    assert (contact_error > 5e-2).sum() <= 2
    assert np.median(contact_error) < 1e-3
    for mjx_flag, native_flag in zip(result[4:], (reward, done, solved, truncated)):
        np.testing.assert_array_equal(mjx_flag, flat(native_flag))


@pytest.mark.slow
def test_mjx_maze_ant_cannot_walk_through_a_wall():
    # The native wall test's push, in MJX (its box-capsule and box-sphere collisions).
    wall_face = 1.0
    world = AntMJX("ant-maze")
    qvel = jnp.zeros(14).at[1].set(6.0)

    @jax.jit
    def com_y_path():
        _, state = world.reset_to_level(jax.random.key(0), jnp.array([0.0, 4.0]))
        _, state = world.set_state(state, jnp.asarray(START_QPOS), qvel)

        def step(state, _):
            obs, state, *_ = world.step(jax.random.key(0), state, jnp.zeros(8))
            return state, obs[COM][1]

        return jax.lax.scan(step, state, None, length=60)[1]

    path = np.asarray(com_y_path())
    assert path.max() < wall_face
    assert path[0] > 0.05  # the push moved it towards the wall
