"""Histogram gating: a frame's TDC histogram reduced to the counts near one range.

:class:`GatedHistogram` holds a frame's histogram with its gate start, bin width and
pulses; :func:`background_profile` the frame's relative background hazard per bin;
:func:`gate_maps` the gated counts, expected background and its variance per pixel for
one gate (one matrix product); :func:`range_search` the best gate in a range interval
from an aperture's summed profile. The background model is the armed-pulse exposure of
pile-up (first detections only): ``h_b * r_k * (M - detections before k)`` per pixel
and bin.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from ..base import FrameView
from .poisson import poisson_sf, poisson_z

__all__ = ["GatedHistogram", "background_profile", "bin_totals", "percentile95", "gate_maps", "gate_bins", "range_search"]


def gate_bins(gate_halfwidth_m: float, guard_m: float, bin_width_m: float) -> tuple[int, int]:
    """Gate half-width g (at least 1) and guard band [bins] for half-width and guard [m]."""
    g = max(1, int(round(gate_halfwidth_m / bin_width_m)))
    guard = int(math.ceil(guard_m / bin_width_m))
    return g, guard


def _exposure_weights(rc: np.ndarray, a: int, b: int) -> np.ndarray:
    """Weights ``w_j`` with ``sum_{k=a}^{b-1} r_k (detections before bin k) = h @ w``, from
    the exclusive cumulative sum ``rc`` (K + 1,) of the profile r:
    ``w_j = sum_{k in [a, b), k > j} r_k`` (``b - a`` for ``j < a``, ``b - 1 - j`` for
    ``a <= j < b`` and 0 after, for a flat profile)."""
    j1 = np.arange(1, rc.size)
    return np.maximum(rc[b] - rc[np.maximum(j1, a)], 0.0)


_CV_SUM = {np.dtype(np.uint8): (cv2.CV_32S, 255), np.dtype(np.uint16): (cv2.CV_64F, 65535)}
"""Histogram dtypes whose column sums OpenCV takes (``cv2.reduce``): its output type and
the dtype's largest value (the bound that keeps the sums exact)."""


def bin_totals(h2: np.ndarray) -> np.ndarray:
    """Column sums of an integer histogram (pixels, K): the counts per bin, with the dtype
    and values of ``h2.sum(0)`` (uint64 for unsigned counts, int64 for signed), in one
    pass. uint8 and uint16 histograms are summed by ``cv2.reduce`` (into int32 / float64,
    exact while the sums stay below 2^31 / 2^53; 0.16 against 0.85 ms for a (4096, 400)
    uint8 histogram), any other by numpy."""
    h2 = np.asarray(h2)
    out_dtype = np.zeros(0, h2.dtype).sum().dtype
    cv = _CV_SUM.get(h2.dtype)
    if (cv is not None and h2.ndim == 2 and h2.flags.c_contiguous and 0 < h2.shape[0] < 2 ** 31
            and h2.shape[0] * cv[1] < (2 ** 31 if cv[0] == cv2.CV_32S else 2 ** 53)):
        return cv2.reduce(h2, 0, cv2.REDUCE_SUM, dtype=cv[0]).ravel().astype(out_dtype)
    return h2.sum(0)


def percentile95(x: np.ndarray) -> float:
    """``np.percentile(x, 95)`` of a 1-D float64 array, the same value, bit for bit.

    numpy's (default, linear) percentile interpolates between the order statistics at
    ``floor((n - 1) 0.95)`` and the next; when they are equal (ties: the common case for
    counts) it is that value, found here by one ``np.partition`` at a fraction of
    ``np.percentile``'s cost; otherwise (and for non-finite values) numpy computes it."""
    x = np.asarray(x, dtype=np.float64)
    v = (x.size - 1) * 0.95  # numpy's virtual index, same float
    if x.ndim == 1 and x.size >= 2 and v < x.size - 1 and np.isfinite(x).all():
        i = math.floor(v)
        part = np.partition(x, (i, i + 1))
        if part[i] == part[i + 1]:
            return part[i]
    return np.percentile(x, 95)


def _counts_before(h2: np.ndarray) -> np.ndarray:
    """Each pixel's counts before each bin boundary of an integer histogram (pixels, K):
    (pixels, K + 1) float64, column j the counts in bins < j (exact integers below 2^53,
    the values of an int64 cumulative sum). uint8 and uint16 histograms go through
    OpenCV's integral image (a row's counts the difference of two of its rows), others
    through numpy."""
    h2 = np.ascontiguousarray(h2)
    if h2.dtype in _CV_SUM and h2.ndim == 2 and h2.size:
        S = cv2.integral(h2, sdepth=cv2.CV_64F)  # (P + 1, K + 1): S[i, j] = sum of h2[:i, :j]
        return np.subtract(S[1:], S[:-1])
    out = np.zeros((h2.shape[0], h2.shape[1] + 1))
    out[:, 1:] = np.cumsum(h2, axis=1, dtype=np.int64)
    return out


def _cum(profile, K: int) -> np.ndarray:
    r = np.ones(K) if profile is None else np.asarray(profile, dtype=np.float64)
    return np.concatenate(([0.0], np.cumsum(r)))


def background_profile(h: np.ndarray, pulses: int, exclude: np.ndarray | None = None, *,
                       smooth: int = 1, prior_counts: float = 100.0,
                       totals: np.ndarray | None = None, bin_sums: np.ndarray | None = None) -> np.ndarray:
    """Relative background hazard per bin (K,), common to all pixels, mean ~1.

    ``r_k = (H_k + tau) / (E_k + tau / h_mean) / h_mean`` with ``H_k``, ``E_k`` the counts
    and armed-pulse exposure of bin k summed over the pixels (those not in ``exclude``,
    not dead, and below the 95th percentile of counts: no target, no hot pixel), each
    smoothed by a box of ``2 smooth + 1`` bins, ``h_mean = sum H / sum E`` and ``tau`` =
    ``prior_counts`` (shrinks sparse bins to 1). Sunlight and dark counts are constant in
    time, but crosstalk (a neighbour firing arms out of the same pulse) and the gate's
    edges are not: at 1 event per gate the hazard falls by ~5 % across a 400-bin gate, and
    a flat model then sees "excess" at the gate's start. Only the level differs between
    pixels (``h_b`` of :func:`gate_maps`). ``totals``: the counts per pixel, when known
    (the intensity image). ``bin_sums``: the counts per bin summed over every pixel (K,),
    when known (:meth:`GatedHistogram.from_frame` has them); integer histograms only.

    An integer histogram's sums are exact in any order, so they are taken in integers
    over the smaller of the kept and the left-out pixels (one pass over the histogram
    when ``bin_sums`` is not given, a fraction of one when it is): the result is the
    same, bit for bit, as summing every pixel in float64.
    """
    K = h.shape[-1]
    h2 = h.reshape(-1, K)
    n = (h2.sum(-1, dtype=np.float64) if totals is None
         else np.asarray(totals, dtype=np.float64).reshape(-1))
    keep = n > 0
    if exclude is not None:
        keep &= ~np.asarray(exclude, bool).reshape(-1)
    if keep.sum() >= 20:
        keep &= n <= percentile95(n[keep])
    if not keep.any():
        return np.ones(K)
    n_keep = int(np.count_nonzero(keep))
    if h2.dtype.kind in "ui":  # exact integer sums: the same numbers as the float64 sums below
        if bin_sums is not None and n_keep > h2.shape[0] // 2:
            H = (np.asarray(bin_sums) - bin_totals(h2[~keep])).astype(np.float64)
        elif n_keep > h2.shape[0] // 2:
            H = (h2.sum(0) - h2[~keep].sum(0)).astype(np.float64)
        else:
            H = h2[keep].sum(0).astype(np.float64)
    else:
        H = h2.sum(0, dtype=np.float64) - h2[~keep].sum(0, dtype=np.float64)
    E = n_keep * float(pulses) - (np.cumsum(H) - H)
    if smooth > 0:
        ker = np.ones(2 * smooth + 1)
        norm = np.convolve(np.ones(K), ker, mode="same")
        H = np.convolve(H, ker, mode="same") / norm
        E = np.convolve(E, ker, mode="same") / norm
    tot_h, tot_e = float(H.sum()), float(E.sum())
    if not (tot_h > 0 and tot_e > 0):
        return np.ones(K)
    hm = tot_h / tot_e
    return (H + prior_counts) / (np.maximum(E, 0.0) + prior_counts / hm) / hm


def gate_maps(h: np.ndarray, pulses: int, a: int, b: int, guard: int,
              profile: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gated counts, expected background and its estimation variance per pixel of ``h`` (..., K).

    Counts ``G`` in bins ``[a, b)``; background ``mu0 = h_b A_gate`` with ``A_gate`` the
    armed-pulse exposure of those bins (``sum_k r_k (M - detections before k)``, ``r`` the
    relative hazard :func:`background_profile`, flat when None) and the pixel's hazard
    level ``h_b = (c_out + 1) / (A_out + 1)`` from its counts and exposure outside
    ``[a - guard, b + guard)`` (from all bins when fewer than a quarter of them lie
    outside); ``var0 = mu0^2 / (c_out + 1)``, the variance of that estimate (large where
    few counts lie outside: a hot pixel that fires early on every pulse). All of it is
    linear in the histogram: one matrix product. Returns ``(G, mu0, var0)`` of shape
    ``h.shape[:-1]``, float64.
    """
    K = h.shape[-1]
    rc = _cum(profile, K)
    a, b = max(int(a), 0), min(int(b), K)
    ga, gb = max(a - guard, 0), min(b + guard, K)
    if K - (gb - ga) < max(K // 4, 1):
        ga = gb = 0  # no clean background bins: use them all (conservative)
    # the histogram bins-first (K, pixels), float64: every sum below runs over the bins
    # in increasing order, one bin at a time for all pixels (a reduction over the outer
    # axis), the order of the one einsum "pk,kc->pc" it replaces, bit for bit, at a
    # quarter of its cost (that einsum's inner loop ran over its 6 columns)
    hT = np.asarray(h).reshape(-1, K).T.astype(np.float64, order="C")
    c_gate, c_guard, c_tot = hT[a:b].sum(0), hT[ga:gb].sum(0), hT.sum(0)
    W = np.column_stack((_exposure_weights(rc, a, b), _exposure_weights(rc, ga, gb),
                         _exposure_weights(rc, 0, K)))
    # einsum, not matmul: no BLAS threads to wake, and the bins in order
    r = np.einsum("kp,kc->cp", hT, W)
    m = float(pulses)
    a_gate = np.maximum((rc[b] - rc[a]) * m - r[0], 0.0)
    a_guard = np.maximum((rc[gb] - rc[ga]) * m - r[1], 0.0)
    a_tot = np.maximum(rc[K] * m - r[2], 0.0)
    c_out = np.maximum(c_tot - c_guard, 0.0)
    a_out = np.maximum(a_tot - a_guard, 0.0)
    mu0 = (c_out + 1.0) / (a_out + 1.0) * a_gate
    var0 = mu0 * mu0 / (c_out + 1.0)
    shp = h.shape[:-1]
    return c_gate.reshape(shp), mu0.reshape(shp), var0.reshape(shp)


class GatedHistogram:
    """A frame's histogram with what the tracker needs: ``h`` (H, W, K), ``pulses`` M,
    ``gate_start_m``, ``bin_width_m``; :meth:`from_frame` returns None when unusable."""

    def __init__(self, h: np.ndarray, pulses: int, gate_start_m: float, bin_width_m: float,
                 exclude: np.ndarray | None = None, smooth: int = 1,
                 totals: np.ndarray | None = None, bin_sums: np.ndarray | None = None):
        self.h = h
        self._totals = totals
        self._bin_sums = bin_sums
        self.pulses = int(pulses)
        self.gate_start_m = float(gate_start_m)
        self.bin_width_m = float(bin_width_m)
        self._exclude = exclude
        self._smooth = int(smooth)
        self._profile = None

    @property
    def profile(self) -> np.ndarray:
        """The frame's relative background hazard per bin (:func:`background_profile`),
        pixels with a range return (``exclude``) left out."""
        if self._profile is None:
            self._profile = background_profile(self.h, self.pulses, self._exclude, smooth=self._smooth,
                                               totals=self._totals, bin_sums=self._bin_sums)
        return self._profile

    @property
    def n_bins(self) -> int:
        return int(self.h.shape[-1])

    def bin_of(self, range_m: float) -> float:
        """Fractional bin index of a range (bin k covers [k, k + 1), centre at k + 0.5)."""
        return (range_m - self.gate_start_m) / self.bin_width_m - 0.5

    def range_of(self, k: float) -> float:
        return self.gate_start_m + (float(k) + 0.5) * self.bin_width_m

    @classmethod
    def from_frame(cls, frame: FrameView, min_bins: int, smooth: int = 1) -> "GatedHistogram | None":
        """The histogram of ``frame`` (its ``histogram``, ``pulses``, ``gate_start_m``,
        ``bin_width_m``), or None when it is unusable: none; not (H, W, K) of the intensity
        image's shape with at least ``min_bins`` bins; not summing to the intensity image;
        negative or non-finite counts; M, the gate start or the bin width unknown; more
        detections in a pixel than pulses. Pixels with a range return are left out of the
        background profile (smoothed over ``2 smooth + 1`` bins)."""
        h = frame.histogram
        if h is None:
            return None
        intensity, pulses = frame.intensity, frame.pulses
        try:
            h = np.asarray(h)
            g0 = float("nan" if frame.gate_start_m is None else frame.gate_start_m)
            bw = float("nan" if frame.bin_width_m is None else frame.bin_width_m)
            m = None if pulses is None else float(pulses)
        except (TypeError, ValueError):
            return None
        if (h.ndim != 3 or h.shape[:2] != intensity.shape or h.shape[2] < min_bins
                or h.dtype.kind not in "uif" or m is None or not (math.isfinite(m) and m >= 1)
                or not math.isfinite(g0) or not (math.isfinite(bw) and bw > 0)):
            return None
        if h.dtype.kind == "f" and not np.isfinite(h).all():
            return None
        if h.dtype.kind != "u" and h.min() < 0:
            return None
        bin_sums = None
        if h.dtype.kind in "ui":  # one integer pass: the counts per bin, and their exact total
            bin_sums = bin_totals(h.reshape(-1, h.shape[-1]))
            total = float(bin_sums.sum())
        else:
            total = float(h.sum(dtype=np.float64))
        if abs(total - float(intensity.sum(dtype=np.float64))) > 0.5 + 1e-6 * total:
            return None  # not this frame's histogram
        if float(intensity.max()) > m:
            return None  # more detections than pulses: exposure undefined
        exclude = None if frame.range_m is None else np.isfinite(frame.range_m)
        return cls(h, int(round(m)), g0, bw, exclude, smooth, intensity, bin_sums)


def range_search(gh: GatedHistogram, aperture, k_lo: int, k_hi: int, g: int, guard: int,
                 alpha: float):
    """Best gate centre in [k_lo, k_hi] from the aperture's summed range profile.

    The counts of the ``aperture`` pixels (rows, cols slices) are summed per bin; the
    background per bin is each pixel's hazard level (from its counts outside the
    searched interval widened by ``g + guard`` bins) times its profile-weighted armed
    exposure; every window of ``2 g + 1`` bins centred in the interval is tested
    (Poisson, with the background's estimation variance folded in as effective
    counts).

    Returns (k_best, k_fractional, significant, excess): the window centre with the
    most significant excess, the excess-weighted mean bin in it, whether that excess
    passes the test (``alpha`` over the candidate windows) and its excess counts; None
    when the interval misses the gate."""
    K, M = gh.n_bins, gh.pulses
    k_lo, k_hi = max(int(k_lo), 0), min(int(k_hi), K - 1)
    if k_lo > k_hi:
        return None
    rs, cs = aperture
    hs = np.asarray(gh.h[rs, cs]).reshape(-1, K)
    lo, hi = max(k_lo - g - guard, 0), min(k_hi + g + guard + 1, K)
    outside = K - (hi - lo) >= max(K // 4, 1)
    if hs.dtype.kind in "ui":
        # counts: their sums are exact integers in any order, taken from one integral
        # image (the same numbers as the float64 sums of the other branch)
        ex = _counts_before(hs)  # (pixels, K + 1): counts in the bins before each boundary
        tot = ex[:, K]
        n_out = (ex[:, lo] + (tot - ex[:, hi])) if outside else tot.copy()
        c_k = bin_totals(hs).astype(np.float64)
        # the armed pulses max(M - before, 0) and their profile weights, in one buffer
        armed = np.subtract(M, ex[:, :K])
        np.maximum(armed, 0.0, out=armed)
        np.multiply(armed, gh.profile, out=armed)  # profile-weighted exposure
    else:
        sub = np.asarray(hs, dtype=np.float64)
        before = np.cumsum(sub, axis=1) - sub
        n_out = sub[:, :lo].sum(1) + sub[:, hi:].sum(1) if outside else sub.sum(1)
        c_k = sub.sum(0)
        armed = np.maximum(M - before, 0.0) * gh.profile  # profile-weighted exposure
    a_out = armed[:, :lo].sum(1) + armed[:, hi:].sum(1) if outside else armed.sum(1)
    haz = (n_out + 1.0) / (a_out + 1.0)
    cc = np.concatenate(([0.0], np.cumsum(c_k)))
    ks = np.arange(k_lo, k_hi + 1)
    a = np.maximum(ks - g, 0)
    b = np.minimum(ks + g + 1, K)
    # ca[:, j - 1]: the exposure of bins [0, j), up to the last window's end (a cumulative
    # sum runs in order: its first columns do not depend on the later ones)
    ca = np.cumsum(armed[:, :int(b[-1])], axis=1)
    ca_a = np.where(a > 0, ca[:, a - 1], 0.0)
    mu_px = haz[:, None] * (ca[:, b - 1] - ca_a)  # (pixels, windows)
    cw, mw = cc[b] - cc[a], mu_px.sum(0)
    vw = (mu_px * mu_px / (n_out + 1.0)[:, None]).sum(0)
    fw = np.divide(mw, mw + vw, out=np.zeros_like(mw), where=mw + vw > 0)
    z = poisson_z(fw * cw, fw * mw)
    i = int(np.argmax(z))
    kb = int(ks[i])
    p = float(poisson_sf(fw[i] * cw[i], fw[i] * mw[i]))
    significant = bool(cw[i] > mw[i] and p * len(ks) < alpha)
    # the background per bin of the best window, summed over the pixels (einsum sums
    # each bin's column over the pixels in order: the same numbers as over every bin)
    mu_k = np.einsum("p,pk->k", haz, armed[:, a[i]:b[i]])
    e = c_k[a[i]:b[i]] - mu_k
    se = float(e.sum())
    kf = float(kb)
    if se > 0:
        kf = float(np.clip((e @ np.arange(a[i], b[i])) / se, a[i], b[i] - 1))
    return kb, kf, significant, se
