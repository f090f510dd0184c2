"""The teacher table: every entry builds, its ZONE variants are the ones that make sense, and a
new teacher is one table entry away from the config, the run factory and the report."""

import dataclasses
import itertools

import pytest

from zone.curricula import Loop
from zone.curricula.on_policy import Curriculum
from zone.curricula.off_policy_goals import OffPolicyGoalCurriculum
from zone.curricula.goal_rounds import GoalRoundCurriculum
from zone.curricula.goal_lists import GoalListCurriculum
from zone.report.runs import Group, Run, base_of
from zone.run.config import TrainConfig, replace_nested
from zone.run.train import build_curriculum
from zone.teachers import registry
from zone.teachers.dr import DomainRandomisation

SMALL = {"maze": {"height": 5, "width": 5}, "paired": {"num_walls": 3}, "dr": {"num_walls": 3}}


@pytest.mark.parametrize("algo", registry.ALGOS)
def test_every_entry_builds_each_of_its_variants(algo):
    info = registry.entry(algo)
    # One world of each kind the entry runs on: the maze, a goal world, a goal domain.
    worlds = [info.worlds[0]] + (["point-mass"] if "point-mass" in info.worlds else [])
    for world, zone in itertools.product(worlds, info.zones):
        config = replace_nested(TrainConfig(), {**SMALL, "algo": algo, "zone": zone,
                                                "world": world,
                                                "dr": {"num_walls": 3, "new_level_per_episode": False}})
        curriculum = build_curriculum(config)
        assert isinstance(curriculum, Loop)   # what the trainer, zone eval and zone bench use
        if world == "maze":
            assert isinstance(curriculum, Curriculum)
            assert curriculum.num_students == (2 if info.antagonist else 1)
            assert curriculum.zone.reject == ("reject" in zone)
        elif world in registry.DOMAINS:
            expected = OffPolicyGoalCurriculum if info.antagonist else GoalRoundCurriculum
            assert isinstance(curriculum, expected)
            assert curriculum.zone.reject == ("reject" in zone)
        else:
            assert isinstance(curriculum, GoalListCurriculum) and not info.antagonist
            assert curriculum.zone.reject == ("reject" in zone)
    # GRAD pays a teacher's reward: only a learning teacher can take it.
    assert info.learns or not any("grad" in z for z in info.zones)
    assert set(info.zones) <= set(registry.ZONES) and "none" in info.zones


def test_unknown_algo_is_refused_with_the_known_ones():
    with pytest.raises(ValueError, match="unknown algo 'goal-gan'; expected one of dr, paired, grad-only"):
        registry.entry("goal-gan")


def test_a_new_teacher_is_one_table_entry(monkeypatch):
    made = []

    def build(config):
        made.append(config.algo)
        return DomainRandomisation(config.maze.height, config.maze.width, config.dr)

    tables = dict(registry.TEACHERS, lazy=registry.TeacherEntry(
        build=build, learns=False, antagonist=False, zones=("none",), base="dr",
        why_not="it never learns"))
    monkeypatch.setattr(registry, "TEACHERS", tables)
    config = dataclasses.replace(replace_nested(TrainConfig(), SMALL), algo="lazy")
    assert build_curriculum(config).num_students == 1 and made == ["lazy"]
    with pytest.raises(ValueError, match=r"--zone reject does not apply to --algo lazy \(it never learns\)"):
        dataclasses.replace(config, zone="reject")
    group = Group("lazy", [Run(None, {"algo": "lazy"}, {}, [])])
    assert base_of(group, ["dr", "lazy"]) == "dr"
