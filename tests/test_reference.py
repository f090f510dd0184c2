"""The paper preset is the experiment the paper ran (ucl-dark/paired's configuration, value by
value), DR as ucl-dark runs it (a new level after every episode, entropy 0.1), DR+REJECT's
success-rate criterion, and the criterion's rejection rate logged for every variant."""

from __future__ import annotations

import distrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from zone.curricula.on_policy import TaskScores, student_metrics
from zone.envs.base import NEW_EPISODE_STREAM, with_new_episodes
from zone.envs.maze.env import Maze
from zone.learners.rollout import EpisodeStats, collect_on_tasks, episode_stats
from zone.run.config import TrainConfig, preset, replace_nested
from zone.run.train import build_curriculum
from zone.teachers.dr import DomainRandomisation, DRConfig
from zone.zpd import RejectConfig, criterion

# ucl-dark/paired's train_scripts/configs/minigrid/paired.json (the values the paper ran), with
# the defaults of its arguments.py for every argument that file leaves alone and that acts on
# the MiniGrid experiment, and the constants of its models and environment. Each entry: the
# reference's argument and value, where zone holds it (one field or several), and zone's value.
def both(name: str) -> tuple[str, str]:
    """The students' and the teacher's PPO field of that name (the reference shares them)."""
    return f"ppo.{name}", f"paired.ppo.{name}"


REFERENCE_SETTINGS = [
    # paired.json
    ("ued_algo", "paired", ("algo",), "paired"),
    ("num_processes", 32, ("num_levels",), 32),
    ("num_steps", 256, ("ppo.num_steps",), 256),
    ("ppo_epoch", 5, ("ppo.epochs",), 5),
    ("num_mini_batch", 1, ("ppo.minibatches",), 1),
    ("lr", 1e-4, both("learning_rate"), 1e-4),
    ("gamma", 0.995, both("gamma"), 0.995),
    ("entropy_coef", 0.0, ("ppo.entropy_coef",), 0.0),
    ("adv_entropy_coef", 0.0, ("paired.ppo.entropy_coef",), 0.0),
    ("recurrent_hidden_size", 256, ("student.lstm_size", "paired.net.lstm_size"), 256),
    # handle_timelimits=true: a time-limit cut still ends with value 0 (see zone.learners.ppo), and
    # done is forced at every rollout's last step.
    ("handle_timelimits", True, both("bootstrap_time_limits") + both("bootstrap_rollout_end"), False),
    # arguments.py defaults
    ("eps", 1e-5, both("adam_eps"), 1e-5),
    ("gae_lambda", 0.95, both("gae_lambda"), 0.95),
    ("value_loss_coef", 0.5, both("value_coef"), 0.5),
    ("max_grad_norm", 0.5, ("ppo.max_grad_norm",), 0.5),
    ("adv_max_grad_norm", 0.5, ("paired.ppo.max_grad_norm",), 0.5),
    ("clip_param", 0.2, both("clip_eps"), 0.2),
    ("clip_value_loss", True, both("clip_value"), True),
    ("adv_ppo_epoch", 5, ("paired.ppo.epochs",), 5),
    ("adv_num_mini_batch", 1, ("paired.ppo.minibatches",), 1),
    ("test_interval", 250, ("eval.every",), 250),
    # MultiGrid-GoalLastAdversarial-v0: size 15, n_clutter 50, random_z_dim 50, max_steps 250,
    # view 5; DR places round(n_clutter / 2) walls.
    ("size", 15, ("maze.height", "maze.width"), 13),
    ("n_clutter", 50, ("paired.num_walls",), 50),
    ("n_clutter / 2", 25, ("dr.num_walls",), 25),
    ("random_z_dim", 50, ("paired.noise_dim",), 50),
    ("max_steps", 250, ("maze.max_steps",), 250),
    ("agent_view_size", 5, ("maze.view_size",), 5),
    # util/make_agent.py and models/multigrid_models.py
    ("student conv_filters", 16, ("student.conv_filters",), 16),
    ("student scalar_fc", 5, ("student.direction_embedding",), 5),
    ("adversary conv_filters", 128, ("paired.net.conv_filters",), 128),
    ("adversary scalar_fc", 10, ("paired.net.time_embedding",), 10),
    ("actor_fc_layers / value_fc_layers", (32, 32), ("student.head_size", "paired.net.head_size"), 32),
]
REFERENCE_PAIRED = [(argument, value, where, expected)
                    for argument, value, fields, expected in REFERENCE_SETTINGS for where in fields]

# Arguments the reference has and zone leaves at the reference's value by construction (no
# field): use_gae true (GAE always), normalize_returns / adv_normalize_returns / use_popart false
# (no return normalisation), adv_clip_reward / clip_reward None (no reward clipping),
# recurrent_arch lstm. Deliberate differences, each a row of the table of differences (docs/results/differences.md):
# num_env_steps 1e9 (a cap; the paper's curves end near 2.5e8 steps), test_num_episodes 10.
PAPER_TOTAL_STEPS = 250_000_000


def field(config, dotted: str):
    for part in dotted.split("."):
        config = getattr(config, part)
    return config


@pytest.mark.parametrize("argument,value,where,expected", REFERENCE_PAIRED,
                         ids=[f"{a}->{w}" for a, _, w, _ in REFERENCE_PAIRED])
def test_paper_preset_is_the_reference_paired_configuration(argument, value, where, expected):
    config = preset("paper", "paired")
    assert field(config, where) == expected, f"{argument}={value} in the reference"


def test_paper_preset_runs_the_papers_length_and_algorithm_1():
    config = preset("paper", "paired")
    assert config.total_steps == PAPER_TOTAL_STEPS
    assert {"SixteenRooms", "Labyrinth", "Maze"} <= set(config.eval.mazes)  # test_env_names
    assert config.reject.filter_teacher                       # Algorithm 1: train teacher on REJECT's output
    assert not config.reject.filter_antagonist
    assert config.logs_grad_norms                             # log_grad_norm=true
    assert not config.eval.greedy                             # the reference's evaluator samples


def test_paper_preset_dr_is_ucl_darks_dr():
    dr, paired = preset("paper", "dr"), preset("paper", "paired")
    assert dr.ppo.entropy_coef == 0.1                          # train_scripts/configs/minigrid/dr.json
    assert dr.dr.new_level_per_episode                         # reset_random after every episode
    assert build_curriculum(dr).new_level_per_episode
    assert not build_curriculum(paired).new_level_per_episode
    # Everything else is PAIRED's student.
    assert dr.ppo == replace_nested(paired.ppo, {"entropy_coef": 0.1})
    assert dr.student == paired.student and dr.maze == paired.maze


def test_cpu_preset_keeps_its_own_entropy_for_every_algorithm():
    assert preset("cpu", "dr").ppo.entropy_coef == preset("cpu", "paired").ppo.entropy_coef == 0.01


# -- DR with a new level per episode ----------------------------------------------------------


def _tiny_dr(new_level: bool):
    return DomainRandomisation(9, 9, DRConfig(num_walls=10, new_level_per_episode=new_level))


def test_a_finished_episode_starts_on_a_fresh_level_and_a_running_one_keeps_its_own():
    # Each piece compiled, as the loop runs it (one program each, not every operation's own).
    env, teacher = Maze(max_steps=2), _tiny_dr(True)
    levels, _ = jax.jit(teacher.propose, static_argnums=2)(jax.random.PRNGKey(0), (), 3)
    reset = jax.jit(jax.vmap(env.reset_to_level))
    _, state = reset(jax.random.split(jax.random.PRNGKey(1), 3), levels)
    step = jax.jit(jax.vmap(with_new_episodes(env, lambda k: teacher.sample_level(k, ()))))
    turn = jnp.zeros(3, jnp.int32)                    # turning never reaches the goal
    keys = jax.random.split(jax.random.PRNGKey(2), 3)
    _, state, _, done, _ = step(keys, state, turn)
    assert not done.any()
    np.testing.assert_array_equal(state.level.wall_map, levels.wall_map)
    keys = jax.random.split(jax.random.PRNGKey(3), 3)
    obs, state, _, done, _ = step(keys, state, turn)
    assert done.all()                                 # the time limit of 2 steps
    fresh = jax.jit(jax.vmap(
        lambda k: teacher.sample_level(jax.random.fold_in(k, NEW_EPISODE_STREAM), ())))(keys)
    for name in ("wall_map", "goal_pos", "agent_pos", "agent_dir"):
        np.testing.assert_array_equal(getattr(state.level, name), getattr(fresh, name))
    assert not np.array_equal(state.level.wall_map, levels.wall_map)
    np.testing.assert_array_equal(state.agent_pos, fresh.agent_pos)
    expected_obs, _ = reset(keys, fresh)
    np.testing.assert_array_equal(obs.image, expected_obs.image)


def _random_policy(params, obs, resets, carry):
    t, b = resets.shape
    return distrax.Categorical(logits=jnp.zeros((t, b, 7))), jnp.zeros((t, b)), carry


@pytest.mark.parametrize("new_level", [False, True])
def test_rollout_bookkeeping_when_levels_change_inside_a_rollout(new_level):
    env, teacher = Maze(max_steps=12), _tiny_dr(new_level)
    levels, _ = jax.jit(teacher.propose, static_argnums=2)(jax.random.PRNGKey(5), (), 16)
    next_level = (lambda k: teacher.sample_level(k, ())) if new_level else None

    @jax.jit   # as the loop runs it: one program, not every operation's own
    def rollout(key, levels):
        trajectory, end = collect_on_tasks(key, env, _random_policy, None, (), levels, 64,
                                           next_level)
        return trajectory, end, student_metrics("student", episode_stats(trajectory))

    trajectory, end, metrics = rollout(jax.random.PRNGKey(6), levels)

    # The same numbers by hand: every episode that ended inside the rollout, in any slot.
    rewards, done, solved = (np.asarray(x) for x in (trajectory.rewards, trajectory.done,
                                                      trajectory.solved))
    returns, wins = [], []
    for b in range(16):
        running = 0.0
        for t in range(64):
            running += rewards[t, b]
            if done[t, b]:
                returns.append(running)
                wins.append(solved[t, b])
                running = 0.0
    assert float(metrics["student/episodes"]) == len(returns) > 16
    assert float(metrics["student/return"]) == pytest.approx(np.mean(returns), rel=1e-5)
    assert float(metrics["student/solve_rate"]) == pytest.approx(np.mean(wins), rel=1e-5)

    changed = np.any(np.asarray(end.state.level.wall_map != levels.wall_map), axis=(1, 2))
    if new_level:
        assert changed.mean() > 0.9                   # every slot finished an episode
    else:
        assert not changed.any()


# -- the difficulty criteria on hand-built episode statistics --------------------------------


def _scores(solve_rate, mean_return):
    solve_rate, mean_return = jnp.asarray(solve_rate), jnp.asarray(mean_return)
    stats = EpisodeStats(num_episodes=jnp.full(solve_rate.shape, 4), mean_return=mean_return,
                         max_return=mean_return, solve_rate=solve_rate)
    return TaskScores(protagonist=stats, antagonist=None, regret=jnp.zeros(solve_rate.shape))


# Five levels: solved every time and fast; solved every time but slowly; solved half the time;
# never solved; solved once in twenty.
SOLVE_RATES = [1.0, 1.0, 0.5, 0.0, 0.05]
MEAN_RETURNS = [0.95, 0.5, 0.3, 0.0, 0.04]


def test_success_criterion_rejects_always_solved_levels_and_return_criterion_only_short_ones():
    scores = _scores(SOLVE_RATES, MEAN_RETURNS)
    success = criterion(RejectConfig(), "on_policy", "success")(scores)
    by_return = criterion(RejectConfig(), "on_policy", "return")(scores)
    np.testing.assert_array_equal(success, [False, False, True, False, False])
    np.testing.assert_array_equal(by_return, [False, True, True, False, False])
    narrow = criterion(RejectConfig(success_min=0.6, success_max=1.0), "on_policy",
                       "success")(scores)
    np.testing.assert_array_equal(narrow, [True, True, False, False, False])


def test_dr_reject_uses_the_success_criterion_by_default():
    config = replace_nested(preset("paper", "dr"), {"zone": "reject",
                                                     "dr": {"new_level_per_episode": False}})
    assert config.criterion == "success"
    assert replace_nested(config, {"reject": {"criterion": "return"}}).criterion == "return"
    assert preset("paper", "paired").criterion == "regret"


def test_episode_success_rate_is_over_the_episodes_finished_on_the_level():
    # One level, ten steps: solved at t=2, cut at t=5, solved at t=8, running at the end.
    done = np.zeros((10, 1), bool)
    done[[2, 5, 8]] = True
    solved = np.zeros((10, 1), bool)
    solved[[2, 8]] = True
    rewards = np.where(solved, 0.9, 0.0)
    from zone.learners.rollout import Trajectory
    z = jnp.zeros((10, 1))
    trajectory = Trajectory(obs=z, resets=z.astype(bool), actions=z.astype(jnp.int32), log_probs=z,
                            values=z, rewards=jnp.asarray(rewards), done=jnp.asarray(done),
                            truncated=jnp.asarray(done & ~solved), solved=jnp.asarray(solved))
    stats = episode_stats(trajectory)
    assert float(stats.solve_rate[0]) == pytest.approx(2 / 3)
    assert int(stats.num_episodes[0]) == 3


def test_dr_reject_with_a_new_level_per_episode_is_refused_in_one_line():
    with pytest.raises(ValueError, match="no-new-level-per-episode") as err:
        replace_nested(preset("paper", "dr"), {"zone": "reject"})
    assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match="needs an antagonist"):
        replace_nested(preset("paper", "dr"), {"zone": "reject", "reject": {"criterion": "regret"},
                                               "dr": {"new_level_per_episode": False}})


# -- the criterion's rejection rate, logged for every variant ----------------------------------

TINY = {"maze": {"height": 5, "width": 5, "max_steps": 12}, "num_levels": 4,
        "student": {"lstm_size": 8}, "ppo": {"num_steps": 16, "epochs": 1},
        "paired": {"num_walls": 3, "noise_dim": 4, "net": {"conv_filters": 4, "lstm_size": 8,
                                                            "head_size": 8}},
        "dr": {"num_walls": 3}}


@pytest.mark.parametrize("algo,zone,new_level,logged", [
    ("paired", "none", False, True), ("paired", "reject", False, True),
    ("dr", "none", False, True), ("dr", "none", True, False)])
def test_rejection_rate_is_logged_for_every_variant_with_a_criterion(algo, zone, new_level, logged):
    config = replace_nested(TrainConfig(), {**TINY, "algo": algo, "zone": zone,
                                            "dr": {"num_walls": 3, "new_level_per_episode": new_level}})
    curriculum = build_curriculum(config)
    state = curriculum.init(jax.random.PRNGKey(0))
    new, metrics, _ = jax.jit(curriculum.update)(state)
    assert ("zone/rejection_rate" in metrics) == logged
    if logged:
        assert 0.0 <= float(metrics["zone/rejection_rate"]) <= 1.0
    # Without REJECT the protagonist trains on every task whatever the criterion says.
    if zone == "none":
        assert float(metrics["zone/student_trained"]) == 1.0
        assert not np.isnan(float(metrics["ppo/loss"]))
