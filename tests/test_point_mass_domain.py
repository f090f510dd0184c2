"""Du et al.'s point-mass goal domain (``zone.envs.domains.point_mass``): the pure-JAX physics
against dm_control's installed point_mass stepped as dm_control steps it, and cusp's goal rules
(success, reward, episode end, test goals) on hand-built states."""

import warnings

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from zone.envs.domains import point_mass as pm
from zone.envs.domains.point_mass import PointMassDomain, PointMassState

# dm_control's renderer probes for a display on import; the physics needs none.
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from dm_control import suite

# MuJoCo's Newton solver stops at a relative improvement of 1e-8 (its default tolerance), which
# leaves its limit forces up to ~1e-5 off the exact solution of its own constraint problem, the
# one solved here in closed form; solved to convergence, MuJoCo agrees with float64 to rounding.
CONVERGED_SOLVER_TOLERANCE = 1e-14
FLOAT64_ATOL = 1e-12
DEFAULT_SOLVER_ATOL = 5e-5
# float32 against MuJoCo's float64: rounding of ~1e-7 per step on values below 0.3, accumulated
# over the episode and amplified by the stiff limit (seen: up to 6e-6).
FLOAT32_ATOL = 2e-5
EPISODE_STEPS = 600
# From anywhere in the box, 4 s at up to 0.1 per second reach the limits.
PUSH_STEPS = 200
HOLD_STEPS = 50
FULL_PUSH_STEPS = 400
# Well before the limit (x ~ 0.27 at 150 steps from rest); the velocity's gap to terminal speed
# shrinks by 1 - h B / (m + h B) = 0.9375 a step, to 6e-5 of it after 150 steps.
TERMINAL_SPEED_STEPS = 150
TERMINAL_SPEED_RTOL = 1e-4


def dm_control_env():
    """dm_control's point_mass easy, as dmc2gym loads it for cusp."""
    return suite.load("point_mass", "easy", task_kwargs={"random": 0})


def dm_control_episode(env, qpos, qvel, actions):
    """dm_control's steps from (qpos, qvel) as cusp starts episodes (reset, then the state
    written and ``forward``); returns (T, 4) (x, y, vx, vy) from its observations and the number
    of steps with an active limit."""
    env.reset()
    physics = env.physics
    physics.data.qpos[:], physics.data.qvel[:] = qpos, qvel
    physics.forward()
    rows, limited = [], 0
    for action in actions:
        observation = env.step(action).observation
        limited += physics.data.nefc > 0
        rows.append(np.concatenate([observation["position"], observation["velocity"]]))
    return np.array(rows), limited


def jax_episode(world, qpos, qvel, actions, dtype):
    """The world's steps from (qpos, qvel): (T, 4) (x, y, vx, vy) of its observations."""
    state = PointMassState(qpos=jnp.asarray(qpos, dtype), qvel=jnp.asarray(qvel, dtype),
                           goal=jnp.full(2, 10.0, dtype), time=jnp.zeros((), jnp.int32))

    def body(state, action):
        obs, state, *_ = world.step(None, state, action)
        return state, obs[:4]

    episode = jax.jit(lambda state, actions: jax.lax.scan(body, state, actions)[1])
    return np.asarray(episode(state, jnp.asarray(actions, dtype)))


def random_episode(seed):
    """A start anywhere in [-0.3, 0.3]^2 (past the limits included) moving; a push of
    ``PUSH_STEPS`` towards the nearest corner, into both limits; then actions held for
    ``HOLD_STEPS`` steps plus noise, a third of the entries outside [-1, 1]. float32 values, so
    float32 and float64 runs start from the same numbers."""
    rng = np.random.default_rng(seed)
    qpos, qvel = rng.uniform(-0.3, 0.3, 2), 0.2 * rng.normal(size=2)
    held = np.repeat(rng.uniform(-1.6, 1.6, ((EPISODE_STEPS - PUSH_STEPS) // HOLD_STEPS, 2)),
                     HOLD_STEPS, 0)
    actions = np.concatenate([np.tile(1.3 * np.sign(qpos), (PUSH_STEPS, 1)),
                              held + 0.3 * rng.normal(size=held.shape)])
    return [x.astype(np.float32).astype(np.float64) for x in (qpos, qvel, actions)]


def test_model_is_the_reference_point_mass():
    dm_env = dm_control_env()
    model = dm_env.physics.model
    assert model.opt.timestep == pm.TIMESTEP
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert model.opt.disableflags == mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert dm_env.control_timestep() == pm.N_SUB_STEPS * pm.TIMESTEP
    assert model.body_mass[model.body("pointmass").id] == pm.MASS
    np.testing.assert_array_equal(model.dof_damping, [pm.DAMPING] * 2)
    np.testing.assert_array_equal(model.jnt_limited, [1, 1])
    np.testing.assert_allclose(model.jnt_range, [[-pm.JOINT_RANGE, pm.JOINT_RANGE]] * 2)
    np.testing.assert_array_equal(model.actuator_gear[:, 0], [pm.GEAR] * 2)
    np.testing.assert_array_equal(model.actuator_ctrlrange, [[-pm.CONTROL_LIMIT,
                                                              pm.CONTROL_LIMIT]] * 2)
    np.testing.assert_allclose(model.jnt_solref, [[pm.SOLREF_TIMECONST, pm.SOLREF_DAMPRATIO]] * 2)
    np.testing.assert_allclose(model.jnt_solimp, [[pm.SOLIMP_D0, pm.SOLIMP_DMAX, pm.SOLIMP_WIDTH,
                                                   pm.SOLIMP_MIDPOINT, pm.SOLIMP_POWER]] * 2)
    np.testing.assert_allclose(model.dof_invweight0, [pm.LIMIT_INVERSE_MASS] * 2)
    np.testing.assert_array_equal(model.jnt_margin, [0, 0])


def converged(env):
    """``env`` with MuJoCo's solver run to convergence."""
    env.physics.model.opt.tolerance = CONVERGED_SOLVER_TOLERANCE
    return env


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_dynamics_match_dm_control(seed):
    world = PointMassDomain()
    qpos, qvel, actions = random_episode(seed)
    as_cusp_ran, limited = dm_control_episode(dm_control_env(), qpos, qvel, actions)
    assert limited > PUSH_STEPS // 4, "the episode should press the joints into their limits"
    expected, _ = dm_control_episode(converged(dm_control_env()), qpos, qvel, actions)
    with jax.enable_x64(True):
        ours = jax_episode(world, qpos, qvel, actions, jnp.float64)
    np.testing.assert_allclose(ours, expected, rtol=0, atol=FLOAT64_ATOL)
    np.testing.assert_allclose(ours, as_cusp_ran, rtol=0, atol=DEFAULT_SOLVER_ATOL)
    np.testing.assert_allclose(jax_episode(world, qpos, qvel, actions, jnp.float32), expected,
                               rtol=0, atol=FLOAT32_ATOL)


def test_full_push_rests_on_the_limit_as_dm_control_does():
    actions = np.tile([1.0, -3.0], (FULL_PUSH_STEPS, 1))
    expected, limited = dm_control_episode(converged(dm_control_env()), np.zeros(2), np.zeros(2),
                                           actions)
    assert limited > FULL_PUSH_STEPS // 2
    # The soft limit gives a little: the mass rests just past +-0.29, at rest.
    assert np.all(pm.JOINT_RANGE < np.abs(expected[-1, :2]))
    assert np.all(np.abs(expected[-1, :2]) < pm.JOINT_RANGE + 1e-4)
    assert np.abs(expected[-1, 2:]).max() < 1e-8
    with jax.enable_x64(True):
        np.testing.assert_allclose(
            jax_episode(PointMassDomain(), np.zeros(2), np.zeros(2), actions, jnp.float64),
            expected, rtol=0, atol=FLOAT64_ATOL)


# --- the goal rules -----------------------------------------------------------------------


def at_rest(qpos, goal, time=0):
    return PointMassState(qpos=jnp.asarray(qpos, jnp.float32), qvel=jnp.zeros(2, jnp.float32),
                          goal=jnp.asarray(goal, jnp.float32), time=jnp.asarray(time, jnp.int32))


@pytest.mark.parametrize("qpos, goal, solved", [
    ((0.149, -0.2), (0.1, -0.2), True),
    ((-0.03, 0.261), (0.0, 0.3), True),
    # Exactly 0.05 away (in float32, as the threshold is): not a success, strictly below it is.
    ((0.05, 0.0), (0.0, 0.0), False),
    ((0.1, -0.149), (0.1, -0.2), False),
])
def test_success_reward_and_episode_end(qpos, goal, solved):
    """At rest with no action the mass stays put, so the distance after the step is the one
    built: success strictly below 0.05 ends the episode; the reward is minus the distance."""
    world = PointMassDomain()
    state = at_rest(qpos, goal)
    obs, new_state, reward, done, info = jax.jit(world.step)(None, state, jnp.zeros(2))
    np.testing.assert_array_equal(new_state.qpos, state.qpos)
    distance = np.linalg.norm(np.asarray(state.qpos) - np.asarray(state.goal))
    assert reward.dtype == jnp.float32
    np.testing.assert_allclose(reward, -distance, rtol=1e-6)
    assert bool(info["solved"]) == solved and bool(done) == solved
    assert not info["truncated"]
    assert int(new_state.time) == 1
    np.testing.assert_array_equal(obs, np.concatenate([state.qpos, state.qvel, state.goal]))


def test_truncation_at_the_horizon_and_restart():
    world = PointMassDomain(horizon=5)
    goal = jnp.array([0.2, 0.2])
    obs, state = world.reset_to_level(None, goal)
    np.testing.assert_array_equal(obs, jnp.concatenate([jnp.zeros(4), goal]))
    step = jax.jit(world.step)
    for t in range(1, 6):
        obs, state, _, done, info = step(None, state, jnp.ones(2))
        assert bool(done) == (t == 5) and bool(info["truncated"]) == (t == 5)
        assert not info["solved"]
    # Solved on the last step: a success, not a truncation.
    near = at_rest([0.2, 0.2], [0.2, 0.21], time=4)
    _, _, _, done, info = step(None, near, jnp.zeros(2))
    assert done and info["solved"] and not info["truncated"]
    obs, fresh = world.restart(None, state)
    np.testing.assert_array_equal(fresh.qpos, [0, 0])
    assert int(fresh.time) == 0 and np.array_equal(fresh.goal, state.goal)


def test_horizon_default_and_bounds():
    assert PointMassDomain().max_steps == pm.DEFAULT_HORIZON == 1000
    assert PointMassDomain(horizon=100).max_steps == 100
    for horizon in (0, pm.DM_CONTROL_TIME_LIMIT_STEPS + 1):
        with pytest.raises(ValueError):
            PointMassDomain(horizon=horizon)


# --- goals --------------------------------------------------------------------------------


def test_test_goal_sampler():
    count = 4000
    goals = np.asarray(jax.jit(pm.sample_test_goals, static_argnums=1)(jax.random.key(0), count))
    assert goals.shape == (count, 2) and goals.dtype == np.float32
    low, high = pm.TEST_GOAL_MAGNITUDE
    assert np.all((np.abs(goals) >= low) & (np.abs(goals) <= high))
    # Magnitudes spread over the whole interval, signs fair and independent of each other.
    assert np.abs(goals).min() < low + 0.001 and np.abs(goals).max() > high - 0.001
    negative = goals < 0
    np.testing.assert_allclose(negative.mean(axis=0), 0.5, atol=0.03)
    np.testing.assert_allclose((negative[:, 0] == negative[:, 1]).mean(), 0.5, atol=0.03)
    assert PointMassDomain.sample_test_goals is pm.sample_test_goals
    assert np.all(PointMassDomain().feasible(goals))


def test_in_domain_goals():
    goals = np.asarray(pm.in_domain_goals(jax.random.key(1), 4000))
    world = PointMassDomain()
    assert goals.shape == (4000, 2)
    assert np.all((goals >= world.goal_low) & (goals <= world.goal_high))
    assert goals.min() < -0.24 and goals.max() > 0.24
    metrics = world.task_metrics(jnp.asarray(goals))
    assert float(metrics["goal_in_box"]) == 1.0
    assert 0.1 < float(metrics["goal_distance"]) < 0.25
    outside = world.task_metrics(pm.sample_test_goals(jax.random.key(2), 100))
    assert float(outside["goal_in_box"]) == 0.0


# --- speed and reach ----------------------------------------------------------------------


def push(world, goal, action, steps):
    """Observations (T, 6) and the solved flags (T,) of ``steps`` steps of a constant action
    from rest at the origin."""
    _, state = world.reset_to_level(None, jnp.asarray(goal, jnp.float32))

    def body(state, _):
        obs, state, _, _, info = world.step(None, state, jnp.asarray(action, jnp.float32))
        return state, (obs, info["solved"])

    return jax.jit(lambda state: jax.lax.scan(body, state, None, steps)[1])(state)


@pytest.mark.parametrize("action", [(1.0, 0.0), (0.0, -5.0)])
def test_terminal_speed(action):
    obs, _ = push(PointMassDomain(), (10.0, 10.0), action, TERMINAL_SPEED_STEPS)
    speed = np.linalg.norm(np.asarray(obs[:, 2:4]), axis=-1)
    assert np.all(np.diff(speed) > 0) and np.all(speed < pm.TERMINAL_SPEED)
    assert np.abs(obs[-1, :2]).max() < pm.JOINT_RANGE
    np.testing.assert_allclose(speed[-1], pm.TERMINAL_SPEED, rtol=TERMINAL_SPEED_RTOL)
    assert pm.TERMINAL_SPEED == pytest.approx(0.1)


@pytest.mark.parametrize("goal, steps", [((0.25, 0.25), pm.NEAREST_TEST_GOAL_STEPS),
                                         ((-0.3, 0.3), pm.FARTHEST_TEST_GOAL_STEPS)])
def test_steps_to_a_test_goal(goal, steps):
    """The docstring's count: a full push on both axes reaches the goal first at ``steps``."""
    _, solved = push(PointMassDomain(), goal, np.sign(goal), 2 * steps)
    assert int(np.argmax(np.asarray(solved))) + 1 == steps


# --- batching -----------------------------------------------------------------------------


def test_jit_vmap_over_a_batch():
    world = PointMassDomain(horizon=50)
    batch = 16
    goals = pm.sample_test_goals(jax.random.key(3), batch)
    actions = jax.random.uniform(jax.random.key(4), (batch, 2), minval=-1.5, maxval=1.5)
    obs, states = jax.jit(jax.vmap(world.reset_to_level, in_axes=(None, 0)))(None, goals)
    assert obs.shape == (batch, 6) and states.time.shape == (batch,)
    step = jax.jit(jax.vmap(world.step, in_axes=(None, 0, 0)))
    obs, states, reward, done, info = step(None, states, actions)
    assert obs.shape == (batch, 6) and reward.shape == done.shape == (batch,)
    assert info["solved"].shape == info["truncated"].shape == (batch,)
    assert world.achieved(obs).shape == (batch, 2)
    # Each element as if stepped alone.
    for i in (0, batch - 1):
        _, alone = world.reset_to_level(None, goals[i])
        alone_obs = world.step(None, alone, actions[i])[0]
        np.testing.assert_allclose(obs[i], alone_obs, rtol=1e-6, atol=1e-7)
    # The world is hashable: a static argument of jit.
    run = jax.jit(lambda w, s, a: w.step(None, s, a)[2], static_argnums=0)
    assert run(world, jax.tree_util.tree_map(lambda x: x[0], states), actions[0]).shape == ()
    assert hash(world) == hash(PointMassDomain(horizon=50))
    assert world.example_observation().shape == world.observation_space.shape == (6,)
