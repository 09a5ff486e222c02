"""Statistics across seeds: means with t-intervals, bootstrap bands, trailing means."""

from __future__ import annotations

import math

import numpy as np


def last_tenth(x):
    """Mask of the evaluations after 90% of the run (``x``: their env steps). Each closes a
    block of training, so at 500k steps with one every 5k these are the 10 that close the
    last 50k steps."""
    x = np.asarray(x)
    return x > 0.9 * x[-1]


def mean_ci(x) -> tuple[float, float]:
    """Mean and half-width of the 95% Student-t confidence interval across seeds."""
    from scipy.stats import t

    x = np.asarray(x, np.float64)
    if x.size < 2:
        return float(x.mean()), float("nan")
    return float(x.mean()), float(t.ppf(0.975, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size))


def trailing_mean(y, k: int):
    """Each seed's curve ``y [S, E]`` averaged over its last ``k`` evaluations (fewer at the
    start, where there are fewer): a causal moving mean, so no point sees later ones."""
    y = np.asarray(y, np.float64)
    if k <= 1:
        return y
    c = np.cumsum(y, axis=1)
    lagged = np.concatenate([np.zeros((y.shape[0], k)), c[:, :-k]], axis=1)[:, : y.shape[1]]
    return (c - lagged) / np.minimum(np.arange(1, y.shape[1] + 1), k)


BAND_MIN_SEEDS = 5  # fewer seeds are drawn one by one: no interval from 2-4 is worth a band


def bootstrap_band(y, confidence: float = 0.95):
    """Percentile-bootstrap interval of the mean across seeds at every x (``y [S, X]``): it
    stays within the range of the data, unlike a t-interval from few seeds. Fixed resampling
    seed, so a figure re-draws identically."""
    from scipy.stats import bootstrap

    res = bootstrap((np.asarray(y, np.float64),), np.mean, axis=0, n_resamples=2000,
                    confidence_level=confidence, method="percentile",
                    rng=np.random.default_rng(0))
    return res.confidence_interval.low, res.confidence_interval.high
