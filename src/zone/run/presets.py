"""The presets' settings, as data: what the reference implementations run (ucl-dark/paired, JaxUED,
SFL's code, rllab-curriculum, CuSP), each with where it was read, and what the ``cpu`` preset
changes for two cores. ``zone.run.config.preset`` applies them: the reference's settings for the
algorithm and the world, then the preset's own (a later one wins)."""

from __future__ import annotations

from zone.envs.catalog import GOAL_DOMAINS

GOALGAN_OUTER_ITERATIONS = 299

# ucl-dark/paired's per-algorithm settings (its train_scripts/configs/minigrid/*.json), which the
# paper preset adds to the defaults: its DR config trains the students with entropy 0.1, its
# PAIRED config with 0 (the default).
# JaxUED's maze_plr.py trains PLR, Robust PLR and ACCEL's students with GAE lambda 0.98 and
# entropy 1e-3, and bootstraps an episode still running at the rollout's end.
JAXUED_PLR_PPO = {"ppo": {"gae_lambda": 0.98, "entropy_coef": 1e-3, "bootstrap_rollout_end": True}}
REFERENCE_ALGO_SETTINGS: dict[str, dict] = {
    "dr": {"ppo": {"entropy_coef": 0.1}},
    "plr": JAXUED_PLR_PPO,
    "robust-plr": JAXUED_PLR_PPO,
    "accel": JAXUED_PLR_PPO,
    # SFL's maze run (minigrid-sfl.yaml with ippo-minigrid.yaml): 256 levels per update, 60
    # random walls, PPO with 4 epochs of 4 minibatches, clip 0.04, gamma 0.99, lr 2.5e-4, an
    # LSTM of 512, no entropy bonus.
    "sfl": {"num_levels": 256, "dr": {"num_walls": 60}, "student": {"lstm_size": 512},
            "ppo": {"learning_rate": 2.5e-4, "epochs": 4, "minibatches": 4, "clip_eps": 0.04,
                    "gamma": 0.99, "gae_lambda": 0.95, "entropy_coef": 0.0}},
    # rllab-curriculum's point-maze Goal GAN (maze_gan.py): 300 GAN iterations per outer
    # iteration and for pretraining, and range(1, outer_iters = 300): 299 outer iterations of
    # 5 x 20,000 training steps plus 10,000 on-policy states, 110,000 student steps each.
    # Coverage is evaluated every 5 of them (the reference: every one; evaluation trains nothing).
    "goalgan": {"world": "point-umaze", "gan": {"gan_iterations": 300},
                "total_steps": GOALGAN_OUTER_ITERATIONS * 110_000,
                "eval": {"every": 5}, "checkpoint_every": 10, "images_every": 100},
}

# rllab-curriculum's ant experiments: goal_ant/ant_gan.py (free) and maze_ant/maze_ant_gan.py,
# both 250 GAN iterations, batches of 100,000 steps, the std learned, labels from 3 extra
# rollouts per goal after training (n_traj 3, good when 0.1 < s < 0.9: the maze's min and max
# reward settings never reach the labeller), coverage over 3 rollouts per grid goal.
# The free Ant: noise 0.3 on generated goals, no on-policy states, the Gaussian MLP baseline,
# range(1, 1000) outer iterations; the maze Ant: noise 0.5, 10,000 on-policy states, the linear
# baseline, range(1, 500). Steps per outer iteration: 5 x 100,000 training, 300 x 3 x 500
# labelling, and the maze's 10,000 on-policy states.
ANT_STUDENT = {"batch_steps": 100_000, "learn_std": True, "labels": "rollouts",
               "label_episodes": 3, "eval_episodes": 3}
ANT_LABEL_STEPS = (200 + 100) * 3 * 500  # (new + buffer goals) x rollouts x horizon
REFERENCE_WORLD_SETTINGS: dict[str, dict] = {
    "ant": {"goals": {**ANT_STUDENT, "on_policy_states": 0, "baseline": "mlp"},
            "gan": {"gan_iterations": 250, "goal_noise": 0.3},
            "total_steps": 999 * (5 * 100_000 + ANT_LABEL_STEPS),
            "eval": {"every": 10}, "checkpoint_every": 5, "images_every": 100},
    "ant-maze": {"goals": {**ANT_STUDENT, "on_policy_states": 10_000, "baseline": "linear"},
                 "gan": {"gan_iterations": 250, "goal_noise": 0.5},
                 "total_steps": 499 * (5 * 100_000 + ANT_LABEL_STEPS + 10_000),
                 "eval": {"every": 10}, "checkpoint_every": 5, "images_every": 100},
}

# CuSP's runs on its goal domains (config/train.yaml): one goal per round, 10,000 rounds
# (num_steps), evaluation every 10 rounds (eval_every), checkpoints every 100 (save_every).
# GRAD multiplies there: the paper's form for dense rewards, whose regret is often negative and
# small beside the gradient norm (its Section 4).
DOMAIN_REFERENCE = {"num_levels": 1, "rounds": 10_000, "eval": {"every": 10},
                    "checkpoint_every": 100, "images_every": 100, "grad": {"mode": "multiply"}}
REFERENCE_WORLD_SETTINGS.update({name: DOMAIN_REFERENCE for name in GOAL_DOMAINS})

# JaxUED's maze scripts (DramaCow/jaxued at 0f8f128, examples/maze_dr.py and maze_plr.py, read
# setting by setting in experiments/reference/jaxued-settings.md): 32 levels x 256 steps, Adam
# 1e-4 annealed linearly to 0 over 30,000 updates, GAE lambda 0.98, entropy 1e-3, the rollout's
# end bootstrapped; its ActorCritic's initialisers and ReLU heads; levels from its generator
# (walls with replacement, then the agent and the goal on free cells); evaluation every 250
# updates on its eight mazes, 10 attempts each from the maze's own start direction, 250 steps.
JAXUED_EVAL_MAZES = ("SixteenRooms", "SixteenRooms2", "Labyrinth", "LabyrinthFlipped",
                     "Labyrinth2", "StandardMaze", "StandardMaze2", "StandardMaze3")
JAXUED = {
    "num_levels": 32,
    "rounds": 30_000,
    "dr": {"placement": "free-cells"},
    "student": {"init": "jaxued", "head_activation": "relu"},
    "ppo": {"learning_rate": 1e-4, "lr_schedule": "linear", "gae_lambda": 0.98,
            "entropy_coef": 1e-3, "bootstrap_rollout_end": True},
    "eval": {"mazes": JAXUED_EVAL_MAZES, "episodes": 10, "every": 250,
             "start_direction": "maze", "max_steps": 250},
}
# The algorithms each preset is written for, where it is not every one (a preset read from one
# reference's scripts says nothing of the algorithms they lack).
PRESET_ALGOS: dict[str, tuple[str, ...]] = {"jaxued": ("dr", "plr", "robust-plr", "accel")}

PRESETS: dict[str, dict] = {
    "paper": {},
    "jaxued": JAXUED,
    # The paper's world (15x15 mazes, 25 random walls, 250-step episodes) with a student small
    # enough for 2 CPU cores: LSTM 64 instead of 256, 16 levels per update instead of 32, 3x the
    # learning rate and a little entropy; 5M steps; evaluation on five held-out mazes. PAIRED's
    # teacher gets 16 conv filters and an LSTM of 64 (1.1M weights instead of 22M) and the
    # same learning rate.
    "cpu": {
        "total_steps": 5_000_000,
        "num_levels": 16,
        "student": {"lstm_size": 64},
        "ppo": {"learning_rate": 3e-4, "entropy_coef": 0.01},
        "paired": {"net": {"conv_filters": 16, "lstm_size": 64}, "ppo": {"learning_rate": 3e-4}},
        "eval": {"mazes": ("SixteenRooms", "Labyrinth", "Maze", "MediumMaze", "FourRooms"),
                 "episodes": 50, "every": 50},
        "checkpoint_every": 50,
        "images_every": 50,
    },
}


# What a preset changes for one algorithm beyond its own settings (which are the maze's).
# SFL on two cores: the cpu preset's student and levels (its own reference settings are for 256
# levels and an LSTM of 512), 512 candidates of 512 steps scored every 25 updates, 64 kept.
SFL_CPU = {"num_levels": 16, "dr": {"num_walls": 25}, "student": {"lstm_size": 64},
           "ppo": {"epochs": 5, "minibatches": 1, "clip_eps": 0.2, "gamma": 0.995},
           "sfl": {"candidates": 512, "batch_size": 256, "rollout_steps": 512,
                   "buffer_size": 64, "refresh_every": 25}}
# PLR, Robust PLR and ACCEL on two cores: a buffer of 1,000 levels (the reference's 4,000 takes
# 125 updates of 16 new levels to reach its minimum fill, a tenth of the cpu preset's run, in
# which Robust PLR trains nothing).
PLR_CPU = {"plr": {"capacity": 1000}}
PRESET_ALGO_SETTINGS: dict[tuple[str, str], dict] = {
    # JaxUED's DR runs its episodes on across updates (maze_dr.py keeps the env state, obs and
    # LSTM state from one update to the next).
    ("jaxued", "dr"): {"dr": {"continue_episodes": True}},
    ("cpu", "sfl"): SFL_CPU,
    ("cpu", "plr"): PLR_CPU,
    ("cpu", "robust-plr"): PLR_CPU,
    ("cpu", "accel"): PLR_CPU,
    # The paper's point U-maze run cut to 60 outer iterations (6.6M steps), coverage every 5.
    ("cpu", "goalgan"): {"total_steps": 60 * 110_000, "eval": {"every": 5},
                         "checkpoint_every": 10, "images_every": 20},
}

# What a preset changes for one world beyond the reference's settings for it: the ants at a size
# that runs on two cores in minutes (batches of 20,000 steps, 10 outer iterations), a smoke-scale
# run rather than a learning result.
# The goal domains on two cores: SAC 2 x 256 with batch 256 (the reference: 2 x 1024, 1024) and a
# learning rate of 1e-3 everywhere (1e-4: after 50 rounds of 8 goals the point mass's policy had
# not left its initial entropy), 2,000 seed steps, a replay buffer of 1M; the teacher 2 x 256 at
# batch 256 (its learning rate the reference's); 8 goals per round and 200-step episodes (test
# goals take 123-148 steps from rest); Goal GAN's list of 64 goals (24 new and 12 old per
# retraining, every 40 rounds, 100 GAN iterations, pretrained on 10,000 states).
DOMAIN_CPU = {"num_levels": 8, "domains": {"horizon": 200, "gan_retrain_every": 40,
                                           "gan_pretrain_states": 10_000},
              "sac": {"hidden": (256, 256), "batch_size": 256, "actor_lr": 1e-3,
                      "critic_lr": 1e-3, "alpha_lr": 1e-3, "replay_capacity": 1_000_000,
                      "num_seed_steps": 2000},
              "goal_teacher": {"sac": {"hidden": (256, 256), "batch_size": 256}},
              "domain_gan": {"gan_iterations": 100, "first_goals": 64, "new_goals": 24,
                             "old_goals": 12, "fifo_size": 64},
              "eval": {"every": 10}, "checkpoint_every": 10, "images_every": 20}
# Rounds: the point mass long enough to learn its box; the MuJoCo domains smoke-scale.
DOMAIN_CPU_ROUNDS = {"point-mass": 60, "walker": 20, "reach": 20, "toss": 20}

PRESET_WORLD_SETTINGS: dict[tuple[str, str], dict] = {
    ("cpu", "ant"): {"goals": {"batch_steps": 20_000},
                     "total_steps": 10 * (5 * 20_000 + ANT_LABEL_STEPS),
                     "eval": {"every": 5}, "checkpoint_every": 1, "images_every": 5},
    ("cpu", "ant-maze"): {"goals": {"batch_steps": 20_000},
                          "total_steps": 10 * (5 * 20_000 + ANT_LABEL_STEPS + 10_000),
                          "eval": {"every": 5}, "checkpoint_every": 1, "images_every": 5},
    **{("cpu", name): {**DOMAIN_CPU, "rounds": rounds} for name, rounds in DOMAIN_CPU_ROUNDS.items()},
}
