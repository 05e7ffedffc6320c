"""Poisson significance of counts against an expected background: the tail probability,
the signed likelihood-ratio score and the most significant cell of a map.

Counts may be "effective" (non-integer, :func:`tracker.range_gated.accumulation.effective_counts`):
the tail is the regularised incomplete gamma, defined for any positive count.
"""
from __future__ import annotations

import numpy as np
from scipy.special import gammainc

__all__ = ["poisson_sf", "poisson_z", "best_cell"]


def poisson_sf(n, mu):
    """``P(Poisson(mu) >= n)`` for (possibly non-integer, "effective") counts ``n``:
    the regularised lower incomplete gamma ``P(n, mu)``; 1 where ``n <= 0``, and where
    ``mu <= 0``: 0 if ``n > 0``."""
    n = np.asarray(n, dtype=np.float64)
    mu = np.asarray(mu, dtype=np.float64)
    pos = (n > 0) & (mu > 0)
    out = np.where(n > 0, 0.0, 1.0)
    return np.where(pos, gammainc(np.where(pos, n, 1.0), np.where(pos, mu, 1.0)), out)


def poisson_z(n, mu) -> np.ndarray:
    """Signed root of the Poisson likelihood-ratio statistic of ``n`` counts against mean
    ``mu``: ``sign(n - mu) sqrt(2 (n ln(n / mu) - (n - mu)))`` (~N(0, 1) under the
    background; monotone in the p-value for fixed ``mu``); ``-inf`` where ``mu <= 0``."""
    n = np.maximum(np.asarray(n, dtype=np.float64), 0.0)
    mu = np.asarray(mu, dtype=np.float64)
    ok = mu > 0
    m = np.where(ok, mu, 1.0)
    ratio = np.where(n > 0, n / m, 1.0)
    t = np.where(n > 0, n * np.log(ratio), 0.0) - (n - m)
    z = np.sqrt(np.maximum(2.0 * t, 0.0))
    z = np.where(n >= m, z, -z)
    return np.where(ok, z, -np.inf)


def best_cell(n, mu, mask=None, *, z_floor: float = 2.5):
    """Flat index and p-value ``P(Poisson(mu) >= n)`` of the most significant cell, or None.

    Only cells whose Gaussian score ``(n - mu) / sqrt(mu)`` reaches ``z_floor`` get the
    exact tail: the Poisson likelihood-ratio score never exceeds the Gaussian one above the
    mean, and a cell below 2.5 has p > 1e-3, never significant after any look-elsewhere
    factor; a noise cube has ~0.5 % of its cells above.
    """
    n, mu = np.asarray(n).ravel(), np.asarray(mu).ravel()
    zz = z_floor * z_floor
    if n.dtype == np.float32 and mu.dtype == np.float32:
        # a superset of the cells the float64 test below keeps, in float32: ``n - mu > 0``
        # exactly when ``n > mu``; the square test with a 1e-4 margin covers float32's
        # roundings (relative 2^-24 each) wherever ``mu >= 1e-20`` (every value normal),
        # and a smaller ``mu`` is kept whatever its score
        with np.errstate(invalid="ignore", over="ignore"):  # inf - inf: NaN, not kept
            d = n - mu
            pre = (d > 0) & (mu > 0) & ((d * d >= np.float32(zz * (1.0 - 1e-4)) * mu) | (mu < np.float32(1e-20)))
    elif n.dtype.kind == "f" and mu.dtype.kind == "f":
        # cells above the mean, compared in the maps' own (float) type: the same cells as
        # in float64 (a conversion to float64 is exact)
        pre = (mu > 0) & (n > mu)
    else:
        pre = (np.asarray(mu, np.float64) > 0) & (np.asarray(n, np.float64) > np.asarray(mu, np.float64))
    if mask is not None:
        pre &= np.asarray(mask, bool).ravel()
    # the score is then taken in float64 on those cells
    idx = np.flatnonzero(pre)
    nc, mc = n[idx].astype(np.float64), mu[idx].astype(np.float64)
    d = nc - mc
    keep = d * d >= zz * mc
    idx, nc, mc = idx[keep], nc[keep], mc[keep]
    if idx.size == 0:
        return None
    p = gammainc(nc, mc)
    i = int(np.argmin(p))
    return int(idx[i]), float(p[i])
