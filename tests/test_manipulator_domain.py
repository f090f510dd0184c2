"""CuSP's reach and toss domains (zone.envs.domains.manipulator): the trajectory bit for bit against
dm_control's own manipulator started as the reference starts it (the ball in the grasp, the target
at the goal), the observation against dm_control's ``get_observation`` (touch included), the
success rule, the horizon, the test-goal samplers, toss's goal replacement, jit and vmap."""

import dataclasses
import warnings

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from zone.envs.domains import manipulator as mp
from zone.envs.domains.manipulator import REACH, TOSS, ManipulatorDomain

# dm_control's renderer probes for a display on import; the physics needs none.
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from dm_control import suite

NUM_ENVS, NUM_STEPS = 3, 30
# Controls exact in float32, some beyond the range (clipped by the world and by MuJoCo alike).
EXACT_ACTIONS = np.array([-1.5, -1.0, -0.5, -0.25, 0.0, 0.25, 0.5, 1.0, 1.5])
# The observation's parts computed in float32 from the float32 readout (sin, cos of the arm's
# joints; log1p of the touch sensors): a few float32 roundings off dm_control's float64 ones.
ARM_POS, TOUCH = slice(0, 16), slice(24, 29)
COMPUTED_RTOL, COMPUTED_ATOL = 4e-7, 2e-7
# Binomial bounds: 5 standard deviations.
SIGMAS = 5


@pytest.fixture(scope="module")
def reach():
    return ManipulatorDomain(REACH, nthread=2)


def rollout(world, goals, actions, seed=0):
    """jit(scan(vmap(step))) from a reset: (start obs, per-step (obs, state, reward, done,
    solved))."""
    @jax.jit
    def run(goals, actions):
        keys = jax.random.split(jax.random.key(seed), len(goals))
        start, state = jax.vmap(world.reset_to_level)(keys, goals)

        def body(state, step_actions):
            obs, state, reward, done, info = jax.vmap(world.step)(keys, state, step_actions)
            return state, (obs, state, reward, done, info["solved"])

        return start, jax.lax.scan(body, state, actions)[1]

    return run(jnp.asarray(goals, jnp.float32), jnp.asarray(actions, jnp.float32))


def reference_start(goal, seed=0):
    """dm_control's bring_ball as dmc2gym loads it, reset, then moved as the reference's wrapper
    moves it (``set_init_qpos_qvel`` with the ball in hand, ``sim_update_qpos_qvel``)."""
    env = suite.load("manipulator", "bring_ball", task_kwargs={"random": seed})
    env.reset()
    physics = env.physics
    physics.data.qpos[:] = 0
    physics.forward()
    x, z = physics.named.data.site_xpos["grasp", ["x", "z"]]
    xx, zx = physics.named.data.site_xmat["grasp", ["xx", "zx"]]
    angle = np.pi - np.arctan2(zx, xx)
    physics.named.model.body_pos["target_ball", ["x", "z"]] = goal
    physics.named.model.body_quat["target_ball", ["qw", "qy"]] = [0, 0]
    physics.data.qpos[:] = 0
    physics.named.data.qpos[["ball_x", "ball_z", "ball_y"]] = x, z, angle
    physics.data.qvel[:] = 0
    physics.forward()
    return env, physics


def reference_observation(env, physics, goal):
    """``full_state_with_goal``: dm_control's observation values flattened, then the goal."""
    values = env.task.get_observation(physics).values()
    return np.concatenate([np.ravel(v) for v in values] + [goal])


def fresh_touch(physics):
    """The touch a forward pass at the physics' current state computes (on a copy)."""
    model = physics.model.ptr
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = physics.data.qpos, physics.data.qvel
    data.qacc_warmstart[:], data.ctrl[:] = physics.data.qacc_warmstart, physics.data.ctrl
    mujoco.mj_forward(model, data)
    return np.log1p(data.sensordata)


def assert_observation(obs, expected):
    expected = expected.astype(np.float32)
    exact = np.ones(expected.shape, bool)
    exact[ARM_POS] = exact[TOUCH] = False
    np.testing.assert_array_equal(obs[exact], expected[exact])
    np.testing.assert_allclose(obs[~exact], expected[~exact], rtol=COMPUTED_RTOL,
                               atol=COMPUTED_ATOL)


def test_trajectory_and_observation_match_dm_control(reach):
    # dm_control's target sits at each goal, the world's model keeps it where the XML has it:
    # equal bits say the target has no physical effect.
    goals = np.array([[0.1, 0.5], [-0.2, 0.3], [0.25, 0.15]], np.float32)
    actions = np.random.default_rng(0).choice(EXACT_ACTIONS, (NUM_STEPS, NUM_ENVS, 5))
    start, (obs, states, reward, done, solved) = rollout(reach, goals, actions)
    qpos, qvel = reach.qpos_qvel(states)
    touched, stale = 0, 0.0
    for i in range(NUM_ENVS):
        env, physics = reference_start(goals[i], seed=i)
        assert_observation(np.asarray(start[i]), reference_observation(env, physics, goals[i]))
        for t in range(NUM_STEPS):
            env.step(np.clip(actions[t, i], -1, 1))
            np.testing.assert_array_equal(qpos[t, i], physics.data.qpos)
            np.testing.assert_array_equal(qvel[t, i], physics.data.qvel)
            expected = reference_observation(env, physics, goals[i])
            assert_observation(np.asarray(obs[t, i]), expected)
            touched += expected[TOUCH].any()
            stale = max(stale, np.abs(fresh_touch(physics) - expected[TOUCH]).max())
    # The comparison is of a moving arm that touches the ball, and the touch observed (the last
    # physics step's) is not the one a forward pass at the new state gives.
    assert np.abs(qvel).max() > 0.5 and touched > 5 and stale > 0.1
    ball = np.stack([qpos[..., 8], qpos[..., 9]], axis=-1)
    np.testing.assert_allclose(reach.achieved(obs), ball, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(reward, -np.linalg.norm(ball - goals, axis=-1), rtol=1e-5)
    assert (done == solved).all()


def test_start_has_the_ball_in_the_grasp(reach):
    goal = np.array([0.2, 0.4], np.float32)
    _, physics = reference_start(goal)
    np.testing.assert_array_equal(reach.start_qpos, physics.data.qpos)
    # The arm straight up: the grasp site 0.4 + 0.18 + 0.15 + 0.12 + 0.065 above the floor, the
    # hand's x axis the world's, so the angle is pi.
    np.testing.assert_allclose(reach.start_qpos[8:], [*mp.BALL_START, np.pi], atol=1e-12)
    assert not reach.start_qpos[:8].any()
    parts = reach.host.unpack(np.asarray(reach.reset_to_level(None, goal)[1].physics))
    assert not parts["qvel"].any() and not parts["qacc_warmstart"].any()
    obs, state = reach.reset_to_level(jax.random.key(0), jnp.asarray(goal))
    np.testing.assert_allclose(reach.achieved(obs), mp.BALL_START, rtol=1e-7)
    # target_pos: the goal and the zeroed quaternion, normalised to the identity.
    np.testing.assert_array_equal(obs[-6:], [*goal, 1, 0, *goal])
    np.testing.assert_array_equal(state.goal, goal)


def test_success_rule_reward_and_horizon(reach):
    world = ManipulatorDomain(dataclasses.replace(REACH, horizon=2), nthread=1)
    goal = np.array([0.1, 0.4], np.float32)
    # Ball offsets from the goal: success below 0.1, strictly.
    offsets = np.array([[0.0, 0.0999], [0.0, 0.1001], [0.06, -0.079], [-0.06, 0.081],
                        [0.05, 0.0], [0.3, 0.0]])
    n = len(offsets)
    qpos = np.tile(reach.start_qpos, (n, 1))
    qpos[:, 8:10] = goal + offsets
    keys = jax.random.split(jax.random.key(0), n)
    _, state = jax.vmap(world.reset_to_level)(keys, jnp.tile(jnp.asarray(goal), (n, 1)))
    obs, state = jax.vmap(world.set_state)(state, jnp.asarray(qpos), jnp.zeros((n, 11)))
    np.testing.assert_allclose(world.achieved(obs), qpos[:, 8:10], rtol=1e-6)
    solved, reward = jax.vmap(world.outcome)(world.achieved(obs), state.goal)
    assert solved.tolist() == [True, False, True, False, True, False]
    # Strictly: a distance of exactly 0.1 (in float32) is no success.
    assert not world.outcome(jnp.float32([0.0, 0.1]), jnp.zeros(2, jnp.float32))[0]
    np.testing.assert_allclose(reward, -np.linalg.norm(offsets, axis=1), rtol=1e-4)
    # Stepping: the ball 0.05 away is solved at once; the one 0.3 away runs to the horizon.
    step = jax.jit(jax.vmap(world.step))
    _, state, reward, done, info = step(keys, state, jnp.zeros((n, 5)))
    assert reward.dtype == jnp.float32 and done.dtype == jnp.bool_
    assert info["solved"][4] and done[4] and not done[5] and not info["truncated"].any()
    _, state, _, done, info = step(keys, state, jnp.zeros((n, 5)))
    assert state.time.tolist() == [2] * n and done.all()
    assert (done == (info["solved"] | info["truncated"])).all()
    assert info["truncated"][5] and not info["truncated"][4]


def band_of(goals, task):
    """Each goal's random_OOD band (LEFT, RIGHT, TOP) or -1 when in none (closed bands)."""
    low, high = mp.ood_bands(task)
    inside = np.all((goals[:, None] >= low) & (goals[:, None] <= high), axis=-1)
    assert (inside.sum(axis=1) <= 1).all()
    return np.where(inside.any(axis=1), inside.argmax(axis=1), -1)


@pytest.mark.parametrize("task", [REACH, TOSS], ids=["reach", "toss"])
def test_random_ood_goals_lie_in_the_bands(task):
    n = 20000
    goals = np.asarray(mp.random_ood(task)(jax.random.key(3), n))
    assert goals.shape == (n, 2) and goals.dtype == np.float32
    band = band_of(goals, task)
    assert (band >= 0).all()
    box_low, box_high = np.array(task.goal_low), np.array(task.goal_high)
    assert not np.all((goals > box_low) & (goals < box_high), axis=1).any()
    for which, p in ((mp.LEFT, 0.33), (mp.RIGHT, 0.34), (mp.TOP, 0.33)):
        share = (band == which).mean()
        assert abs(share - p) < SIGMAS * np.sqrt(p * (1 - p) / n), (which, share)
    # Each band is filled: its goals span it.
    low, high = mp.ood_bands(task)
    for which in (mp.LEFT, mp.RIGHT, mp.TOP):
        inside = goals[band == which]
        span = high[which] - low[which]
        np.testing.assert_allclose(inside.min(0), low[which], atol=0.02 * span.max())
        np.testing.assert_allclose(inside.max(0), high[which], atol=0.02 * span.max())


def test_test_cases_and_bands(reach):
    toss = mp.make("toss", nthread=1)
    np.testing.assert_allclose(mp.ood_bands(TOSS)[0], [[-0.6, 0.5], [0.5, 0.5], [-0.5, 1.3]])
    np.testing.assert_allclose(mp.ood_bands(TOSS)[1], [[-0.5, 1.3], [0.6, 1.3], [0.5, 1.4]])
    np.testing.assert_allclose(mp.ood_bands(REACH)[0], [[-0.4, 0.1], [0.25, 0.1], [-0.25, 0.6]])
    np.testing.assert_allclose(mp.ood_bands(REACH)[1], [[-0.25, 0.6], [0.4, 0.6], [0.25, 0.8]])
    for world, names in ((reach, ["random_OOD", "random"]),
                         (toss, ["random_OOD", "top_right_OOD", "top_mid_OOD", "top_left_OOD",
                                 "random"])):
        task, test_cases = world.task, world.test_cases()
        assert [case.name for case in test_cases] == names
        assert [case.out_of_domain for case in test_cases] == [True] * (len(names) - 1) + [False]
        inside = np.asarray(test_cases[-1].sample(jax.random.key(0), 500))
        assert (inside >= task.goal_low).all() and (inside <= task.goal_high).all()
    fixed = toss.test_cases()[1:4]
    expected = np.array([[0.6, 1.4], [0.0, 1.4], [-0.6, 1.4]], np.float32)
    for case, goal in zip(fixed, expected):
        np.testing.assert_array_equal(case.sample(jax.random.key(1), 4), np.tile(goal, (4, 1)))
    assert TOSS.fixed_test_goals == ((0.6, 1.4), (0.0, 1.4), (-0.6, 1.4))
    assert REACH.fixed_test_goals == ()


def test_toss_replaces_a_tenth_of_the_goals():
    toss = ManipulatorDomain(TOSS, nthread=1)
    reach = ManipulatorDomain(REACH, nthread=1)
    n = 10000
    keys = jax.random.split(jax.random.key(5), n)
    goal = jnp.tile(jnp.array([0.3, 1.0], jnp.float32), (n, 1))
    # SelfPlay.py:511-513.
    replacement, p = np.array([0.0, 0.915], np.float32), 0.1
    bound = SIGMAS * np.sqrt(p * (1 - p) / n)
    obs, state = jax.jit(jax.vmap(toss.reset_to_level))(keys, goal)
    played = np.asarray(state.goal)
    replaced = np.all(played == replacement, axis=1)
    assert np.all(replaced | np.all(played == goal, axis=1))
    assert abs(replaced.mean() - p) < bound
    # The observation shows the goal played, last and as the target's position.
    np.testing.assert_array_equal(obs[:, -2:], played)
    np.testing.assert_array_equal(obs[:, -6:-4], played)
    np.testing.assert_array_equal(state.proposed, goal)
    # A restart plays the proposed goal again, the replacement drawn anew.
    again = jax.vmap(toss.restart)(jax.random.split(jax.random.key(6), n), state)[1]
    replaced_again = np.all(np.asarray(again.goal) == replacement, axis=1)
    assert abs(replaced_again.mean() - p) < bound
    assert (replaced_again != replaced).any()
    np.testing.assert_array_equal(again.proposed, goal)
    # The draw is the key's: the same key, the same goal.
    np.testing.assert_array_equal(jax.vmap(toss.reset_to_level)(keys, goal)[1].goal, played)
    _, state = jax.vmap(reach.reset_to_level)(keys, goal)
    np.testing.assert_array_equal(state.goal, goal)


def test_batches_do_not_depend_on_the_pool(reach):
    # The hosts' MjData hold whatever their last batch left: a batch stepped after a different
    # one (other goals, more environments, its rows in another order) gives the same bits.
    rng = np.random.default_rng(3)
    goals = np.array([[0.1, 0.5], [-0.2, 0.3], [0.0, 0.2]], np.float32)
    actions = rng.uniform(-1, 1, (10, 3, 5))
    first = rollout(reach, goals, actions)
    rollout(reach, rng.uniform(-0.3, 0.3, (5, 2)) + [0, 0.4], rng.uniform(-1, 1, (10, 5, 5)))
    again = rollout(reach, goals, actions)
    order = np.array([2, 0, 1])
    permuted = rollout(reach, goals[order], actions[:, order])
    for a, b, c in zip(jax.tree_util.tree_leaves(first[1]), jax.tree_util.tree_leaves(again[1]),
                       jax.tree_util.tree_leaves(permuted[1])):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(np.asarray(a)[:, order], c)


def test_dmc2gym_control_map():
    # dmc2gym's _convert_action onto ctrlrange [-1, 1], in float64, back to float32.
    tiny = np.float32([2.0**-53, 3 * 2.0**-53, 2.0**-54, 3 * 2.0**-54, 2.0**-30, 1e-20, 1e-40,
                       5 * 2.0**-55, 2.0**-29, 1.234e-12])
    actions = np.concatenate([np.random.default_rng(0).uniform(-1, 1, 1000).astype(np.float32),
                              tiny, -tiny, np.float32([-1, 0, 1])])
    wide = actions.astype(np.float64)
    expected = (((wide - np.float32(-1)) / np.float32(2)) * np.float32(2)
                + np.float32(-1)).astype(np.float32)
    assert (expected != actions).any()
    got = np.asarray(jax.jit(mp.dmc2gym_control)(jnp.asarray(actions)))
    np.testing.assert_array_equal(got.view(np.uint32), expected.view(np.uint32))


def test_settings_model_and_samplers(reach):
    model = reach.model
    assert reach == ManipulatorDomain(REACH, nthread=1)
    assert hash(reach) == hash(ManipulatorDomain(REACH, nthread=1))
    assert reach != mp.make("toss") and reach != mp.make("reach", 50)
    assert mp.make("toss", 50).max_steps == 50 and mp.make("toss").task == TOSS
    assert mp.TASKS["reach"] is REACH
    with pytest.raises(ValueError):
        dataclasses.replace(REACH, horizon=1001)
    assert reach.substeps == 10 and model.opt.timestep == 0.001
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert reach.observation_space.shape == (46,) and reach.action_space.shape == (5,)
    assert (reach.action_space.low, reach.action_space.high) == (-1.0, 1.0)
    assert reach.example_observation().shape == (46,)
    assert (reach.goal_low, reach.goal_high, reach.max_steps) == ((-0.25, 0.1), (0.25, 0.6), 999)
    # Every motor's ctrlrange is [-1, 1], clamped; the target touches nothing and has no joint.
    np.testing.assert_array_equal(model.actuator_ctrlrange, [[-1, 1]] * 5)
    assert model.actuator_ctrllimited.all()
    target = model.body("target_ball")
    assert target.jntnum[0] == 0 and target.parentid[0] == 0
    for geom in range(model.ngeom):
        if model.geom_bodyid[geom] == target.id:
            assert model.geom_contype[geom] == 0 and model.geom_conaffinity[geom] == 0
    assert [model.sensor(i).type[0] for i in range(model.nsensor)] == [
        mujoco.mjtSensor.mjSENS_TOUCH] * 5
    inside = np.asarray(reach.in_domain_goals(jax.random.key(1), 500))
    assert inside.shape == (500, 2)
    assert (inside >= REACH.goal_low).all() and (inside <= REACH.goal_high).all()
    toss = mp.make("toss")
    test = np.asarray(toss.sample_test_goals(jax.random.key(2), 100))
    assert test.shape == (103, 2) and (band_of(test[:100], TOSS) >= 0).all()
    # The ball's start, and a goal 0.5 from it above the box (z 1.315 > 1.3).
    metrics = toss.task_metrics(np.array([[0.0, 0.915], [0.3, 1.315]]))
    assert float(metrics["goal_distance"]) == pytest.approx(0.25)
    assert float(metrics["goal_z"]) == pytest.approx(1.115)
    assert float(metrics["goal_in_box"]) == 0.5
