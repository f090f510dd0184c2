"""Statistics over seeds for the report, after Agarwal et al. (2021), "Deep RL at the edge of the
statistical precipice" (the methods of the ``rliable`` library, written here with numpy):

- ``bootstrap_ci``: percentile bootstrap interval of the mean over seeds;
- ``iqm``: interquartile mean (the mean of the middle 50% of scores);
- ``stratified_bootstrap_ci``: an aggregate's interval, resampling seeds within each task;
- ``probability_of_improvement``: P(X > Y) averaged over tasks, ties counting one half;
- ``difference_ci``: the difference of two groups' aggregates, each group resampled on its own.

Every resampling takes an explicit seed, so a report is reproducible.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

BOOTSTRAP_SAMPLES = 2000
CONFIDENCE = 0.95


def bootstrap_ci(values, samples: int = BOOTSTRAP_SAMPLES, confidence: float = CONFIDENCE,
                 seed: int = 0) -> tuple[float, float, float]:
    """(mean, low, high): the mean of ``values`` (one per seed) and its percentile bootstrap
    interval. One value gives an interval of zero width."""
    values = np.asarray(values, float)
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, len(values), size=(samples, len(values)))
    means = values[draws].mean(axis=1)
    tail = (1 - confidence) / 2 * 100
    low, high = np.percentile(means, [tail, 100 - tail])
    return float(values.mean()), float(low), float(high)


def iqm(scores) -> float:
    """Interquartile mean of all scores: drop the lowest and highest 25% (``int(0.25 n)`` each,
    as scipy's ``trim_mean``), average the rest."""
    flat = np.sort(np.asarray(scores, float).ravel())
    cut = int(0.25 * flat.size)
    return float(flat[cut:flat.size - cut].mean())


def stratified_bootstrap_ci(scores, statistic: Callable = iqm, samples: int = BOOTSTRAP_SAMPLES,
                            confidence: float = CONFIDENCE, seed: int = 0) -> tuple[float, float, float]:
    """(statistic, low, high) for ``scores`` of shape (seeds, tasks): each resample draws seeds
    with replacement independently for every task."""
    scores = np.asarray(scores, float)
    rng = np.random.default_rng(seed)
    runs, tasks = scores.shape
    stats = np.empty(samples)
    for i in range(samples):
        rows = rng.integers(0, runs, size=(runs, tasks))
        stats[i] = statistic(np.take_along_axis(scores, rows, axis=0))
    tail = (1 - confidence) / 2 * 100
    low, high = np.percentile(stats, [tail, 100 - tail])
    return float(statistic(scores)), float(low), float(high)


def probability_of_improvement(x, y) -> float:
    """P(X > Y) for scores ``x`` (seeds_x, tasks) and ``y`` (seeds_y, tasks): per task the share
    of (x, y) pairs with x > y, ties counting one half, averaged over tasks."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    wins = (x[:, None, :] > y[None, :, :]).mean(axis=(0, 1))
    ties = (x[:, None, :] == y[None, :, :]).mean(axis=(0, 1))
    return float((wins + 0.5 * ties).mean())


def probability_of_improvement_ci(x, y, samples: int = BOOTSTRAP_SAMPLES,
                                  confidence: float = CONFIDENCE, seed: int = 0):
    """(P(X > Y), low, high), resampling the seeds of both within each task."""
    return _two_group_ci(probability_of_improvement, x, y, samples, confidence, seed)


def difference_ci(x, y, statistic: Callable = iqm, samples: int = BOOTSTRAP_SAMPLES,
                  confidence: float = CONFIDENCE, seed: int = 0) -> tuple[float, float, float]:
    """(statistic(x) - statistic(y), low, high) for scores ``x`` (seeds_x, tasks) and ``y``
    (seeds_y, tasks) of two independent groups: each resample draws each group's seeds with
    replacement within every task, as ``stratified_bootstrap_ci`` does for one group."""
    return _two_group_ci(lambda a, b: statistic(a) - statistic(b), x, y, samples, confidence,
                         seed)


def _two_group_ci(compare: Callable, x, y, samples: int, confidence: float, seed: int
                  ) -> tuple[float, float, float]:
    """(compare(x, y), low, high): the percentile interval of ``compare`` over resamples that
    draw each group's seeds with replacement within every task."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    rng = np.random.default_rng(seed)
    stats = np.empty(samples)
    for i in range(samples):
        rx = rng.integers(0, x.shape[0], size=x.shape)
        ry = rng.integers(0, y.shape[0], size=y.shape)
        stats[i] = compare(np.take_along_axis(x, rx, 0), np.take_along_axis(y, ry, 0))
    tail = (1 - confidence) / 2 * 100
    low, high = np.percentile(stats, [tail, 100 - tail])
    return float(compare(x, y)), float(low), float(high)
