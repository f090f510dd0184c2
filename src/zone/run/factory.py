"""From a config to the pieces of its run: the world, the teacher (``zone.teachers.registry``),
the students' network and learner, ZONE's settings, and the loop of ``zone.curricula`` that binds
them. One builder per kind of loop; ``zone.run.loops`` holds the table that picks one."""

from __future__ import annotations

from zone import zpd
from zone.run.config import TrainConfig
from zone.teachers.registry import entry as teacher_entry


def zone_settings(config: TrainConfig) -> zpd.ZoneSettings:
    """The ZONE techniques a run applies, the same fields for every loop: REJECT's criterion
    for the run's kind of loop (``zpd.criterion``, evaluated REJECT or not where the loop logs
    its rejection rate), REJECT's flags, and GRAD's combination (the teacher's own where it
    fixes one, as GRAD-only does, else ``--grad.mode``)."""
    reject, name = config.reject, config.criterion
    grad_mode = None
    if config.uses_grad:
        grad_mode = teacher_entry(config.algo).grad_mode or config.grad.mode
    return zpd.ZoneSettings(
        criterion=zpd.criterion(reject, config.loop, name) if name else None,
        reject=config.uses_reject, train_when_all_rejected=reject.train_when_all_rejected,
        filter_antagonist=reject.filter_antagonist, filter_teacher=reject.filter_teacher,
        grad_mode=grad_mode, grad_weight=config.grad.weight, grad_signal=config.grad.signal,
        grad_norms=config.logs_grad_norms)


# -- the worlds ---------------------------------------------------------------------------------


def maze_world(config: TrainConfig, max_steps: int | None = None):
    """The world of a config of the maze's family, with its episode limit unless
    ``max_steps``: the maze (``zone.envs.maze.Maze``), or a world of one's own registered in
    ``zone.envs.catalog``."""
    from zone.envs import catalog
    from zone.envs.maze.env import Maze
    max_steps = max_steps or config.maze.max_steps
    if config.world in catalog.MAZE_BUILDERS:
        return catalog.MAZE_BUILDERS[config.world](config, max_steps)
    return Maze(max_steps=max_steps, view_size=config.maze.view_size)


def goal_world(config: TrainConfig, max_steps: int | None = None):
    """The world of a goal-world config (``zone.envs.goals.worlds``), with episodes of its
    horizon unless ``max_steps``."""
    from zone.envs.goals import worlds
    return worlds.make(config.world, max_steps, backend=config.goals.backend,
                       wall_contacts=config.goals.wall_contacts)


def domain_world(config: TrainConfig):
    """The goal domain of a domain config (``zone.envs.domains.worlds``)."""
    from zone.envs.domains import worlds
    return worlds.make(config.world, config.domains.horizon, config.domains.backend)


def student_baseline(config: TrainConfig, world):
    """TRPO's baseline for a goal world's student (``GoalsConfig.baseline``)."""
    obs_dim = world.observation_space.shape[0]
    if config.goals.baseline == "mlp":
        from zone.learners.mlp_baseline import GaussianMLPBaseline
        return GaussianMLPBaseline(obs_dim)
    from zone.learners.baselines import LinearBaseline
    return LinearBaseline(obs_dim)


# -- one builder per kind of loop ---------------------------------------------------------------


def build_on_policy(config: TrainConfig):
    """The maze's loop (``zone.curricula.on_policy.Curriculum``): the registry's teacher, PPO
    students (an antagonist beside the protagonist where the teacher needs one)."""
    from zone.curricula.on_policy import Curriculum
    from zone.nets.maze import make_student

    teacher_info = teacher_entry(config.algo)
    teacher = teacher_info.build(config)
    return Curriculum(maze_world(config), teacher, make_student(config.student), config.ppo,
                      config.num_levels, antagonist=teacher_info.antagonist,
                      zone=zone_settings(config), clip_regret=config.paired.clip_regret,
                      new_level_per_episode=getattr(teacher, "new_level_per_episode", False),
                      continue_episodes=getattr(teacher, "continue_episodes", False))


def build_goal_lists(config: TrainConfig):
    """Goal GAN's outer loop on a goal world (``zone.curricula.goal_lists``), with a TRPO (or
    PPO) student."""
    from zone.curricula.goal_lists import GoalListCurriculum, GoalListSettings
    from zone.learners.ppo import PPOLearner
    from zone.learners.trpo import TRPOLearner
    from zone.nets.mlp import GaussianMLPPolicy

    goals = config.goals
    world = goal_world(config, goals.horizon)
    uses_ppo = goals.learner == "ppo"
    net = GaussianMLPPolicy(world.action_space.shape[0], learn_std=goals.learn_std,
                            critic=uses_ppo)
    learner = (PPOLearner(net.apply, config.ppo) if uses_ppo
               else TRPOLearner(net.apply, config.trpo, student_baseline(config, world)))
    settings = GoalListSettings(
        student_iterations=goals.student_iterations, labels=goals.labels,
        label_episodes=goals.label_episodes, score_episodes=goals.score_episodes,
        only_feasible=goals.only_feasible, pretrain_states=goals.pretrain_states,
        on_policy_states=goals.on_policy_states)
    num_envs = max(1, goals.batch_steps // world.max_steps)
    return GoalListCurriculum(world, teacher_entry(config.algo).build(config), net, learner,
                              num_envs, settings, zone_settings(config))


def build_off_policy_goals(config: TrainConfig):
    """PAIRED (or GRAD-only) on a goal domain with SAC students and a SAC teacher
    (``zone.curricula.off_policy_goals``)."""
    from zone.curricula.off_policy_goals import OffPolicyGoalCurriculum, OffPolicyGoalSettings
    from zone.learners.sac import SAC

    world = domain_world(config)
    sac = SAC(world.observation_space.shape[0], world.action_space.shape[0], config.sac)
    settings = OffPolicyGoalSettings(num_goals=config.num_levels,
                                     difficulty=config.domains.difficulty,
                                     utility=config.domains.utility)
    return OffPolicyGoalCurriculum(world, teacher_entry(config.algo).build(config), sac,
                                   settings, zone_settings(config))


def build_goal_rounds(config: TrainConfig):
    """Goal GAN on a goal domain with a SAC student (``zone.curricula.goal_rounds``)."""
    from zone.curricula.goal_rounds import GoalRoundCurriculum, GoalRoundSettings
    from zone.learners.sac import SAC

    world = domain_world(config)
    sac = SAC(world.observation_space.shape[0], world.action_space.shape[0], config.sac)
    domains = config.domains
    settings = GoalRoundSettings(evaluations=domains.gan_evaluations,
                                 retrain_every=domains.gan_retrain_every,
                                 pretrain_states=domains.gan_pretrain_states)
    return GoalRoundCurriculum(world, teacher_entry(config.algo).build(config), sac, settings,
                               zone_settings(config))
