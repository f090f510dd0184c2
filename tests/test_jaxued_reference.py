"""zone against JaxUED's maze code, piece by piece (issue 31): what its scripts do, read from
its code (``experiments/reference/jaxued-settings.md``), checked against jaxued itself where
the PyPI release runs on this jax."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from tiers import sampled

from zone.envs.maze.env import Observation
from zone.nets.maze import StudentConfig, make_student
from zone.teachers.dr import DomainRandomisation, DRConfig, free_cells_level

jaxued_util = pytest.importorskip("jaxued.environments.maze.util")

# JaxUED's maze scripts at 0f8f128, setting by setting (experiments/reference/jaxued-settings.md
# has the reading; ``dr:N`` is examples/maze_dr.py line N, ``plr:N`` examples/maze_plr.py): where
# the script holds it, the argument or code and its value, and the field of zone's ``jaxued``
# preset that holds it with zone's value for it.
EVAL_MAZES = ("SixteenRooms", "SixteenRooms2", "Labyrinth", "LabyrinthFlipped", "Labyrinth2",
              "StandardMaze", "StandardMaze2", "StandardMaze3")
BOTH_SCRIPTS = [
    ("dr:610 plr:837", "seed", 0, "seed", 0),
    ("dr:633 plr:860", "lr", 1e-4, "ppo.learning_rate", 1e-4),
    ("dr:415-421 plr:478-484", "linear_schedule (Adam's lr)", "linear", "ppo.lr_schedule", "linear"),
    ("dr:433 plr:495", "adam eps", 1e-5, "ppo.adam_eps", 1e-5),
    ("dr:634 plr:861", "max_grad_norm", 0.5, "ppo.max_grad_norm", 0.5),
    ("dr:636 plr:863", "num_updates", 30_000, "rounds", 30_000),
    ("dr:638 plr:865", "num_steps", 256, "ppo.num_steps", 256),
    ("dr:639 plr:866", "num_train_envs", 32, "num_levels", 32),
    ("dr:640 plr:867", "num_minibatches", 1, "ppo.minibatches", 1),
    ("dr:641 plr:868", "gamma", 0.995, "ppo.gamma", 0.995),
    ("dr:642 plr:869", "epoch_ppo", 5, "ppo.epochs", 5),
    ("dr:643 plr:870", "clip_eps", 0.2, "ppo.clip_eps", 0.2),
    ("dr:246-247 plr:258-259", "value loss clipped with clip_eps", True, "ppo.clip_value", True),
    ("dr:644 plr:871", "gae_lambda", 0.98, "ppo.gae_lambda", 0.98),
    ("dr:645 plr:872", "entropy_coeff", 1e-3, "ppo.entropy_coef", 1e-3),
    ("dr:646 plr:873", "critic_coeff", 0.5, "ppo.value_coef", 0.5),
    ("dr:243 plr:255", "advantages normalised", True, "ppo.normalize_advantages", True),
    ("env.py:167-170", "the time limit is a terminal", False, "ppo.bootstrap_time_limits", False),
    ("dr:130-133 plr:142-145", "last_value bootstraps the rollout's end", True,
     "ppo.bootstrap_rollout_end", True),
    ("dr:650 plr:891", "n_walls", 25, "dr.num_walls", 25),
    ("util.py:10-45", "make_level_generator", "walls, then agent and goal on free cells",
     "dr.placement", "free-cells"),
    ("dr:405 plr:456", "13 x 13 interior", 13, "maze.height", 13),
    ("dr:405 plr:456", "13 x 13 interior", 13, "maze.width", 13),
    ("dr:648 plr:889", "agent_view_size", 5, "maze.view_size", 5),
    ("env.py:77", "max_steps_in_episode", 250, "maze.max_steps", 250),
    ("dr:289-291", "nn.Conv(16, 3x3, VALID)", 16, "student.conv_filters", 16),
    ("dr:293-294", "direction Dense(5)", 5, "student.direction_embedding", 5),
    ("dr:298", "OptimizedLSTMCell(256)", 256, "student.lstm_size", 256),
    ("dr:300-307", "heads Dense(32)", 32, "student.head_size", 32),
    ("dr:289-313", "flax initialisers, orthogonal(2.0) heads", "jaxued", "student.init", "jaxued"),
    ("dr:300-307", "nn.relu in the heads", "relu", "student.head_activation", "relu"),
    ("dr:619 plr:846", "eval_freq", 250, "eval.every", 250),
    ("dr:620 plr:847", "eval_num_attempts", 10, "eval.episodes", 10),
    ("dr:621-630 plr:848-857", "eval_levels", EVAL_MAZES, "eval.mazes", EVAL_MAZES),
    ("dr:518-520", "eval episodes of max_steps_in_episode", 250, "eval.max_steps", 250),
    ("level.py prefabs", "eval from the prefab's own direction", "fixed", "eval.start_direction",
     "maze"),
    ("dr:168", "eval actions pi.sample", "sampled", "eval.greedy", False),
]
DR_SCRIPT = [
    ("dr:407-409", "AutoResetWrapper(sample_random_level)", True, "dr.new_level_per_episode",
     True),
    ("dr:461-498", "last_env_state, last_obs, last_hstate carried", True,
     "dr.continue_episodes", True),
]
PLR_SCRIPT = [
    ("plr:875", "score_function", "MaxMC", "plr.score", "maxmc"),
    ("plr:877", "level_buffer_capacity", 4000, "plr.capacity", 4000),
    ("plr:878", "replay_prob", 0.8, "plr.replay_prob", 0.8),
    ("plr:879", "staleness_coeff", 0.3, "plr.staleness_coef", 0.3),
    ("plr:880", "temperature", 0.3, "plr.temperature", 0.3),
    ("plr:882", "minimum_fill_ratio", 0.5, "plr.min_fill", 0.5),
    ("plr:884", "buffer_duplicate_check", True, "plr.duplicate_check", True),
    ("plr:887", "num_edits", 5, "plr.num_edits", 5),
]
# The script and the algorithm zone names for each of JaxUED's runs compared (issue 31):
# maze_plr.py's default is Robust PLR (exploratory_grad_updates False, plr:876), --use_accel
# ACCEL (plr:886).
RUNS = {"dr": DR_SCRIPT, "robust-plr": PLR_SCRIPT, "accel": PLR_SCRIPT}


@pytest.mark.parametrize("algo, where, argument, value, field, expected", [
    (algo, *row) for algo, own in RUNS.items() for row in BOTH_SCRIPTS + own],
    ids=lambda x: x if isinstance(x, str) and " " not in x else None)
def test_the_jaxued_preset_is_the_scripts_configuration(algo, where, argument, value, field,
                                                       expected):
    from zone.run.config import preset
    from zone.run.validate import field_at
    assert field_at(preset("jaxued", algo), field) == expected, f"{argument}={value!r} at {where}"


def test_the_jaxued_preset_builds_the_scripts_loops():
    """What the settings add up to: DR's episodes run on with a new level after each; the
    replay teachers replay their levels within a rollout (plr:460, AutoReplayWrapper), Robust
    PLR and ACCEL never training on new levels; the run is 30,000 updates of 8,192 steps."""
    from zone.run.config import preset
    from zone.run.train import build_curriculum, updates_for
    dr = build_curriculum(preset("jaxued", "dr"))
    assert dr.continue_episodes and dr.new_level_per_episode
    for algo in ("robust-plr", "accel"):
        config = preset("jaxued", algo)
        curriculum = build_curriculum(config)
        assert not curriculum.new_level_per_episode and not curriculum.continue_episodes
        assert curriculum.teacher.robust
        assert updates_for(config) == 30_000 and curriculum.steps_per_update == 32 * 256
    with pytest.raises(ValueError, match="--preset jaxued is written for --algo dr, plr"):
        preset("jaxued", "paired")


def same_level(ours, theirs) -> bool:
    return (np.array_equal(np.asarray(ours.wall_map), np.asarray(theirs.wall_map))
            and np.array_equal(np.asarray(ours.agent_pos), np.asarray(theirs.agent_pos, np.int64))
            and np.array_equal(np.asarray(ours.goal_pos), np.asarray(theirs.goal_pos, np.int64))
            and int(ours.agent_dir) == int(theirs.agent_dir))


@pytest.mark.parametrize("height, width, walls",
                         sampled([(13, 13, 25), (5, 5, 3), (6, 4, 0), (4, 7, 26)], 2))
def test_free_cells_levels_are_jaxueds_generator_key_for_key(height, width, walls):
    theirs = jax.jit(jaxued_util.make_level_generator(height, width, walls))
    ours = jax.jit(lambda key: free_cells_level(key, height, width, walls))
    keys = jax.random.split(jax.random.PRNGKey(31), 40)
    for key in keys:
        level, reference = ours(key), theirs(key)
        assert same_level(level, reference)
        level.validate()
    # The rule: walls are never cleared, the agent and the goal stand on different free cells,
    # and a cell drawn twice leaves fewer walls than asked for.
    counts = [int(np.asarray(ours(key).wall_map).sum()) for key in keys]
    assert max(counts) <= walls and (walls < 2 or min(counts) < walls)


def test_dr_draws_its_levels_by_the_placement_it_is_given():
    key = jax.random.PRNGKey(5)
    scattered = DomainRandomisation(13, 13, DRConfig(placement="free-cells"))
    level = scattered.sample_level(key, ())
    assert same_level(level, jaxued_util.make_level_generator(13, 13, 25)(key))
    # The default stays ucl-dark's editor: another level from the same key.
    assert not same_level(DomainRandomisation(13, 13).sample_level(key, ()), level)


def student_params(config: StudentConfig, key=jax.random.PRNGKey(1)):
    net = make_student(config)
    obs = Observation(image=jnp.zeros((1, 1, 5, 5, 3), jnp.uint8),
                      agent_dir=jnp.zeros((1, 1), jnp.int32))
    return net, net.init(key, obs, jnp.ones((1, 1), bool))["params"]


def singular_values(kernel) -> np.ndarray:
    return np.linalg.svd(np.asarray(kernel, np.float64), compute_uv=False)


def test_the_jaxued_initialisers_are_its_actor_critics_layer_by_layer():
    """JaxUED's maze ActorCritic (examples/maze_dr.py): Conv and the LSTM cell with flax's
    defaults, the direction Dense orthogonal sqrt(2), heads orthogonal 2.0 then 0.01 / 1.0, every
    bias zero; the same parameter shapes as the default network (a checkpoint's layout)."""
    net, params = student_params(StudentConfig(init="jaxued", head_activation="relu"))
    _, default = student_params(StudentConfig())
    assert (jax.tree_util.tree_map(np.shape, params) == jax.tree_util.tree_map(np.shape, default))
    lecun = lambda shape: np.asarray(nn.initializers.lecun_normal()(jax.random.PRNGKey(0), shape))
    for kernel, fan_in in ((params["conv"]["kernel"], 3 * 3 * 3),
                           (params["core"]["lstm_in"]["kernel"], 144 + 5)):
        kernel = np.asarray(kernel)
        assert kernel.std() == pytest.approx(fan_in ** -0.5, rel=0.1)
        # flax's truncated normal: cut at 2 of its own deviations, each 1/0.8796 of the target
        bound = 2 * fan_in ** -0.5 / 0.87962566
        assert np.abs(kernel).max() <= bound * 1.0001 and np.abs(lecun(kernel.shape)).max() > 0.9 * bound
    hidden = params["core"]["lstm_hh"].shape[0]
    for gate in range(4):
        block = params["core"]["lstm_hh"][:, gate * hidden:(gate + 1) * hidden]
        np.testing.assert_allclose(singular_values(block), 1.0, rtol=1e-4)
    np.testing.assert_allclose(singular_values(params["direction"]["kernel"]), 2 ** 0.5, rtol=1e-5)
    for name, gain in {"actor_hidden": 2.0, "critic_hidden": 2.0, "actor_out": 0.01,
                       "critic_out": 1.0}.items():
        np.testing.assert_allclose(singular_values(params["core"][name]["kernel"]), gain, rtol=1e-4)
    biases = [v for path, v in jax.tree_util.tree_leaves_with_path(params)
              if path[-1].key == "bias"]
    assert len(biases) == 7 and not any(np.any(np.asarray(b)) for b in biases)


@pytest.mark.parametrize("activation", ["relu", "tanh"])
def test_the_heads_apply_the_activation_they_are_given(activation):
    net, params = student_params(StudentConfig(lstm_size=16, head_activation=activation))
    key = jax.random.PRNGKey(2)
    obs = Observation(image=jax.random.randint(key, (3, 2, 5, 5, 3), 0, 11).astype(jnp.uint8),
                      agent_dir=jax.random.randint(key, (3, 2), 0, 4))
    (policy, values, _), state = net.apply(
        {"params": params}, obs, jnp.zeros((3, 2), bool).at[0].set(True),
        capture_intermediates=True, mutable=["intermediates"])
    core = state["intermediates"]["core"]
    act = {"relu": lambda x: np.maximum(x, 0.0), "tanh": np.tanh}[activation]
    outputs = {}
    for hidden, out in (("actor_hidden", "actor_out"), ("critic_hidden", "critic_out")):
        pre = np.asarray(core[hidden]["__call__"][0], np.float64)
        assert (pre < 0).any()                       # the activation has something to act on
        layer = params["core"][out]
        outputs[out] = act(pre) @ np.asarray(layer["kernel"]) + np.asarray(layer["bias"])
    logits = outputs["actor_out"]
    probs = np.exp(logits - logits.max(-1, keepdims=True))
    np.testing.assert_allclose(np.asarray(policy.probs).reshape(probs.shape),
                               probs / probs.sum(-1, keepdims=True), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(np.asarray(values).reshape(-1), outputs["critic_out"][:, 0],
                               rtol=1e-5, atol=1e-6)


# -- DR's episodes carried across updates (JaxUED's maze_dr.py) ----------------------------------


def small_student_and_levels(batch: int):
    from zone.envs.maze.env import Maze
    net = make_student(StudentConfig(lstm_size=16))
    world = Maze(max_steps=12, view_size=5)
    levels, _ = DomainRandomisation(5, 5, DRConfig(num_walls=3)).propose(
        jax.random.PRNGKey(3), (), batch)
    obs = jax.tree_util.tree_map(lambda x: x[None, :1], jax.vmap(world.reset_to_level)(
        jax.random.split(jax.random.PRNGKey(4), batch), levels)[0])
    params = net.init(jax.random.PRNGKey(5), obs, jnp.ones((1, 1), bool))
    return net, world, levels, params


def test_a_continued_rollout_is_the_rest_of_one_long_rollout():
    """Two rollouts of 10 steps, the second continuing the first, are one rollout of 20: the
    same observations, resets, rewards and ends, and the same carry after them (a greedy policy
    and the maze's deterministic steps take the step keys out of it)."""
    import distrax
    from zone.learners import rollout

    net, world, levels, params = small_student_and_levels(4)

    def greedy(variables, obs, resets, carry):
        policy, values, carry = net.apply(variables, obs, resets, carry)
        chosen = jax.nn.one_hot(policy.mode(), policy.logits.shape[-1]) > 0
        return distrax.Categorical(logits=jnp.where(chosen, 0.0, -1e9)), values, carry

    play = lambda key, n, start=None: (
        rollout.collect_on_tasks(key, world, greedy, params, net.initial_carry(4), levels, n)
        if start is None else rollout.continue_on_tasks(key, world, greedy, params, start, n))
    whole, whole_end = play(jax.random.PRNGKey(0), 20)
    first, first_end = play(jax.random.PRNGKey(0), 10)
    second, second_end = play(jax.random.PRNGKey(1), 10, first_end)
    assert not bool(first_end.resets.all())                      # some episodes run on
    for name in ("resets", "rewards", "done", "actions"):
        joined = np.concatenate([np.asarray(getattr(first, name)), np.asarray(getattr(second, name))])
        np.testing.assert_array_equal(joined, np.asarray(getattr(whole, name)), err_msg=name)
    np.testing.assert_array_equal(np.asarray(second.obs.image), np.asarray(whole.obs.image)[10:])
    for a, b in zip(jax.tree_util.tree_leaves(second_end.carry),
                    jax.tree_util.tree_leaves(whole_end.carry)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-6)


def test_ppo_replays_a_continued_rollout_from_its_carried_state():
    """The stored log-probabilities of a continued rollout are the policy's from the carried
    LSTM state: PPO replaying from that state finds a ratio of 1 on every step; replaying from
    zeros, as a fresh rollout's update does, it does not."""
    from zone.learners import ppo, rollout

    net, world, levels, params = small_student_and_levels(4)
    # A sharper policy than the near-uniform first one, so that the carry shows in its choices.
    params = jax.tree_util.tree_map_with_path(
        lambda path, x: x * 300.0 if "actor_out" in jax.tree_util.keystr(path) else x, params)
    _, start = rollout.collect_on_tasks(jax.random.PRNGKey(0), world, net.apply, params,
                                        net.initial_carry(4), levels, 7)
    trajectory, end = rollout.continue_on_tasks(jax.random.PRNGKey(1), world, net.apply, params,
                                                start, 9)
    config = ppo.PPOConfig()
    carried = ppo.loss_terms(params, net.apply, ppo.make_batch(trajectory, end, config,
                                                               start.carry), config)
    zeroed = ppo.loss_terms(params, net.apply, ppo.make_batch(trajectory, end, config), config)
    np.testing.assert_allclose(np.asarray(carried["approx_kl"]), 0.0, atol=1e-6)
    assert float(np.abs(np.asarray(zeroed["approx_kl"])).max()) > 1e-4


# The linear schedule applies to every PPO learner; PAIRED's case (both students and its teacher
# annealed) runs the same optimiser state through a checkpoint, so it waits for `-m slow`.
RESUMED_WITH_THE_SCHEDULE = {
    "dr-continuing": ("dr", {"dr": {"continue_episodes": True}, "ppo": {"lr_schedule": "linear"}}),
    "paired-linear": ("paired", {"ppo": {"lr_schedule": "linear"},
                                 "paired": {"ppo": {"lr_schedule": "linear"}}}),
}


@pytest.mark.parametrize("case", [
    "dr-continuing", pytest.param("paired-linear", marks=pytest.mark.slow)])
def test_a_run_that_continues_its_episodes_resumes_to_the_same_numbers(tmp_path, case):
    """JaxUED's DR through the trainer: episodes carried across updates and the learning rate
    annealed over the run's own length, stopped after 2 of 4 updates (as SIGTERM stops it) and
    resumed to the numbers of the run never stopped; and PAIRED with every learner annealed."""
    from variants import Variant, rows_of, tiny
    from zone.run.train import RunInterrupted, Trainer

    class StopAfterTwo:
        signal_number = 15

        def __init__(self, trainer):
            self.trainer = trainer

        @property
        def signal_name(self):
            return "SIGTERM" if int(self.trainer.state.update) >= 2 else None

    algo, changes = RESUMED_WITH_THE_SCHEDULE[case]
    config = tiny(Variant(algo, "maze", "none"), 4, **changes)
    whole = Trainer(config, tmp_path / "whole", progress=False)
    assert whole.curriculum.learner.config.anneal_updates == 4
    if algo == "paired":
        assert whole.curriculum.teacher.config.ppo.anneal_updates == 4
    whole.run()
    if case == "dr-continuing":
        assert int(np.asarray(whole.state.episodes.state.time).max()) > 0   # carried mid-episode
    stopped = Trainer(config, tmp_path / "stopped", progress=False)
    with pytest.raises(RunInterrupted):
        stopped._train(StopAfterTwo(stopped))
    stopped.close()
    resumed = Trainer(config, tmp_path / "stopped", resume=True, progress=False)
    assert resumed.start_update == 2
    resumed.run()
    assert rows_of(tmp_path / "stopped") == rows_of(tmp_path / "whole")


def test_continuing_episodes_is_refused_where_it_has_no_meaning():
    from zone.run.config import TrainConfig, replace_nested

    for changes in ({"algo": "paired"}, {"algo": "plr"},
                    {"dr": {"continue_episodes": True, "new_level_per_episode": False}}):
        with pytest.raises(ValueError, match="--dr.continue-episodes"):
            replace_nested(TrainConfig(), {"dr": {"continue_episodes": True}, **changes}
                           if "dr" not in changes else changes)
    # GRAD's per-task norms replay a task from its episode's start, which continuing episodes
    # do not keep: the diagnostics are refused rather than computed on another batch.
    with pytest.raises(ValueError, match="--grad.log-norms on"):
        replace_nested(TrainConfig(), {"dr": {"continue_episodes": True},
                                       "grad": {"log_norms": "on"}})
    assert not replace_nested(TrainConfig(), {"dr": {"continue_episodes": True}}).logs_grad_norms


def test_the_linear_schedule_is_refused_where_an_update_holds_several_ppo_updates():
    from zone.run.config import preset, replace_nested

    goals = preset("paper", "goalgan", "point-umaze")
    with pytest.raises(ValueError, match="--ppo.lr-schedule linear"):
        replace_nested(goals, {"goals": {"learner": "ppo"}, "ppo": {"lr_schedule": "linear"}})
    assert replace_nested(goals, {"goals": {"learner": "ppo"}}).ppo.lr_schedule == "constant"
