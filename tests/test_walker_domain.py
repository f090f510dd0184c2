"""The CuSP walker domain (zone.envs.domains.walker): its trajectory bit for bit against
dm_control's own walker physics, its observation against dm_control's observation functions,
the success rule in the reference's (z, x) order, the samplers, jit and vmap."""

import jax
import jax.numpy as jnp
import numpy as np
from dm_control import suite

from zone.envs.domains.walker import WalkerDomain, WalkerTask

NUM_ENVS, NUM_STEPS = 3, 30
# Controls exact in float32, some beyond the range (clipped by the world and by MuJoCo alike).
EXACT_ACTIONS = np.array([-1.5, -1.0, -0.5, -0.25, 0.0, 0.25, 0.5, 1.0, 1.5])


def rollout(world, goals, actions):
    """jit(scan(vmap(step))) from a reset: per-step (obs, state, reward, done, solved)."""
    @jax.jit
    def run(goals, actions):
        keys = jax.random.split(jax.random.key(0), len(goals))
        _, state = jax.vmap(world.reset_to_level)(keys, goals)

        def body(state, step_actions):
            obs, state, reward, done, info = jax.vmap(world.step)(keys, state, step_actions)
            return state, (obs, state, reward, done, info["solved"])

        return jax.lax.scan(body, state, actions)[1]

    return run(jnp.asarray(goals, jnp.float32), jnp.asarray(actions, jnp.float32))


def dm_control_walker():
    """dm_control's walk task moved to the reference's standing start (qpos = qvel = 0)."""
    env = suite.load("walker", "walk", task_kwargs={"random": 0})
    env.reset()
    physics = env.physics
    with physics.reset_context():
        physics.data.qpos[:] = 0
        physics.data.qvel[:] = 0
    return env, physics


def expected_observation(env, physics, goal):
    obs = env.task.get_observation(physics)
    return np.concatenate([physics.data.qpos[:2], obs["orientations"], [obs["height"]],
                           obs["velocity"], goal[::-1]])


def test_trajectory_and_observation_match_dm_control():
    world = WalkerDomain(nthread=2)
    goals = np.array([[3.0, 0.1], [0.5, -0.2], [8.0, 0.0]])
    actions = np.random.default_rng(0).choice(EXACT_ACTIONS, (NUM_STEPS, NUM_ENVS, 6))
    obs, states, reward, done, solved = rollout(world, goals, actions)
    qpos, qvel = world.qpos_qvel(states)
    start_obs = world.reset_to_level(None, jnp.asarray(goals[0]))[0]
    for i in range(NUM_ENVS):
        env, physics = dm_control_walker()
        if i == 0:
            np.testing.assert_allclose(start_obs, expected_observation(env, physics, goals[0]),
                                       rtol=1e-6, atol=1e-7)
        for t in range(NUM_STEPS):
            env.step(actions[t, i])
            np.testing.assert_array_equal(qpos[t, i], physics.data.qpos)
            np.testing.assert_array_equal(qvel[t, i], physics.data.qvel)
            np.testing.assert_array_equal(obs[t, i], expected_observation(env, physics, goals[i])
                                          .astype(np.float32))
    # The walker moved: the comparison is not of a body at rest.
    assert np.abs(qvel).max() > 0.5
    root_zx = obs[..., :2]
    np.testing.assert_allclose(reward, -np.linalg.norm(root_zx - goals[None, :, ::-1], axis=-1),
                               rtol=1e-6)
    assert (done == solved).all()


def test_success_rule_in_the_reference_order():
    world = WalkerDomain(WalkerTask(horizon=2), nthread=1)
    goal = np.array([2.0, 0.1])  # x, z
    # (rootz, rootx) offsets from the goal: |dz| < .5 and |dx| < .1, strictly.
    offsets = np.array([[0.45, 0.09], [0.0, 0.11], [0.55, 0.0], [-0.45, -0.09], [0.09, 0.45]])
    qpos = np.zeros((len(offsets), 9))
    qpos[:, :2] = goal[::-1] + offsets
    keys = jax.random.split(jax.random.key(0), len(offsets))
    goals = jnp.tile(jnp.asarray(goal, jnp.float32), (len(offsets), 1))
    _, state = jax.vmap(world.reset_to_level)(keys, goals)
    obs, state = jax.vmap(world.set_state)(state, jnp.asarray(qpos), jnp.zeros((len(offsets), 9)))
    np.testing.assert_allclose(world.achieved(obs), qpos[:, 1::-1], rtol=1e-6)
    solved, reward = jax.vmap(world.outcome)(obs[:, :2], goals)
    assert solved.tolist() == [True, False, False, True, False]
    np.testing.assert_allclose(reward, -np.linalg.norm(offsets, axis=1), rtol=1e-5)
    # Truncation at the horizon only for episodes that did not succeed.
    step = jax.jit(jax.vmap(world.step))
    for _ in range(2):
        _, state, _, done, info = step(keys, state, jnp.zeros((len(offsets), 6)))
    assert state.time.tolist() == [2] * len(offsets)
    assert (done == (info["solved"] | info["truncated"])).all() and done.all()


def test_settings_and_samplers():
    world = WalkerDomain(nthread=1)
    assert world == WalkerDomain(nthread=1) and hash(world) == hash(WalkerDomain(nthread=1))
    assert world.host.substeps == 10 and world.model.opt.timestep == 0.0025
    assert world.observation_space.shape == (28,) and world.action_space.shape == (6,)
    assert (world.goal_low, world.goal_high, world.max_steps) == ((-1.0, -0.2), (10.0, 0.2), 999)
    assert world.example_observation().shape == (28,)
    inside = np.asarray(world.in_domain_goals(jax.random.key(1), 500))
    assert inside.shape == (500, 2)
    assert (inside >= [-1, -0.2]).all() and (inside <= [10, 0.2]).all()
    test = np.asarray(world.sample_test_goals(jax.random.key(2), 500))
    assert test.shape == (502, 2)
    assert (test[:500] >= [12, -0.2]).all() and (test[:500] <= [20, 0.2]).all()
    np.testing.assert_array_equal(test[500:], np.array([[20, 0.2], [20, 0]], np.float32))
    metrics = world.task_metrics(np.array([[2.0, -0.2], [4.0, 0.1]]))
    assert float(metrics["goal_x"]) == 3.0
