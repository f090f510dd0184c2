"""What the tables and figures say of a group's seeds: a band over seeds at each point of a
curve, each seed's score of its evaluations, and their intervals (the estimators are
``zone.report.stats``'). A band covers the evaluations every seed of its group reached (the
shortest seed bounds it); the scores take each seed's own evaluations. A single seed gets its
value and no interval, and no probability of improvement."""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import numpy as np

from zone.report import stats
from zone.report.runs import Group, series

EARLY_SHARE = 0.1     # "the first 10% of training" of the paper's Figure 5a
BAND_SAMPLES = 500    # bootstrap resamples per point of a curve's band
MIN_SEEDS = 2         # the seeds an interval or a probability of improvement needs
LAST_QUARTER = 0.25   # the share of a run's evaluations that the last-quarter mean averages
SINGLE_SEED = "not computed (n = 1)"


class Band(NamedTuple):
    """A curve over seeds: the mean at each point and its interval (low and high are None
    with a single seed: no interval of zero width), and how many seeds it holds."""
    steps: np.ndarray
    mean: np.ndarray
    low: np.ndarray | None
    high: np.ndarray | None
    seeds: int


def seed_band(group: Group, key: str, smooth: int = 1, mean_steps: bool = False) -> Band | None:
    """The band over the group's seeds of ``key``, point by point over the evaluations every
    seed reached (runs of different lengths: the shortest seed bounds the band). A point's step
    is the first seed's, or with ``mean_steps`` the seeds' mean. ``smooth`` > 1: a running mean
    over that many points first. None where no seed logged ``key``."""
    curves = [series(run, key) for run in group.runs]
    curves = [(s, v) for s, v in curves if len(s)]
    if not curves:
        return None
    length = min(len(s) for s, _ in curves)
    all_steps = np.stack([s[:length] for s, _ in curves])
    steps = all_steps.mean(axis=0) if mean_steps else all_steps[0]
    values = np.stack([v[:length] for _, v in curves])
    if smooth > 1 and length >= smooth:
        kernel = np.ones(smooth) / smooth
        values = np.stack([np.convolve(v, kernel, mode="valid") for v in values])
        steps = steps[smooth - 1:]
    if len(curves) < MIN_SEEDS:
        return Band(steps, values[0], None, None, 1)
    bands = np.array([stats.bootstrap_ci(values[:, i], samples=BAND_SAMPLES, seed=i)
                      for i in range(values.shape[1])])
    return Band(steps, bands[:, 0], bands[:, 1], bands[:, 2], len(curves))


# -- scores per seed ----------------------------------------------------------------------------


def final_value(values: np.ndarray) -> float:
    """A run's last evaluation."""
    return float(values[-1])


def last_quarter_mean(values: np.ndarray) -> float:
    """The mean of a run's last quarter of evaluations: its last ceil(n / 4) of n (at least
    one). Single evaluations swing hard; this steadies them."""
    count = max(1, math.ceil(LAST_QUARTER * len(values)))
    return float(np.mean(values[-count:]))


def all_evaluations_mean(values: np.ndarray) -> float:
    """The mean of all a run's evaluations: the area under its learning curve over the
    evaluation points, which separates variants that reach the same end at different speeds."""
    return float(np.mean(values))


# What the tables give of each seed's evaluations, one row per entry.
SCORES: dict[str, Callable[[np.ndarray], float]] = {
    "final evaluation": final_value,
    "mean of the last quarter of evaluations": last_quarter_mean,
    "mean of all evaluations": all_evaluations_mean,
}


def seed_scores(group: Group, key: str, score=final_value) -> np.ndarray:
    """Each seed's ``score`` of its evaluations of ``key`` (seeds that never logged it are
    left out)."""
    evaluations = [series(run, key)[1] for run in group.runs]
    return np.array([score(values) for values in evaluations if len(values)])


def score_matrix(group: Group, keys: list[str], score=final_value) -> np.ndarray:
    """(seeds, keys): each seed's ``score`` of each key, for the seeds that logged every key."""
    rows = []
    for run in group.runs:
        evaluations = [series(run, key)[1] for key in keys]
        if all(len(values) for values in evaluations):
            rows.append([score(values) for values in evaluations])
    return np.array(rows).reshape(len(rows), len(keys))


def mean_ci(scores: np.ndarray):
    """(mean, low, high) over the seeds' scores; low and high None for a single seed; None
    without scores."""
    if not len(scores):
        return None
    if len(scores) < MIN_SEEDS:
        return float(scores[0]), None, None
    return stats.bootstrap_ci(scores)


def iqm_ci(scores: np.ndarray):
    """(IQM, low, high) of (seeds, tasks) scores with a stratified bootstrap interval; low and
    high None for a single seed; None without scores."""
    if not scores.size:
        return None
    if len(scores) < MIN_SEEDS:
        return stats.iqm(scores), None, None
    return stats.stratified_bootstrap_ci(scores)


def improvement_ci(scores: np.ndarray, base: np.ndarray):
    """(P(X > Y), low, high) of (seeds, tasks) scores over the base's; SINGLE_SEED where either
    side has one seed (no probability from one draw); None where either has none."""
    if not scores.size or not base.size:
        return None
    if min(len(scores), len(base)) < MIN_SEEDS:
        return SINGLE_SEED
    return stats.probability_of_improvement_ci(scores, base)
