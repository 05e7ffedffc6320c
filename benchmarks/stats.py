"""Mean with a percentile-bootstrap confidence interval, over seeds or sequences."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class MeanCI(NamedTuple):
    """Sample mean and its bootstrap interval ``[low, high]`` over ``n`` values."""

    mean: float
    low: float
    high: float
    n: int


def bootstrap_mean_ci(values, *, confidence: float = 0.95, n_resamples: int = 10_000,
                      seed: int = 0, nan_policy: str = "raise") -> MeanCI:
    """Mean of ``values`` with a percentile bootstrap confidence interval.

    Resamples the values with replacement ``n_resamples`` times with a
    ``numpy.random.default_rng(seed)`` generator, takes the mean of each resample and
    returns the ``(1 - confidence) / 2`` and ``(1 + confidence) / 2`` percentiles of those
    means (Efron & Tibshirani 1993, percentile method; ``scipy.stats.bootstrap`` with
    ``method="percentile"`` computes the same interval). The same seed gives the same
    interval. One value gives the degenerate interval ``[x, x]``.

    Parameters
    ----------
    values : (n,) array_like
        One number per seed or sequence (e.g. a metric from ``summarise``).
    confidence : float in (0, 1), default 0.95
    n_resamples : int >= 1, default 10000
    seed : int, default 0
    nan_policy : {"raise", "omit"}, default "raise"
        ``"omit"`` drops NaN values first; ``n`` then counts the kept values.

    Returns
    -------
    MeanCI
        ``(mean, low, high, n)``.
    """
    x = np.asarray(values, dtype=float).ravel()
    if nan_policy not in ("raise", "omit"):
        raise ValueError(f"nan_policy must be 'raise' or 'omit', got {nan_policy!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if n_resamples < 1:
        raise ValueError(f"n_resamples must be >= 1, got {n_resamples}")
    nan = np.isnan(x)
    if nan.any():
        if nan_policy == "raise":
            raise ValueError(f"values contain {int(nan.sum())} NaN of {x.size}; "
                             f"filter them or pass nan_policy='omit'")
        x = x[~nan]
    if np.isinf(x).any():
        raise ValueError(f"values must be finite, got {int(np.isinf(x).sum())} infinite")
    if x.size == 0:
        raise ValueError("values is empty: no mean to bootstrap")
    rng = np.random.default_rng(seed)
    means = np.empty(n_resamples)
    chunk = max(1, 2**20 // x.size)  # bound memory to ~1 M indices per chunk
    for start in range(0, n_resamples, chunk):
        stop = min(start + chunk, n_resamples)
        idx = rng.integers(0, x.size, size=(stop - start, x.size))
        means[start:stop] = x[idx].mean(axis=1)
    alpha = 1.0 - confidence
    low, high = np.percentile(means, [100 * alpha / 2, 100 * (1 - alpha / 2)])
    return MeanCI(float(x.mean()), float(low), float(high), int(x.size))
