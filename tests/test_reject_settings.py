"""Every REJECT setting acts in every loop that offers REJECT, or is refused there in one line
naming the flag (``zone.zpd.ACTING_SETTINGS``). The Goal GAN loops once read their band from
constants, so ``--reject.success-min 0.3 --algo goalgan --zone reject`` was silently ignored:
here a band no goal can meet must reject every goal in both of them."""

import dataclasses

import jax.numpy as jnp
import pytest

from variants import Variant, rows_of, tiny
from zone.run.config import preset, replace_nested
from zone.run.train import Trainer
from zone.zpd import ACTING_SETTINGS, RejectConfig

# One world of each loop, and a value of each setting other than its default.
LOOPS = {"on_policy": ("paired", "maze"), "goal_lists": ("goalgan", "point-umaze"),
         "off_policy_goals": ("paired", "point-mass"), "goal_rounds": ("goalgan", "point-mass")}
CHANGED = {"criterion": "return", "success_min": 0.3, "success_max": 0.7, "return_min": 0.2,
           "return_max": 0.8, "train_when_all_rejected": True, "filter_antagonist": True,
           "filter_teacher": False}


def test_every_setting_has_a_changed_value_here():
    assert set(CHANGED) == {f.name for f in dataclasses.fields(RejectConfig)}
    assert set(ACTING_SETTINGS) == set(LOOPS)


@pytest.mark.parametrize("loop", LOOPS)
@pytest.mark.parametrize("name", CHANGED)
def test_a_setting_acts_or_is_refused_in_one_line(loop, name):
    algo, world = LOOPS[loop]
    base = preset("paper", algo, world)
    assert base.loop == loop
    changes = {"zone": "reject", "reject": {name: CHANGED[name]}}
    if name in ACTING_SETTINGS[loop]:
        assert getattr(replace_nested(base, changes).reject, name) == CHANGED[name]
        return
    flag = f"--reject.{name.replace('_', '-')}"
    with pytest.raises(ValueError) as refused:
        replace_nested(base, changes)
    assert flag in str(refused.value) and "\n" not in str(refused.value)


def test_outside_the_maze_a_band_without_reject_is_refused():
    with pytest.raises(ValueError, match=r"--reject.success-min acts only with REJECT on"):
        replace_nested(preset("paper", "goalgan"), {"reject": {"success_min": 0.3}})


def half_solved(monkeypatch):
    """Every goal's measured success 0.5: the Goal GAN loops' episodes, each goal's half solved."""
    from zone.curricula import goal_lists, goal_rounds

    monkeypatch.setattr(goal_lists.GoalListCurriculum, "success_rates",
                        lambda self, key, params, goals, episodes: jnp.full(goals.shape[:1], 0.5))
    played = goal_rounds.run_episodes

    def half(key, params, tasks, carry, **kwargs):
        returns, solved, lengths = played(key, params, tasks, carry, **kwargs)
        return returns, jnp.arange(solved.shape[0]) % 2 == 0, lengths

    monkeypatch.setattr(goal_rounds, "run_episodes", half)


@pytest.mark.parametrize("world", ["point-umaze", "point-mass"])
def test_goal_gans_reject_reads_its_band(world, tmp_path, monkeypatch):
    half_solved(monkeypatch)
    rates = {}
    for band in ((0.1, 0.9), (0.6, 0.9)):   # the default holds 0.5; the other does not
        config = tiny(Variant("goalgan", world, "reject"), 4,
                      reject={"success_min": band[0], "success_max": band[1]})
        Trainer(config, tmp_path / str(band), progress=False).run()
        rates[band] = [row["zone/rejection_rate"] for row in rows_of(tmp_path / str(band))
                       if "zone/rejection_rate" in row]
    assert rates[(0.1, 0.9)] and all(rate == 0.0 for rate in rates[(0.1, 0.9)])
    assert rates[(0.6, 0.9)] and all(rate == 1.0 for rate in rates[(0.6, 0.9)])
