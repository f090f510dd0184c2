"""The CuSP walker domain on MJX (zone.envs.domains.walker_mjx) against the native WalkerDomain:
the public surface and the start, one MJX control step from each state of a native rollout, the
episode flags on the same states, and a free jit(scan(vmap)) rollout of a small batch.

Tolerances. MJX runs in float32, native MuJoCo in float64; per control step (10 Euler substeps,
contacts on, the walker swinging its joints at up to 40 rad/s) the largest differences measured
over three seeds of 4 x 30 steps were 1e-5 in qpos, 3.5e-4 in qvel (the ulp of float32 at 40 is
4e-6: the constraint solver's float32 rounding, amplified through the contact impulses) and 2e-7
in the reward; the tolerances are about 10x those. A free rollout compounds them (measured 2e-5 in
qpos and 1.3e-3 in qvel over 12 steps, the feet landing on the way): its tolerances are about 10x
those.
The one step outside them is the first from the standing start, where the feet touch the floor
exactly and the backends' rounding decides the contact differently (the module's docstring): it
has a test of its own.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from zone.envs.domains.walker import WalkerDomain
from zone.envs.domains.walker_mjx import WalkerMJX

NUM_ENVS, NUM_STEPS = 3, 20
# Controls exact in float32, some beyond the range (clipped by both backends).
EXACT_ACTIONS = np.array([-1.5, -1.0, -0.5, -0.25, 0.0, 0.25, 0.5, 1.0, 1.5])
# Goals (x, z): one the standing walker reaches at once (then leaves), the others far off.
GOALS = np.array([[0.0, 0.0], [0.5, -0.2], [8.0, 0.0]])
ACTION_SIZE, NQ = 6, 9
# Observation layout: (rootz, rootx), orientations, height, then qvel (9), then the goal.
OBS_VELOCITY = slice(17, 26)
OBS_NOT_VELOCITY = np.r_[0:17, 26:28]

# One control step from the same state (see the module's docstring).
QPOS_ATOL, QVEL_ATOL, POSE_OBS_ATOL, REWARD_ATOL = 1e-4, 3e-3, 1e-4, 2e-6
# A free rollout of FREE_STEPS steps.
FREE_STEPS = 8
FREE_QPOS_ATOL, FREE_QVEL_ATOL = 3e-4, 1e-2
# The first step from the start: measured 1.1e-2 in qpos, 1.05 in qvel.
START_STEP_QPOS_ATOL, START_STEP_QVEL_ATOL = 5e-2, 3.0

# Hand-set states near the success rule's boundaries (|dz| < .5, |dx| < .1), at rest and clear of
# the floor, stepped with no action one step before the horizon: their (rootz, rootx) offsets from
# the goal, and whether each ends its step (a fall of about 3 mm) within the tolerances.
RULE_GOAL = np.array([2.0, 0.5])  # x, z
RULE_OFFSETS_ZX = np.array([[0.45, 0.09], [0.0, 0.11], [0.55, 0.0], [-0.45, -0.09],
                            [0.09, 0.45]])
RULE_SOLVED = [True, False, False, True, False]


# What a step returns, compared between the backends (the next qpos and qvel from the state).
RESULTS = ("obs", "qpos", "qvel", "reward", "done", "solved", "truncated")


@pytest.fixture(scope="module")
def native():
    return WalkerDomain(nthread=2)


@pytest.fixture(scope="module")
def world():
    return WalkerMJX()


def native_rollout(native, actions):
    """jit(scan(vmap(step))) of the native domain from a reset towards ``GOALS``, flattened to
    rows t * B + b: the states stepped from (``mjx_step_from``'s arguments) and the step's
    ``RESULTS``."""
    @jax.jit
    def run(goals, actions):
        keys = jax.random.split(jax.random.key(0), len(goals))
        _, state = jax.vmap(native.reset_to_level)(keys, goals)

        def body(state, step_actions):
            obs, state, reward, done, info = jax.vmap(native.step)(keys, state, step_actions)
            return state, (state.physics, obs, reward, done, info["solved"], info["truncated"])

        physics, *outputs = jax.lax.scan(body, state, actions)[1]
        return jnp.concatenate([state.physics[None], physics]), outputs

    physics, (obs, *flags) = run(jnp.asarray(GOALS, jnp.float32),
                                 jnp.asarray(actions, jnp.float32))
    parts = native.host.unpack(np.asarray(physics))
    flat = lambda x: np.reshape(x, (NUM_STEPS * NUM_ENVS,) + np.shape(x)[2:])
    before = {"goal": np.tile(GOALS, (NUM_STEPS, 1)), "qpos": flat(parts["qpos"][:-1]),
              "qvel": flat(parts["qvel"][:-1]), "warmstart": flat(parts["qacc_warmstart"][:-1]),
              "time": np.repeat(np.arange(NUM_STEPS), NUM_ENVS), "action": flat(actions)}
    after = [flat(parts["qpos"][1:]), flat(parts["qvel"][1:]), *map(flat, flags)]
    return before, dict(zip(RESULTS, [flat(obs), *after]))


def native_rule_step(native, time):
    """The native step from the hand-set rule states at ``time`` with a cold solver start and no
    action: the states stepped from and the step's ``RESULTS``."""
    qpos = np.zeros((len(RULE_OFFSETS_ZX), NQ))
    qpos[:, :2] = RULE_GOAL[::-1] + RULE_OFFSETS_ZX
    goals = np.tile(RULE_GOAL, (len(qpos), 1))
    before = {"goal": goals, "qpos": qpos, "qvel": np.zeros_like(qpos),
              "warmstart": np.zeros_like(qpos), "time": np.full(len(qpos), time),
              "action": np.zeros((len(qpos), ACTION_SIZE))}
    keys = jax.random.split(jax.random.key(0), len(qpos))
    _, state = jax.vmap(native.reset_to_level)(keys, jnp.asarray(goals, jnp.float32))
    _, state = jax.vmap(native.set_state)(state, jnp.asarray(qpos), jnp.zeros_like(qpos))
    state = state.replace(time=jnp.full(len(qpos), time, jnp.int32))
    obs, state, reward, done, info = jax.vmap(native.step)(
        keys, state, jnp.asarray(before["action"], jnp.float32))
    next_qpos, next_qvel = native.qpos_qvel(state)
    results = (obs, next_qpos, next_qvel, reward, done, info["solved"], info["truncated"])
    return before, dict(zip(RESULTS, map(np.asarray, results)))


def mjx_step_from(world, goal, qpos, qvel, warmstart, time, action):
    """WalkerMJX's control step from a given physics state, episode time and goal (one
    environment): its ``RESULTS``."""
    _, state = world.reset_to_level(None, goal)
    dtype = state.qpos.dtype
    state = state.replace(qpos=qpos.astype(dtype), qvel=qvel.astype(dtype),
                          qacc_warmstart=warmstart.astype(dtype), time=time)
    obs, state, reward, done, info = world.step(None, state, action)
    return obs, state.qpos, state.qvel, reward, done, info["solved"], info["truncated"]


@pytest.fixture(scope="module")
def compared(native, world):
    """Both backends' step from the same states, MJX's in one call (one compilation): the native
    rollout's states (rows t * B + b, the first B the start) and then the rule states, one step
    before the horizon, each with the native step's action, time and goal.

    Returns {"native": RESULTS, "mjx": RESULTS, "start", "rollout", "rule": row masks}."""
    actions = np.random.default_rng(0).choice(EXACT_ACTIONS, (NUM_STEPS, NUM_ENVS, ACTION_SIZE))
    rollout_before, rollout = native_rollout(native, actions)
    rule_before, rule = native_rule_step(native, native.max_steps - 1)
    before = {name: np.concatenate([rollout_before[name], rule_before[name]])
              for name in rollout_before}
    step = jax.jit(jax.vmap(lambda *args: mjx_step_from(world, *args)))
    result = step(jnp.asarray(before["goal"], jnp.float32), before["qpos"], before["qvel"],
                  before["warmstart"], jnp.asarray(before["time"], jnp.int32),
                  jnp.asarray(before["action"], jnp.float32))
    rows = np.arange(len(before["time"]))
    num_rollout = NUM_STEPS * NUM_ENVS
    return {"native": {name: np.concatenate([rollout[name], rule[name]]) for name in RESULTS},
            "mjx": dict(zip(RESULTS, jax.device_get(result))),
            "start": rows < NUM_ENVS, "rollout": (rows >= NUM_ENVS) & (rows < num_rollout),
            "rule": rows >= num_rollout}


def test_surface_and_start_match_native(native, world):
    assert world == WalkerMJX() and hash(world) == hash(WalkerMJX()) and world != native
    assert world.observation_space == native.observation_space
    assert world.action_space == native.action_space
    assert (world.goal_low, world.goal_high, world.max_steps) == (
        native.goal_low, native.goal_high, native.max_steps)
    np.testing.assert_array_equal(world.example_observation(), native.example_observation())
    goal = jnp.array([3.0, 0.1])
    obs, state = world.reset_to_level(None, goal)
    native_obs, _ = native.reset_to_level(None, goal)
    assert obs.dtype == jnp.float32 and obs.shape == (28,)
    np.testing.assert_allclose(obs, native_obs, rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(world.achieved(obs), native.achieved(native_obs))
    assert state.time == 0 and not np.asarray(state.qvel).any()
    np.testing.assert_array_equal(world.restart(None, state)[0], obs)
    key = jax.random.key(4)
    np.testing.assert_array_equal(world.in_domain_goals(key, 8), native.in_domain_goals(key, 8))
    np.testing.assert_array_equal(world.sample_test_goals(key, 8),
                                  native.sample_test_goals(key, 8))
    assert [case.name for case in world.test_cases()] == [case.name
                                                          for case in native.test_cases()]
    goals = np.array([[2.0, -0.2], [4.0, 0.1]])
    assert jax.device_get(world.task_metrics(goals)) == jax.device_get(native.task_metrics(goals))


def test_one_step_from_native_states_matches(compared):
    expected, got = compared["native"], compared["mjx"]
    rows = compared["rollout"] | compared["rule"]
    # The rollout moved the walker: the comparison is not of a body at rest.
    assert np.abs(expected["qvel"][rows]).max() > 10.0
    np.testing.assert_allclose(got["qpos"][rows], expected["qpos"][rows], atol=QPOS_ATOL)
    np.testing.assert_allclose(got["qvel"][rows], expected["qvel"][rows], atol=QVEL_ATOL)
    np.testing.assert_allclose(got["obs"][rows][:, OBS_NOT_VELOCITY],
                               expected["obs"][rows][:, OBS_NOT_VELOCITY], atol=POSE_OBS_ATOL)
    np.testing.assert_allclose(got["obs"][rows][:, OBS_VELOCITY],
                               expected["obs"][rows][:, OBS_VELOCITY], atol=QVEL_ATOL)


def test_episode_flags_agree_with_native(compared):
    expected, got = compared["native"], compared["mjx"]
    compared_rows = compared["rollout"] | compared["rule"]
    for flag in ("solved", "done", "truncated"):
        np.testing.assert_array_equal(got[flag][compared_rows], expected[flag][compared_rows])
    np.testing.assert_allclose(got["reward"][compared_rows], expected["reward"][compared_rows],
                               atol=REWARD_ATOL)
    # Both outcomes occur, and the rule states end as the rule says, one step before the horizon
    # truncating the episodes that did not succeed.
    rollout_solved = expected["solved"][compared["rollout"]]
    assert rollout_solved.any() and not rollout_solved.all()
    rule = compared["rule"]
    assert got["solved"][rule].tolist() == RULE_SOLVED
    assert got["truncated"][rule].tolist() == [not solved for solved in RULE_SOLVED]
    assert got["done"][rule].all() and not got["truncated"][~rule].any()


def test_first_step_from_the_start_is_a_contact_knife_edge(native, compared):
    # The feet rest exactly on the floor: native MuJoCo's float64 puts them a rounding above it
    # (no contact), MJX's float32 a rounding below (in contact), so the first step differs more
    # than any other, though still near native's. Should the two ever agree here (MJX in
    # float64 does), this test fails on purpose: the other tests can then include the start.
    from mujoco import mjx

    data = mujoco.MjData(native.model)
    mujoco.mj_forward(native.model, data)
    assert data.ncon == 0
    model = mjx.put_model(native.model)
    start = jax.jit(mjx.forward)(model, mjx.make_data(model))
    distances = np.asarray(start._impl.contact.dist)
    touching = distances <= 0
    # Both ends of both feet (MJX keeps two contacts per capsule and the floor, touching or not).
    assert touching.sum() == 4 and np.abs(distances[touching]).max() < 1e-6
    expected, got, rows = compared["native"], compared["mjx"], compared["start"]
    assert np.abs(got["qvel"][rows] - expected["qvel"][rows]).max() > QVEL_ATOL
    np.testing.assert_allclose(got["qpos"][rows], expected["qpos"][rows],
                               atol=START_STEP_QPOS_ATOL)
    np.testing.assert_allclose(got["qvel"][rows], expected["qvel"][rows],
                               atol=START_STEP_QVEL_ATOL)


def free_rollout(world, goals, qpos, qvel, actions):
    """jit(scan(vmap(step))) from hand-set states: the obs after ``set_state`` (B, 28) and the
    per-step (obs (T, B, 28), qpos (T, B, 9), qvel (T, B, 9), reward (T, B))."""
    @jax.jit
    def run(goals, qpos, qvel, actions):
        keys = jax.random.split(jax.random.key(0), len(goals))
        _, state = jax.vmap(world.reset_to_level)(keys, goals)
        first, state = jax.vmap(world.set_state)(state, qpos, qvel)

        def body(state, step_actions):
            obs, state, reward, _, _ = jax.vmap(world.step)(keys, state, step_actions)
            return state, (obs, state, reward)

        obs, states, reward = jax.lax.scan(body, state, actions)[1]
        return first, obs, states, reward

    first, obs, states, reward = run(jnp.asarray(goals, jnp.float32), jnp.asarray(qpos),
                                     jnp.asarray(qvel), jnp.asarray(actions, jnp.float32))
    return (np.asarray(first), np.asarray(obs), *world.qpos_qvel(states), np.asarray(reward))


def test_free_rollout_matches_native_in_jit_vmap(native, world):
    # Off the start's knife edge: the walker dropped from a few centimetres, its hips bent and its
    # root moving, so its feet land during the rollout.
    qpos, qvel = np.zeros((NUM_ENVS, NQ)), np.zeros((NUM_ENVS, NQ))
    qpos[:, 0] = [0.05, 0.02, 0.1]   # rootz
    qpos[:, 3] = [0.3, -0.1, 0.5]    # right hip
    qpos[:, 6] = [-0.2, 0.4, 0.0]    # left hip
    qvel[:, 1] = [0.5, -0.3, 1.0]    # rootx
    actions = np.random.default_rng(1).choice(EXACT_ACTIONS,
                                              (FREE_STEPS, NUM_ENVS, ACTION_SIZE))
    first, obs, got_qpos, got_qvel, reward = free_rollout(world, GOALS, qpos, qvel, actions)
    native_first, native_obs, native_qpos, native_qvel, native_reward = free_rollout(
        native, GOALS, qpos, qvel, actions)
    assert obs.shape == (FREE_STEPS, NUM_ENVS, 28) and obs.dtype == np.float32
    np.testing.assert_allclose(first, native_first, rtol=1e-6, atol=1e-6)
    # The feet reached the floor (the root fell below its standing height).
    assert (native_qpos[-1, :, 0] < 0.0).all()
    np.testing.assert_allclose(got_qpos, native_qpos, atol=FREE_QPOS_ATOL)
    np.testing.assert_allclose(got_qvel, native_qvel, atol=FREE_QVEL_ATOL)
    np.testing.assert_allclose(obs[..., OBS_VELOCITY], native_obs[..., OBS_VELOCITY],
                               atol=FREE_QVEL_ATOL)
    np.testing.assert_allclose(obs[..., OBS_NOT_VELOCITY], native_obs[..., OBS_NOT_VELOCITY],
                               atol=FREE_QPOS_ATOL)
    # The reward is a distance of the root's position: as close as the positions.
    np.testing.assert_allclose(reward, native_reward, atol=FREE_QPOS_ATOL)
