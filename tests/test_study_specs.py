"""Every sweep spec under experiments/ parses, and the study's and the paper-scale specs expand to
exactly the cells their plans name (the ``cells`` blocks of experiments/study/PLAN.md and
experiments/paper/RUNBOOK.md)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from zone.run.sweep import load_spec

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "experiments"
PLANS = [EXPERIMENTS / "study" / "PLAN.md", EXPERIMENTS / "paper" / "RUNBOOK.md"]


def named_cells(plan: Path) -> dict[str, list[str]]:
    """spec path -> cell names, from the plan's ```cells blocks (one ``spec: a, b, c`` a line)."""
    named = {}
    for block in re.findall(r"```cells\n(.*?)```", plan.read_text(), re.S):
        for line in block.strip().splitlines():
            spec, _, cells = line.partition(":")
            named[spec.strip()] = [c.strip() for c in cells.split(",")]
    return named


ALL_NAMED = {spec: cells for plan in PLANS for spec, cells in named_cells(plan).items()}


def test_the_plans_name_cells_for_every_spec_of_theirs():
    for folder in ("study", "paper"):
        specs = sorted(p.relative_to(ROOT).as_posix() for p in (EXPERIMENTS / folder).glob("*.toml"))
        assert specs, f"no specs under experiments/{folder}"
        assert specs == sorted(s for s in ALL_NAMED if s.startswith(f"experiments/{folder}/"))


@pytest.mark.parametrize("spec", sorted(p.relative_to(ROOT).as_posix()
                                        for p in EXPERIMENTS.rglob("*.toml")))
def test_every_spec_parses_and_expands_to_the_cells_its_plan_names(spec):
    cells = load_spec(ROOT / spec)
    assert cells and all(c.seeds for c in cells)
    if spec in ALL_NAMED:
        assert [c.name for c in cells] == ALL_NAMED[spec]


def test_the_study_runs_five_seeds_and_the_paper_scale_its_papers_seeds():
    for spec in ALL_NAMED:
        cells = load_spec(ROOT / spec)
        if spec.startswith("experiments/study/"):
            assert all(c.seeds == tuple(range(5)) for c in cells)
        elif "goalgan" in spec:            # Goal GAN's experiments: 5 seeds in the paper
            assert all(c.seeds == tuple(range(5)) for c in cells)
        else:                              # MiniGrid and Du et al.'s domains: 10
            assert all(c.seeds == tuple(range(10)) for c in cells)


def test_the_study_maze_cells_differ_only_by_their_switches():
    cells = {c.name: c.config for c in load_spec(EXPERIMENTS / "study" / "maze.toml")}
    assert all(c.total_steps == 2_000_000 and c.num_levels == 16 and c.maze.height == 13
               for c in cells.values())
    assert not cells["paired+reject__reject.filter_teacher=False"].reject.filter_teacher
    assert cells["paired+reject"].reject.filter_teacher
    assert cells["paired+grad__grad.signal=update"].grad.signal == "update"
    assert cells["paired+grad"].grad.signal == "task"
    boot = cells["paired__ppo.bootstrap_time_limits=True__ppo.bootstrap_rollout_end=True"].ppo
    assert boot.bootstrap_time_limits and boot.bootstrap_rollout_end
    assert not cells["paired"].ppo.bootstrap_time_limits


def test_the_paper_scale_maze_is_the_papers_configuration():
    for cell in load_spec(EXPERIMENTS / "paper" / "maze.toml"):
        config = cell.config
        assert (config.total_steps, config.num_levels, config.student.lstm_size,
                config.paired.num_walls) == (250_000_000, 32, 256, 50)
