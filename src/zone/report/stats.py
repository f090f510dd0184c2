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
    rows = rng.integers(0, scores.shape[0], size=(samples, *scores.shape))
    stats = _of_each(statistic)(np.take_along_axis(scores[None], rows, axis=1))
    return (float(statistic(scores)), *_percentile_interval(stats, confidence))


def _of_each(statistic: Callable) -> Callable:
    """``statistic`` over a stack of resamples (samples, seeds, tasks) -> (samples,): the
    report's own statistics on the whole stack at once (the same numbers as one resample at a
    time, in a fraction of the time), any other one resample at a time."""
    if statistic is iqm:
        return _iqm_of_each
    if statistic is np.mean:
        return lambda stack: stack.reshape(len(stack), -1).mean(axis=1)
    return lambda stack: np.array([statistic(one) for one in stack])


def _iqm_of_each(stack: np.ndarray) -> np.ndarray:
    """``iqm`` of each resample in ``stack`` (samples, ...)."""
    flat = np.sort(stack.reshape(len(stack), -1), axis=1)
    cut = int(0.25 * flat.shape[1])
    return flat[:, cut:flat.shape[1] - cut].mean(axis=1)


def _percentile_interval(stats: np.ndarray, confidence: float) -> tuple[float, float]:
    tail = (1 - confidence) / 2 * 100
    low, high = np.percentile(stats, [tail, 100 - tail])
    return float(low), float(high)


def probability_of_improvement(x, y) -> float:
    """P(X > Y) for scores ``x`` (seeds_x, tasks) and ``y`` (seeds_y, tasks): per task the share
    of (x, y) pairs with x > y, ties counting one half, averaged over tasks."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    return float(_probability_of_improvement_of_each(x[None], y[None])[0])


def _probability_of_improvement_of_each(xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """``probability_of_improvement`` of each pair of resamples: xs (samples, seeds_x, tasks),
    ys (samples, seeds_y, tasks) -> (samples,)."""
    pairs_x, pairs_y = xs[:, :, None, :], ys[:, None, :, :]
    wins = (pairs_x > pairs_y).mean(axis=(1, 2))
    ties = (pairs_x == pairs_y).mean(axis=(1, 2))
    return (wins + 0.5 * ties).mean(axis=1)


def probability_of_improvement_ci(x, y, samples: int = BOOTSTRAP_SAMPLES,
                                  confidence: float = CONFIDENCE, seed: int = 0):
    """(P(X > Y), low, high), resampling the seeds of both within each task."""
    return _two_group_ci(probability_of_improvement, _probability_of_improvement_of_each, x, y,
                         samples, confidence, seed)


def difference_ci(x, y, statistic: Callable = iqm, samples: int = BOOTSTRAP_SAMPLES,
                  confidence: float = CONFIDENCE, seed: int = 0) -> tuple[float, float, float]:
    """(statistic(x) - statistic(y), low, high) for scores ``x`` (seeds_x, tasks) and ``y``
    (seeds_y, tasks) of two independent groups: each resample draws each group's seeds with
    replacement within every task, as ``stratified_bootstrap_ci`` does for one group."""
    of_each = _of_each(statistic)
    return _two_group_ci(lambda a, b: statistic(a) - statistic(b),
                         lambda xs, ys: of_each(xs) - of_each(ys), x, y, samples, confidence, seed)


def _two_group_ci(compare: Callable, compare_each: Callable, x, y, samples: int,
                  confidence: float, seed: int) -> tuple[float, float, float]:
    """(compare(x, y), low, high): the percentile interval of ``compare`` over resamples that
    draw each group's seeds with replacement within every task (``compare_each``: ``compare``
    of each pair of resamples, stacked)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    rng = np.random.default_rng(seed)
    # Each resample's row holds x's seeds then y's, each element drawn below its own group's
    # count: numpy draws them in that order, the stream of drawing x's then y's a resample at
    # a time (in one call, not 2 x ``samples``).
    bounds = np.concatenate([np.full(x.size, x.shape[0]), np.full(y.size, y.shape[0])])
    draws = rng.integers(0, bounds, size=(samples, x.size + y.size))
    xs = np.take_along_axis(x[None], draws[:, :x.size].reshape(samples, *x.shape), axis=1)
    ys = np.take_along_axis(y[None], draws[:, x.size:].reshape(samples, *y.shape), axis=1)
    return (float(compare(x, y)), *_percentile_interval(compare_each(xs, ys), confidence))
