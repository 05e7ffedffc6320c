"""``range-gated``: a tracker that uses the Gm-APD histogram the paper's tracker throws away.

The paper's tracker (``improved-meanshift``) works on the intensity image, the detections
per pixel summed over the whole range gate. At long range the gate-integrated background
(~1 event per pulse and pixel in daylight) buries a target that returns a few photons per
frame. Every return also has a *time*, and the target's photons sit in a few TDC bins at
its range while the background spreads over all K. This tracker keeps only the bins near
the target's predicted range, filters in (x, y, range), accumulates weak evidence over
frames and tests it against the Poisson background before it says "target".

Per frame, with a usable histogram (``frame.histogram`` (H, W, K), ``pulses`` M,
``gate_start_m``, ``bin_width_m``; see *Fallback*):

1. **Prediction**: constant-velocity filter in (x, y, R): :class:`tracker.kalman.ConstantVelocityKF`
   for the image position [px, px/frame] and :class:`RangeFilter` for the range [m,
   m/frame]. Azimuth and elevation are kept in pixel units (one pixel = ``ifov_deg``; the
   small-angle map is linear over the 1.8 deg field), so the filter is one 6-state
   constant-velocity filter whose process and measurement noise are block-diagonal per
   axis, run as its independent blocks.
2. **Range gate**: in an aperture around the predicted position (the last target extent
   plus 1 px, at least 3 x 3 px) the photon counts of the aperture pixels are summed per
   bin, the background per bin is ``h_b * r_k * A_k`` (``A_k`` the armed-pulse exposure of
   bin k, ``sum_pixels (M - detections before k)``; ``r_k`` the frame's relative
   background hazard per bin, common to all pixels, :func:`background_profile`; ``h_b``
   the pixel's hazard level from its counts outside the search interval, as
   :func:`sim.reconstruct.detect_returns` does: exact under pile-up), and the window of
   ``2 g + 1`` bins (``g = gate_halfwidth_m``) with the most significant excess within
   ``max(range_search_m, 3 sigma_R)`` of the predicted range becomes the gate when that
   excess is significant (Poisson test, ``alpha`` over the candidate windows); otherwise
   the gate stays at the predicted range. The range *measurement* comes after the
   detection (step 6): the excess-weighted mean bin of the detected region's profile
   within the gate, whenever the target was detected in it (that detection is the
   significance test; on a weak target the profile's own test rarely passes, and a filter
   fed only by it drifts off in range), with std ``range_measurement_noise_m`` after a
   detection by the current frame alone and ``gate_halfwidth_m / sqrt(3)`` (a uniform
   position in the gate) after one that needed the accumulation.
3. **Gated image**: per pixel of an observation window around the prediction, the counts
   ``G`` in the gate and the expected background ``mu0 = h_b sum_gate r_k A_k``, with
   ``h_b`` from the pixel's own counts outside the gate and a guard band (``guard_m``)
   around it. Why ``r_k``: crosstalk (a neighbour's detection fires the pixel in the same
   pulse, and the neighbours run out of armed pulses along the gate) makes the background
   hazard fall by ~5 % across the simulator's 400-bin gate at 1 event per gate; a flat
   model then sees an excess at the start of the gate, false alarms on the real
   ``elf4_long_range`` frames that the profile removes. Both
   are linear in the histogram and are one matrix product (:func:`gate_maps`). ``G``
   against ``mu0`` is the "gated intensity": background reduced by ~K / (2 g + 1) (20x for
   the default 400-bin gate).
4. **Accumulation** (track-before-detect in spirit): ``S = lambda * shift(S, v) + G``,
   ``B = lambda * shift(B, v) + mu0`` with ``lambda = decay`` and ``v`` the filter's
   velocity (bilinear shift, :func:`cv2.warpAffine`): the evidence is summed along the
   predicted motion. ``decay = 0`` disables it.
   *Effective counts*: ``S`` is a weighted sum of Poisson counts and ``B`` an estimate
   (the hazard comes from a finite number ``c_out`` of counts outside the gate, relative
   variance ``1 / (c_out + 1)``), so ``S - B`` has variance ``D + V`` with
   ``D = sum lambda^2j mu0_j`` and ``V = sum lambda^2j mu0_j^2 / (c_out,j + 1)``. The
   scale ``f = B / (D + V)`` makes ``f S`` an "effective" Poisson count of mean ``f B``
   (variance equal to the mean, :func:`effective_counts`), which the tests below use:
   ``f = 1`` for one frame with a well-known background, ``(1 + lambda)`` in the
   accumulated steady state, and ~0 on a hot pixel that fires early on every pulse and
   leaves no counts outside the gate to estimate its background from.
5. **Detection test**: in a search window around the prediction (``search_radius_px``,
   or 3 sigma of the predicted position, or the target's half extent + 2 px, at most
   ``max_search_px``), the most significant pixel and 3 x 3 sum of effective counts,
   ``p = P(Poisson(f B) >= f S)`` (regularised incomplete gamma), is a detection when
   ``p`` times the number of tests (2 scales x window pixels x range candidates) is below
   ``alpha``. The current frame alone is tested first; if it fails, the accumulated maps
   are (so a strong target uses no accumulation and has no lag). Before the accumulated
   test a consistency check resets the accumulation when the current frame's aperture
   counts are too few for the target strength the track has seen (``P(Poisson(mu0 + s/2)
   <= c) < alpha``): a bright target that has vanished leaves no stale evidence behind.
6. **Measurement**: the region is the 8-connected component of pixels whose per-pixel
   score (signed root of the Poisson likelihood ratio, ~N(0, 1) for background) exceeds
   ``k`` next to the detection (or the detection's best pixel alone). When the target spans
   ``min_resolved_px`` pixels or more (*resolved*), **Mean-Shift** on the positive gated
   excess (:func:`tracker.meanshift.mean_shift`, from the prediction, bandwidth half the
   last box + ``pad_px``) picks the component, and the target is measured as
   ``improved-meanshift`` measures it, on the intensity image: the strongest significant
   intensity region touching the window at the gated centroid, its weighted centroid
   (paper Eq. 9) and the Canny + PCA rectangle
   (:meth:`tracker.improved_meanshift.ImprovedMeanShift.rectangle`); the reported centre
   is this measurement. (Choice, measured: on ``elf4_hover_100m`` the excess-weighted
   centroid of the whole gated region, which also holds the faint arms and propellers
   that the intensity threshold leaves out, is 0.9 px from the reference centre against
   0.5 px for Eq. 9 on the intensity region.) When the intensity holds no significant
   region overlapping the gated one, the gated excess is measured the same way (its
   centroid and rectangle). Unresolved, the centroid is taken over the
   region grown by one pixel (sub-pixel position of a target smaller than a pixel), the
   box is the region's pixel extent, and the reported centre is the filter's estimate
   after the update (it averages the noisy centroids). A measurement whose Mahalanobis
   distance to the prediction exceeds ``gate_chi2`` is not used.
7. **Size**: Eq. 28 (:func:`tracker.size.size_from_extent`) with the box sides and the
   filtered range ``L`` from the histogram (not the per-pixel range image, which is NaN on
   a weak target).
8. **Coasting and loss**: without a detection the track coasts on the prediction (box of
   the last extent, ``score`` 0) for up to ``max_misses`` frames (``max_misses_unresolved`` for a sub-pixel target); then, or when the
   prediction leaves the image, it is lost and the whole frame is searched again in the
   same frame.

**Acquisition / re-acquisition** (no box needed): a search over the whole frame and the
whole gate. The histogram is summed in blocks of ``g`` bins; windows of two blocks
(~ the gate) at every block, with per-pixel background from the counts outside a guard
band around each window, are tested at 1 x 1 and 3 x 3 pixels, on the current frame and
on an exponentially weighted (``decay``) stationary accumulation of the search cubes
(realigned in range when ``gate_start_m`` moves), with the look-elsewhere factor of all
(pixel, window, scale, map) tests. The most significant cell, if below ``alpha``, gives
the range (refined as in step 2) and the first position (step 6); the filters start
there with zero velocity. ``init(frame, box)`` restricts the first search to the box's
pixels (manual start); later searches cover the whole frame.

**Fallback**: a frame without a usable histogram (none; not (H, W, K) with enough bins
for a gate, a guard band and background on both sides; not summing to the intensity
image; no ``pulses``, ``gate_start_m`` or ``bin_width_m``) is handed to an internal
:class:`~tracker.improved_meanshift.ImprovedMeanShift`, whose state is reported unchanged:
on intensity-only frames this tracker *is* ``improved-meanshift``. Its detections also
update the position filter, so a mixed sequence keeps one track.

``score``: ``1 - p * n_tests`` of the detection (the look-elsewhere-corrected p-value;
above ``1 - alpha`` for every detection), 0 while coasting or lost.

Robustness: an empty frame, an all-noise frame (no false alarm in seeded noise histograms,
tests/tracker/test_range_gated.py), NaN ranges, saturated or dead pixels, inconsistent
histograms: lost or fallback, never an exception.
"""
from __future__ import annotations

import math

import cv2
import numpy as np
from scipy.special import gammainc, gammaincc

from .base import TrackState, Tracker, as_frame, box_pixels, check_param, inside_image, register
from .improved_meanshift import ImprovedMeanShift
from .kalman import ConstantVelocityKF
from .centers import weighted_centroid
from .meanshift import mean_shift, window_slices
from .rectangle import RotatedBox
from .region import Background, Region, background, find_regions
from .size import size_from_extent

__all__ = ["RangeGatedTracker", "RangeFilter", "GatedHistogram", "gate_maps", "background_profile",
           "effective_counts", "best_cell", "poisson_z", "poisson_sf"]

_BOX3 = np.ones((3, 3), np.uint8)


# ----------------------------------------------------------------------------- helpers

class RangeFilter:
    """1-D constant-velocity Kalman filter of the range: state ``[R, vR]`` [m, m/frame].

    ``F = [[1, 1], [0, 1]]``, ``Q = q [[1/3, 1/2], [1/2, 1]]`` (white-noise acceleration of
    spectral density ``q`` [m^2/frame^3]), ``H = [1, 0]``, ``R = r^2``.
    """

    def __init__(self, r0: float, *, q: float, r: float, velocity_std: float):
        self.x = np.array([float(r0), 0.0])
        self.P = np.diag([r * r, velocity_std ** 2])
        self.Q = q * np.array([[1 / 3, 1 / 2], [1 / 2, 1.0]])
        self.r2 = r * r
        self.F = np.array([[1.0, 1.0], [0.0, 1.0]])

    @property
    def range_m(self) -> float:
        return float(self.x[0])

    @property
    def std_m(self) -> float:
        return float(math.sqrt(max(self.P[0, 0], 0.0)))

    def predict(self) -> None:
        self.x = self.F @ self.x
        self.P = self.F @ self.P @ self.F.T + self.Q

    def update(self, z: float, r: float | None = None) -> None:
        """Update with a range measurement ``z`` [m] of std ``r`` (default the filter's)."""
        r2 = self.r2 if r is None else float(r) ** 2
        s = self.P[0, 0] + r2
        K = self.P[:, 0] / s
        self.x = self.x + K * (float(z) - self.x[0])
        I_KH = np.eye(2) - np.outer(K, [1.0, 0.0])
        self.P = I_KH @ self.P @ I_KH.T + np.outer(K, K) * r2  # Joseph form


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
    n = np.asarray(n, dtype=np.float64).ravel()
    mu = np.asarray(mu, dtype=np.float64).ravel()
    d = n - mu
    cand = (mu > 0) & (d > 0)
    cand &= d * d >= (z_floor * z_floor) * mu
    if mask is not None:
        cand &= np.asarray(mask, bool).ravel()
    idx = np.flatnonzero(cand)
    if idx.size == 0:
        return None
    p = gammainc(n[idx], mu[idx])
    i = int(np.argmin(p))
    return int(idx[i]), float(p[i])


def _box3(a: np.ndarray) -> np.ndarray:
    """3 x 3 sums over the first two axes (zero outside), any trailing axes."""
    p = np.zeros((a.shape[0] + 2, a.shape[1] + 2) + a.shape[2:], a.dtype)
    p[1:-1, 1:-1] = a
    s = p[:-2] + p[1:-1] + p[2:]
    return s[:, :-2] + s[:, 1:-1] + s[:, 2:]


def _exposure_weights(rc: np.ndarray, a: int, b: int) -> np.ndarray:
    """Weights ``w_j`` with ``sum_{k=a}^{b-1} r_k (detections before bin k) = h @ w``, from
    the exclusive cumulative sum ``rc`` (K + 1,) of the profile r:
    ``w_j = sum_{k in [a, b), k > j} r_k`` (``b - a`` for ``j < a``, ``b - 1 - j`` for
    ``a <= j < b`` and 0 after, for a flat profile)."""
    j1 = np.arange(1, rc.size)
    return np.maximum(rc[b] - rc[np.maximum(j1, a)], 0.0)


def _cum(profile, K: int) -> np.ndarray:
    r = np.ones(K) if profile is None else np.asarray(profile, dtype=np.float64)
    return np.concatenate(([0.0], np.cumsum(r)))


def background_profile(h: np.ndarray, pulses: int, exclude: np.ndarray | None = None, *,
                       smooth: int = 1, prior_counts: float = 100.0,
                       totals: np.ndarray | None = None) -> np.ndarray:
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
    (the intensity image).
    """
    K = h.shape[-1]
    h2 = h.reshape(-1, K)
    n = (h2.sum(-1, dtype=np.float64) if totals is None
         else np.asarray(totals, dtype=np.float64).reshape(-1))
    keep = n > 0
    if exclude is not None:
        keep &= ~np.asarray(exclude, bool).reshape(-1)
    if keep.sum() >= 20:
        keep &= n <= np.percentile(n[keep], 95)
    if not keep.any():
        return np.ones(K)
    H = h2.sum(0, dtype=np.float64) - h2[~keep].sum(0, dtype=np.float64)
    E = keep.sum() * float(pulses) - (np.cumsum(H) - H)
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
    ind_gate = np.zeros(K)
    ind_gate[a:b] = 1.0
    ind_guard = np.zeros(K)
    ind_guard[ga:gb] = 1.0
    W = np.column_stack((ind_gate, ind_guard, np.ones(K), _exposure_weights(rc, a, b),
                         _exposure_weights(rc, ga, gb), _exposure_weights(rc, 0, K)))
    # einsum, not matmul: no BLAS threads to wake for a product this small
    r = np.einsum("pk,kc->pc", np.asarray(h, dtype=np.float64).reshape(-1, K), W)
    c_gate, c_guard, c_tot = r[:, 0], r[:, 1], r[:, 2]
    m = float(pulses)
    a_gate = np.maximum((rc[b] - rc[a]) * m - r[:, 3], 0.0)
    a_guard = np.maximum((rc[gb] - rc[ga]) * m - r[:, 4], 0.0)
    a_tot = np.maximum(rc[K] * m - r[:, 5], 0.0)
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
                 totals: np.ndarray | None = None):
        self.h = h
        self._totals = totals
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
                                               totals=self._totals)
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
    def from_frame(cls, frame, intensity: np.ndarray, pulses, min_bins: int, range_m=None,
                   smooth: int = 1) -> "GatedHistogram | None":
        h = getattr(frame, "histogram", None)
        if h is None:
            return None
        try:
            h = np.asarray(h)
            g0 = float(getattr(frame, "gate_start_m", float("nan")))
            bw = float(getattr(frame, "bin_width_m", float("nan")))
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
        total = float(h.sum(dtype=np.float64))
        if abs(total - float(intensity.sum(dtype=np.float64))) > 0.5 + 1e-6 * total:
            return None  # not this frame's histogram
        if float(intensity.max()) > m:
            return None  # more detections than pulses: exposure undefined
        exclude = None if range_m is None else np.isfinite(range_m)
        return cls(h, int(round(m)), g0, bw, exclude, smooth, intensity)


def _warp(a: np.ndarray, v) -> np.ndarray:
    """``a`` shifted by ``v`` = (dx, dy) px (bilinear, zero outside)."""
    if not (abs(v[0]) > 1e-9 or abs(v[1]) > 1e-9):
        return a
    M = np.array([[1.0, 0.0, float(v[0])], [0.0, 1.0, float(v[1])]])
    return cv2.warpAffine(a, M, (a.shape[1], a.shape[0]), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)


def _slices(center, half, shape) -> tuple[slice, slice] | None:
    """Pixels within ``half`` (hx, hy) px of ``center`` (x, y), clipped; None if off the image."""
    H, W = shape
    cx, cy = float(center[0]), float(center[1])
    if not (math.isfinite(cx) and math.isfinite(cy)):
        return None
    c0, c1 = max(int(math.floor(cx - half[0] + 0.5)), 0), min(int(math.ceil(cx + half[0] - 0.5)) + 1, W)
    r0, r1 = max(int(math.floor(cy - half[1] + 0.5)), 0), min(int(math.ceil(cy + half[1] - 0.5)) + 1, H)
    if c0 >= c1 or r0 >= r1:
        return None
    return slice(r0, r1), slice(c0, c1)


def _grow(sl: tuple[slice, slice], n: int, shape) -> tuple[slice, slice]:
    rs, cs = sl
    return (slice(max(rs.start - n, 0), min(rs.stop + n, shape[0])),
            slice(max(cs.start - n, 0), min(cs.stop + n, shape[1])))


UNRESOLVED_RUN_FOR_LONG_COAST = 10
CLUTTER_RING_PX = 3
CLUTTER_RING_RATIO = 0.5
"""A designated search skips range windows whose excess per pixel in a ring of
``CLUTTER_RING_PX`` around the first box is at least ``CLUTTER_RING_RATIO`` of that
inside it (:meth:`RangeGatedTracker._compact_windows`)."""
"""Consecutive unresolved detections after which a track coasts ``max_misses_unresolved``."""
INTENSITY_AREA_RATIO = 3.0
"""The intensity measurement of a resolved target is used when its region is at most this
many times the gated region (+ 4 px): a larger one is a wall or trees behind the target."""


def _on_border(reg, shape) -> bool:
    """Whether region ``reg`` touches the image border (a target partly outside the field)."""
    x0, y0, x1, y1 = reg.bbox
    return x0 <= 0 or y0 <= 0 or x1 >= shape[1] - 1 or y1 >= shape[0] - 1


class _Maps:
    """Accumulated maps (H, W), float64: counts ``C = sum_j lambda^j G_j``, background
    ``B = sum_j lambda^j mu0_j``, ``D = sum_j lambda^2j mu0_j`` (the Poisson variance of
    ``C``), ``V = sum_j lambda^2j var0_j`` (the variance of ``B`` as an estimate) and the
    weight ``W1 = sum_j lambda^j``; j = 0 is the current frame."""

    def __init__(self, shape):
        self.C = np.zeros(shape)
        self.B = np.zeros(shape)
        self.D = np.zeros(shape)
        self.V = np.zeros(shape)
        self.W1 = np.zeros(shape)

    @classmethod
    def single(cls, shape, G, mu0, var0, obs) -> "_Maps":
        m = cls(shape)
        m.C[obs], m.B[obs], m.D[obs], m.V[obs], m.W1[obs] = G, mu0, mu0, var0, 1.0
        return m

    def accumulate(self, decay: float, v, G, mu0, var0, obs) -> None:
        lam = decay
        self.C = lam * _warp(self.C, v)
        self.B = lam * _warp(self.B, v)
        self.D = lam * lam * _warp(self.D, v)
        self.V = lam * lam * _warp(self.V, v)
        self.W1 = lam * _warp(self.W1, v)
        self.C[obs] += G
        self.B[obs] += mu0
        self.D[obs] += mu0
        self.V[obs] += var0
        self.W1[obs] += 1.0

    def effective(self):
        """Effective Poisson counts and means at 1 x 1 and 3 x 3: (n1, m1, n3, m3)."""
        return effective_counts(self.C, self.B, self.D, self.V)


def effective_counts(C, B, D, V):
    """Scale ``f = B / (D + V)`` that makes ``f C`` an "effective" Poisson count of mean
    ``f B`` (variance equal to the mean), per cell and for 3 x 3 sums over the first two
    axes: (n1, m1, n3, m3). ``f = 0`` where nothing was observed."""
    den = D + V
    f1 = np.divide(B, den, out=np.zeros_like(B), where=den > 0)
    B3, den3 = _box3(B), _box3(den)
    f3 = np.divide(B3, den3, out=np.zeros_like(B3), where=den3 > 0)
    return f1 * C, f1 * B, f3 * _box3(C), B3 * f3


# ----------------------------------------------------------------------------- tracker

@register("range-gated")
class RangeGatedTracker(Tracker):
    """Range-gated, accumulating, range-aware tracker (see the module docstring).

    Parameters (keyword-only, defaults in brackets)
    -----------------------------------------------
    gate_halfwidth_m : float [0.75]
        Half-width g of the range gate [m] (10 bins of 7.5 cm; ~2.3 sigma of the default
        5 ns FWHM pulse with 300 ps jitter, plus a drone's depth).
    guard_m : float [1.5]
        Band on each side of the gate excluded from the background estimate [m] (pulse
        tails, the pile-up-distorted leading edge, a target's depth).
    range_search_m : float [2.5]
        Least half-width of the interval around the predicted range searched for the gate [m].
    decay : float [0.95]
        Accumulation weight lambda per frame, in [0, 1) (memory ~ 1 / (1 - lambda)
        frames); 0: no accumulation. The accumulated test gains sqrt((1 + lambda) /
        (1 - lambda)) in significance over one frame: 6.2x at 0.95, 4.4x at 0.9, 3x at
        0.8. Measured lock range on ``elf4_long_range_10kw`` seed 0: 1349 m at 0.8, 1466 m
        at 0.9 (range noise 0.001), 1500 m (the whole flight) at 0.95 (range noise 1e-4).
        The accumulation is tested only when the current frame alone does not detect the
        target, so a bright target is measured without its lag.
    alpha : float [1e-3]
        False-alarm probability per test family (detection, range, acquisition, consistency).
    k : float [3.0]
        Per-pixel score (~N(0, 1) for background) above which a pixel joins the region.
    search_radius_px : float [5.0]
        Least half-size of the search window around the predicted position [px].
    max_search_px : float [16.0]
        Largest half-size of that window [px].
    min_resolved_px : int [6]
        Regions of at least this many pixels are *resolved*: Mean-Shift, Canny + PCA
        rectangle, measured centre reported.
    pad_px : float [2.0]
        Background margin of the Mean-Shift window around the last box [px].
    process_noise : float [0.1]
        Image-plane acceleration noise q [px^2/frame^3].
    measurement_noise_px : float [0.5]
        Std of a resolved target's measured centre [px]; twice that for an unresolved
        target or a detection on the accumulation.
    init_velocity_std : float [1.0]
        Initial image-plane velocity std [px/frame].
    range_process_noise : float [1e-4]
        Range acceleration noise [m^2/frame^3] (0.01 m/frame^2 rms: 4 m/s^2 at 20
        frames/s, 100 m/s^2 at 100 frames/s). At 0.01 the range rate of a faint receding
        target was so noisy that a 20-frame coast left the gate 1.7 m off the target; at
        0.001 a coast still drifted 1.3 m in 20 frames (``elf4_recede_100m_1500m_10kw``,
        lost at 1447 m; 1498 m at 1e-4). A faster range change is re-found by the range
        search (``range_search_m``) when the target is bright enough.
    range_measurement_noise_m : float [0.3]
        Range measurement std [m].
    init_range_velocity_std : float [1.0]
        Initial range-rate std [m/frame] (20 m/s at 20 frames/s).
    gate_chi2 : float [13.8]
        Mahalanobis gate of a position measurement (99.9 % of chi^2, 2 dof).
    max_misses : int [5]
        Frames coasted without a detection before the track of a resolved target is lost.
    max_misses_unresolved : int [20]
        The same for a track whose last ``UNRESOLVED_RUN_FOR_LONG_COAST`` (10) detections
        were all unresolved (a sub-pixel, typically faint target, whose detections come
        and go with the accumulation): on ``elf4_long_range_10kw`` the lock range rose
        from 1397 m (5) to 1422 m (20) at ``decay`` 0.9. A target that shrinks as it
        leaves the field is not such a track.

    The internal ``improved-meanshift`` (fallback, rectangle) uses ``k``, ``alpha``,
    ``pad_px`` and its own defaults otherwise.
    """

    sees = ("intensity", "range", "histogram")

    def __init__(self, *, gate_halfwidth_m: float = 0.75, guard_m: float = 1.5,
                 range_search_m: float = 2.5, decay: float = 0.95, alpha: float = 1e-3,
                 k: float = 3.0, search_radius_px: float = 5.0, max_search_px: float = 16.0,
                 min_resolved_px: int = 6, pad_px: float = 2.0, process_noise: float = 0.1,
                 measurement_noise_px: float = 0.5, init_velocity_std: float = 1.0,
                 range_process_noise: float = 0.0001, range_measurement_noise_m: float = 0.3,
                 init_range_velocity_std: float = 1.0, gate_chi2: float = 13.8,
                 max_misses: int = 5, max_misses_unresolved: int = 20):
        self.gate_halfwidth_m = check_param("gate_halfwidth_m", gate_halfwidth_m)
        self.guard_m = check_param("guard_m", guard_m, strict=False)
        self.range_search_m = check_param("range_search_m", range_search_m, strict=False)
        self.decay = check_param("decay", decay, strict=False)
        if not self.decay < 1:
            raise ValueError(f"decay must be in [0, 1), got {decay!r}")
        self.alpha = check_param("alpha", alpha)
        if not self.alpha < 1:
            raise ValueError(f"alpha must be in (0, 1), got {alpha!r}")
        self.k = check_param("k", k, strict=False)
        self.search_radius_px = check_param("search_radius_px", search_radius_px, minimum=1.0,
                                            strict=False)
        self.max_search_px = check_param("max_search_px", max_search_px, minimum=self.search_radius_px,
                                         strict=False)
        self.min_resolved_px = check_param("min_resolved_px", min_resolved_px, integer=True, minimum=1,
                                           strict=False)
        self.pad_px = check_param("pad_px", pad_px, strict=False)
        self.process_noise = check_param("process_noise", process_noise)
        self.measurement_noise_px = check_param("measurement_noise_px", measurement_noise_px)
        self.init_velocity_std = check_param("init_velocity_std", init_velocity_std, strict=False)
        self.range_process_noise = check_param("range_process_noise", range_process_noise)
        self.range_measurement_noise_m = check_param("range_measurement_noise_m",
                                                     range_measurement_noise_m)
        self.init_range_velocity_std = check_param("init_range_velocity_std", init_range_velocity_std,
                                                   strict=False)
        self.gate_chi2 = check_param("gate_chi2", gate_chi2)
        self.max_misses = check_param("max_misses", max_misses, integer=True, strict=False)
        self.max_misses_unresolved = check_param("max_misses_unresolved", max_misses_unresolved,
                                                 integer=True, strict=False)
        self._ims = ImprovedMeanShift(k=self.k, alpha=self.alpha, pad_px=self.pad_px)
        self._reset()

    # -- state -------------------------------------------------------------------------
    def _reset(self) -> None:
        self._drop_track()
        self._search_maps = None  # accumulated (C, B, D, V) cubes (H, W, J), gate start, frames
        self._within = None  # the first box's pixels, searched alone for a few frames
        self._within_left = 0
        self._ifov = 1.8 / 64

    def _drop_track(self) -> None:
        self.kf: ConstantVelocityKF | None = None
        self.rf: RangeFilter | None = None
        self.misses = 0
        self.extent = np.array([1.0, 1.0])  # last box sides (w, h) [px], axis-aligned extent
        self.box: RotatedBox | None = None
        self.resolved = False
        self._unresolved_run = 0  # consecutive detections of an unresolved target
        self._last_on_border = False  # the last detected region touched the image border
        self.signal = 0.0  # per-frame target excess in the aperture [counts]
        self._acc: _Maps | None = None

    def _gate_bins(self, gh: GatedHistogram) -> tuple[int, int]:
        g = max(1, int(round(self.gate_halfwidth_m / gh.bin_width_m)))
        guard = int(math.ceil(self.guard_m / gh.bin_width_m))
        return g, guard

    def _min_bins(self, frame) -> int:
        bw = getattr(frame, "bin_width_m", None)
        try:
            bw = float(bw)
        except (TypeError, ValueError):
            return 1 << 30
        if not (math.isfinite(bw) and bw > 0):
            return 1 << 30
        g = max(1, int(round(self.gate_halfwidth_m / bw)))
        guard = int(math.ceil(self.guard_m / bw))
        return 2 * (2 * g + 1 + 2 * guard)  # the gate + guard at most half of the bins

    def _histogram(self, frame, f) -> GatedHistogram | None:
        bw = getattr(frame, "bin_width_m", None)
        try:
            smooth = max(1, int(round(self.gate_halfwidth_m / float(bw))))
        except (TypeError, ValueError, OverflowError):
            smooth = 1
        return GatedHistogram.from_frame(frame, f.intensity, f.pulses, self._min_bins(frame),
                                         f.range_m, smooth)

    # -- interface ---------------------------------------------------------------------
    def init(self, frame, box=None) -> TrackState:
        f = as_frame(frame)
        self._reset()
        gh = self._histogram(frame, f)
        if gh is None:
            st = self._ims.init(f, box)
            self._sync_fallback(st)
            return st
        within = None
        if box is not None:
            within = box_pixels(box, f.intensity.shape)
            if within is None:
                return TrackState.lost_state()
        return self._search(f, gh, within)

    def update(self, frame) -> TrackState:
        f = as_frame(frame)
        gh = self._histogram(frame, f)
        if gh is None:
            st = self._ims.update(f)
            self._sync_fallback(st)
            return st
        if self._acc is not None and self._acc.C.shape != f.intensity.shape:
            self._drop_track()  # a frame of another size: start again
        if self.kf is None:
            return self._search(f, gh, None)
        return self._track(f, gh)

    # -- fallback ------------------------------------------------------------------------
    def _sync_fallback(self, st: TrackState) -> None:
        """Keep the (x, y, R) track in step with the intensity-only tracker's output."""
        self._acc = None
        self._search_maps = None
        if st.lost or st.center_px is None:
            if self.kf is not None:
                self.kf.predict()
                if self.rf is not None:
                    self.rf.predict()
                self.misses += 1
                if self.misses > self.max_misses:
                    self._drop_track()
            return
        z = np.asarray(st.center_px, dtype=np.float64)
        if self.kf is None:
            self.kf = self._new_xy(z)
        else:
            self.kf.predict()
            self.kf.update(z)
            if self.rf is not None:
                self.rf.predict()
        L = self._ims.last_range
        if L is not None and np.isfinite(L) and L > 0:
            if self.rf is None:
                self.rf = self._new_range(L)
            else:
                self.rf.update(L)
        self.misses = 0

    def _new_xy(self, z) -> ConstantVelocityKF:
        return ConstantVelocityKF(z, q=self.process_noise, r=self.measurement_noise_px,
                                  velocity_std=self.init_velocity_std)

    def _new_range(self, r0: float) -> RangeFilter:
        return RangeFilter(r0, q=self.range_process_noise, r=self.range_measurement_noise_m,
                           velocity_std=self.init_range_velocity_std)

    # -- range ---------------------------------------------------------------------------
    def _range_search(self, gh: GatedHistogram, aperture, k_lo: int, k_hi: int):
        """Best gate centre in [k_lo, k_hi] from the aperture's summed range profile.

        Returns (k_best, k_fractional, significant, excess): the window centre with the
        most significant excess, the excess-weighted mean bin in it, whether that excess
        passes the test (``alpha`` over the candidate windows) and its excess counts; None
        when the interval misses the gate."""
        g, guard = self._gate_bins(gh)
        K, M = gh.n_bins, gh.pulses
        k_lo, k_hi = max(int(k_lo), 0), min(int(k_hi), K - 1)
        if k_lo > k_hi:
            return None
        rs, cs = aperture
        sub = np.asarray(gh.h[rs, cs], dtype=np.float64).reshape(-1, K)
        before = np.cumsum(sub, axis=1) - sub
        armed = np.maximum(M - before, 0.0) * gh.profile  # profile-weighted exposure
        lo, hi = max(k_lo - g - guard, 0), min(k_hi + g + guard + 1, K)
        if K - (hi - lo) >= max(K // 4, 1):
            n_out = sub[:, :lo].sum(1) + sub[:, hi:].sum(1)
            a_out = armed[:, :lo].sum(1) + armed[:, hi:].sum(1)
        else:
            n_out, a_out = sub.sum(1), armed.sum(1)
        haz = (n_out + 1.0) / (a_out + 1.0)
        c_k = sub.sum(0)
        mu_k = np.einsum("p,pk->k", haz, armed)
        cc = np.concatenate(([0.0], np.cumsum(c_k)))
        ca = np.concatenate((np.zeros((armed.shape[0], 1)), np.cumsum(armed, axis=1)), axis=1)
        ks = np.arange(k_lo, k_hi + 1)
        a = np.maximum(ks - g, 0)
        b = np.minimum(ks + g + 1, K)
        mu_px = haz[:, None] * (ca[:, b] - ca[:, a])  # (pixels, windows)
        cw, mw = cc[b] - cc[a], mu_px.sum(0)
        vw = (mu_px * mu_px / (n_out + 1.0)[:, None]).sum(0)
        fw = np.divide(mw, mw + vw, out=np.zeros_like(mw), where=mw + vw > 0)
        z = poisson_z(fw * cw, fw * mw)
        i = int(np.argmax(z))
        kb = int(ks[i])
        p = float(poisson_sf(fw[i] * cw[i], fw[i] * mw[i]))
        significant = bool(cw[i] > mw[i] and p * len(ks) < self.alpha)
        e = c_k[a[i]:b[i]] - mu_k[a[i]:b[i]]
        se = float(e.sum())
        kf = float(kb)
        if se > 0:
            kf = float(np.clip((e @ np.arange(a[i], b[i])) / se, a[i], b[i] - 1))
        return kb, kf, significant, se

    def _aperture(self, center, shape):
        half = (max(self.extent[0] / 2 + 1.0, 1.5), max(self.extent[1] / 2 + 1.0, 1.5))
        return _slices(center, half, shape)

    # -- detection -----------------------------------------------------------------------
    def _test(self, maps: _Maps, roi, n_extra: float):
        """Most significant 1 x 1 / 3 x 3 cell of ``maps`` in ``roi``:
        (row, col, corrected p) or None."""
        rs, cs = roi
        n1, m1, n3, m3 = maps.effective()
        width = cs.stop - cs.start
        trials = 2.0 * (rs.stop - rs.start) * width * max(n_extra, 1.0) * (2.0 if self.decay > 0 else 1.0)
        best = None
        for n, m in ((n1, m1), (n3, m3)):
            cell = best_cell(n[rs, cs], m[rs, cs])
            if cell is None:
                continue
            r, c = divmod(cell[0], width)
            p = cell[1] * trials
            if best is None or p < best[2]:
                best = (r + rs.start, c + cs.start, p)
        if best is None or not best[2] < self.alpha:
            return None
        return best

    def _measure(self, maps: _Maps, obs, peak, anchor=None):
        """Region, centre and excess of the detection at ``peak`` (row, col).

        Returns (center (2,), Region, resolved, per-frame excess in the aperture)."""
        shape = maps.C.shape
        n1, m1, _, _ = maps.effective()
        rs, cs = obs
        z = poisson_z(n1[rs, cs], m1[rs, cs])
        E = maps.C - maps.B  # excess (accumulated units)
        above = (z > self.k).astype(np.uint8)
        n_lab, labels = cv2.connectedComponents(above, connectivity=8, ltype=cv2.CV_32S)
        r0, c0 = rs.start, cs.start
        pr, pc = peak
        if anchor is None:
            anchor = (slice(max(pr - 1, 0), pr + 2), slice(max(pc - 1, 0), pc + 2))
        ar = slice(max(anchor[0].start, rs.start) - r0, min(anchor[0].stop, rs.stop) - r0)
        ac = slice(max(anchor[1].start, cs.start) - c0, min(anchor[1].stop, cs.stop) - c0)
        mask_sub = None
        if n_lab > 1 and ar.start < ar.stop and ac.start < ac.stop:
            cand = np.unique(labels[ar, ac])
            cand = cand[cand > 0]
            if cand.size:
                Es = E[rs, cs]
                sums = [float(Es[labels == lab].sum()) for lab in cand]
                mask_sub = labels == cand[int(np.argmax(sums))]
        if mask_sub is None:  # no pixel above k next to the detection: its best pixel
            win = (slice(max(pr - 1, rs.start), min(pr + 2, rs.stop)),
                   slice(max(pc - 1, cs.start), min(pc + 2, cs.stop)))
            zz = z[win[0].start - r0:win[0].stop - r0, win[1].start - c0:win[1].stop - c0]
            j = int(np.argmax(zz))
            rr, cc = divmod(j, zz.shape[1])
            mask_sub = np.zeros(z.shape, bool)
            mask_sub[win[0].start - r0 + rr, win[1].start - c0 + cc] = True
        mask = np.zeros(shape, bool)
        mask[rs, cs] = mask_sub
        npx = int(mask.sum())
        resolved = npx >= self.min_resolved_px
        wmask = mask if resolved else cv2.dilate(mask.view(np.uint8), _BOX3).astype(bool)
        wts = np.where(wmask, np.maximum(E, 0.0), 0.0)
        sw = wts.sum()
        ys, xs = np.nonzero(mask)
        if sw > 0:
            center = np.array([(wts.sum(axis=0) @ np.arange(shape[1])) / sw,
                               (wts.sum(axis=1) @ np.arange(shape[0])) / sw])
        else:
            center = np.array([xs.mean(), ys.mean()], dtype=np.float64)
        bbox = (int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max()))
        ev = E[mask]
        e3 = _box3(E)[mask]
        reg = Region(mask=mask, bbox=bbox, n_pixels=npx, signal=float(ev.sum()),
                     excess=float(ev.sum()), peak=float(ev.max()), peak3=float(e3.max()),
                     trials=float(z.size), background=Background(0.0, 1.0, False))
        x0, y0, x1, y1 = bbox
        ap = (slice(max(y0 - 1, 0), y1 + 2), slice(max(x0 - 1, 0), x1 + 2))
        w1 = maps.W1[ap]
        per_frame = float(E[ap].sum() / max(float(w1.max()) if w1.size else 1.0, 1.0))
        return center, reg, resolved, per_frame

    def _resolved_measure(self, f, center, reg: Region):
        """Centre and box of a resolved target measured as ``improved-meanshift`` does, on
        the intensity image: the strongest significant intensity region (:mod:`tracker.region`)
        touching the window at ``center`` (half the gated region's extent + ``pad_px``),
        its weighted centroid (Eq. 9) and Canny + PCA rectangle. None when there is no such
        region or it does not overlap the gated region ``reg`` (then the gated excess is
        measured instead)."""
        x0, y0, x1, y1 = reg.bbox
        bw = ((x1 - x0 + 1) / 2 + self.pad_px, (y1 - y0 + 1) / 2 + self.pad_px)
        within = window_slices(center, bw, f.intensity.shape)
        if within is None:
            return None
        regs = find_regions(f.intensity, k=self.k, alpha=self.alpha, bg=background(f.intensity),
                            within=within, max_regions=1)
        if not regs or not (regs[0].mask & reg.mask).any():
            return None
        if regs[0].mask.sum() > INTENSITY_AREA_RATIO * reg.mask.sum() + 4:
            return None  # the intensity region is a surface behind the gated target
        c = weighted_centroid(f.intensity, regs[0])
        if c is None:
            return None
        c = np.asarray(c, dtype=np.float64)
        return c, self._ims.rectangle(f.intensity, regs[0], c)

    def _box_from(self, E: np.ndarray, reg: Region, center, resolved: bool) -> RotatedBox:
        if resolved:
            try:
                box = self._ims.rectangle(E.astype(np.float32), reg, center)
            except (ValueError, cv2.error):
                box = None
            if box is not None and box.w > 0 and box.h > 0:
                return box
        x0, y0, x1, y1 = reg.bbox
        return RotatedBox(np.asarray(center, dtype=np.float64), float(x1 - x0 + 1),
                          float(y1 - y0 + 1), 0.0)

    def _state(self, center, score: float, *, sized: bool = False) -> TrackState:
        """The reported state at ``center``; a size (Eq. 28) only when ``sized``: a
        resolved target detected in this frame alone, measured by its intensity
        rectangle (Canny + PCA) or, where the intensity image does not show it, by the
        rectangle of its gated excess. A coasted box, one from the accumulation or an
        unresolved target's pixel extent is no size measurement: reporting them raised
        the mean H error on ``elf4_hover_100m`` from 60 to 64 mm (``improved-meanshift``
        57 mm over the frames it reports; fraction of frames under 25 mm: 0.090 against
        0.080, seed 0)."""
        c = np.asarray(center, dtype=np.float64)
        if self.box is not None:
            box = RotatedBox(c, self.box.w, self.box.h, self.box.theta)
        else:
            box = RotatedBox(c, float(self.extent[0]), float(self.extent[1]), 0.0)
        size = None
        if sized and self.rf is not None and self.rf.range_m > 0 and self._ifov > 0:
            size = size_from_extent(box.w, box.h, self.rf.range_m, self._ifov)
        return TrackState(c, box.corners, size, False, float(min(max(score, 0.0), 1.0)))

    def _remember(self, reg: Region, box: RotatedBox, resolved: bool, per_frame: float) -> None:
        x0, y0, x1, y1 = reg.bbox
        self.extent = np.array([x1 - x0 + 1.0, y1 - y0 + 1.0])
        self.box = box
        self.resolved = resolved
        self._unresolved_run = 0 if resolved else self._unresolved_run + 1
        self.signal = per_frame if self.signal <= 0 else 0.5 * (self.signal + per_frame)

    # -- acquisition ---------------------------------------------------------------------
    def _search_cubes(self, gh: GatedHistogram):
        """Window counts and background (H, W, J) for windows of two blocks of g bins."""
        g, guard = self._gate_bins(gh)
        H, W, K = gh.h.shape
        s = g
        nb = -(-K // s)
        if K % s:
            hp = np.zeros((H, W, nb * s), np.float32)
            hp[..., :K] = gh.h
        else:
            hp = gh.h
        # per block b: counts, and the profile-weighted exposure
        # sum_{k in b} r_k (M - before_k) = rho_b (M - before_b) - sum_{j in b} h_j omega_j,
        # rho_b = sum_{k in b} r_k, omega_j = sum_{k in b, k > j} r_k (0 on padded bins)
        rp = np.zeros(nb * s)
        rp[:K] = gh.profile
        rcp = np.concatenate(([0.0], np.cumsum(rp)))
        ends = np.repeat(np.arange(1, nb + 1) * s, s)
        omega = (rcp[ends] - rcp[1:]).reshape(nb, s)
        rho = rcp[np.arange(1, nb + 1) * s] - rcp[np.arange(nb) * s]
        h4 = hp.reshape(H * W, nb, s).astype(np.float32)
        hb = h4.sum(-1).reshape(H, W, nb)
        inner = np.einsum("pbs,bs->pb", h4, omega.astype(np.float32)).reshape(H, W, nb)
        before = np.cumsum(hb, axis=-1) - hb
        M = np.float32(gh.pulses)
        ab = np.maximum(rho.astype(np.float32) * (M - before) - inner, np.float32(0.0))
        # cumulative sums, held constant beyond the gate's ends, so that every window and
        # guard band is a difference of two slices
        wb = 2
        J = nb - wb + 1
        gbk = int(math.ceil(guard / s))
        zero = np.zeros((H, W, 1), np.float32)

        def cum(x):
            c = np.concatenate((zero, np.cumsum(x, -1)), -1)
            return np.concatenate((np.repeat(c[..., :1], gbk, -1), c, np.repeat(c[..., -1:], gbk, -1)), -1)

        cc, ca = cum(hb), cum(ab)
        o = gbk  # offset of block boundary 0
        c_win = cc[..., o + wb:o + wb + J] - cc[..., o:o + J]
        a_win = np.maximum(ca[..., o + wb:o + wb + J] - ca[..., o:o + J], c_win)
        gw = 2 * gbk + wb
        c_out = np.maximum(cc[..., -1:] - (cc[..., gw:gw + J] - cc[..., :J]), np.float32(0.0))
        a_out = np.maximum(ca[..., -1:] - (ca[..., gw:gw + J] - ca[..., :J]), np.float32(0.0))
        mu = (c_out + np.float32(1.0)) / (a_out + np.float32(1.0)) * a_win
        var = mu * mu / (c_out + np.float32(1.0))
        j = np.arange(J)
        centres = j * s + wb * s / 2.0 - 0.5  # fractional bin at the window's centre
        return c_win, mu, var, centres, s

    def _compact_windows(self, c_win, mu, sel) -> np.ndarray:
        """(H, W, J) cells of a designated search (``sel``, the first box's pixels) whose
        range window holds a compact return: a window whose mean excess per pixel in a
        ring of ``CLUTTER_RING_PX`` around the box is at least ``CLUTTER_RING_RATIO`` of
        that inside it is an extended surface around the target (a wall, a tree line)
        and is not searched; the target in front of it returns at its own range."""
        shape = sel.shape
        rows, cols = np.nonzero(sel)
        box = (slice(rows.min(), rows.max() + 1), slice(cols.min(), cols.max() + 1))
        ring = np.zeros(shape, bool)
        ring[_grow(box, CLUTTER_RING_PX, shape)] = True
        ring &= ~sel
        ok = np.ones(c_win.shape[-1], bool)
        if ring.any():
            e = c_win - mu
            e_in, e_ring = e[sel].mean(axis=0), e[ring].mean(axis=0)
            ok = ~((e_in > 0) & (e_ring >= CLUTTER_RING_RATIO * e_in))
        return sel[..., None] & ok[None, None, :]

    def _search(self, f, gh: GatedHistogram, within) -> TrackState:
        """Full-frame (or ``within`` the first box) search over position and range."""
        self._drop_track()
        self._ifov = f.ifov_deg
        if within is not None:
            self._within, self._within_left = within, self.max_misses + 1
        elif self._within is not None:
            self._within_left -= 1
            if self._within_left <= 0:
                self._within = None
        c_win, mu, var, centres, step = self._search_cubes(gh)
        shape = f.intensity.shape
        cubes = [(c_win, mu, mu, var)]  # (C, B, D, V) as in _Maps
        sm = self._search_maps
        if self.decay > 0:
            if sm is not None and sm[0].shape == c_win.shape:
                *acc, g0, n_acc = sm
                shift = int(round((gh.gate_start_m - g0) / (gh.bin_width_m * step)))
                if shift:  # the gate moved: realign the cubes in range
                    for a in acc:
                        a[:] = np.roll(a, -shift, axis=-1)
                        if shift > 0:
                            a[..., -shift:] = 0.0
                        else:
                            a[..., :-shift] = 0.0
                    g0 += shift * gh.bin_width_m * step
                lam = self.decay
                C, B, D, V = acc
                acc = [lam * C + c_win, lam * B + mu, lam * lam * D + mu, lam * lam * V + var]
                n_acc += 1
            else:
                acc, g0, n_acc = [c_win, mu, mu.copy(), var], gh.gate_start_m, 1
            self._search_maps = (*acc, g0, n_acc)
            if n_acc > 1:
                cubes.append(tuple(acc))
        sel = np.zeros(shape, bool)
        if self._within is not None:
            sel[self._within] = True
        else:
            sel[:] = True
        n_sel = int(sel.sum())
        trials = 2.0 * n_sel * c_win.shape[-1] * len(cubes)
        best = None
        cell_mask = None if self._within is None else self._compact_windows(c_win, mu, sel)
        for ci, cube in enumerate(cubes):
            n1, m1, n3, m3 = effective_counts(*cube)
            for n, m in ((n1, m1), (n3, m3)):
                cell = best_cell(n, m, cell_mask)
                if cell is None:
                    continue
                r, c, jj = np.unravel_index(cell[0], n.shape)
                p = cell[1] * trials
                if best is None or p < best[0]:
                    best = (p, int(r), int(c), int(jj), ci)
        if best is None or not best[0] < self.alpha:
            return TrackState.lost_state()
        p, r, c, jj, ci = best
        # range: refine at bin resolution in the 3 x 3 aperture around the cell
        ap = _slices((c, r), (1.5, 1.5), shape)
        kc = centres[jj]
        g, guard = self._gate_bins(gh)
        rng = self._range_search(gh, ap, int(math.floor(kc - step)), int(math.ceil(kc + step)))
        if rng is not None and rng[2]:
            k_gate, k_meas = rng[0], rng[1]
        else:
            k_gate, k_meas = int(round(kc)), kc
        roi = _slices((c, r), (self.max_search_px, self.max_search_px), shape)
        obs = _grow(roi, 1, shape)
        G, mu0, var0 = gate_maps(gh.h[obs], gh.pulses, k_gate - g, k_gate + g + 1, guard, gh.profile)
        single = _Maps.single(shape, G, mu0, var0, obs)
        det = self._test(single, roi, 1.0)
        if det is not None:
            maps, peak = single, det[:2]
        else:  # found on the accumulated search cubes: measure on their slice
            maps = _Maps(shape)
            maps.C, maps.B, maps.D, maps.V = (a[..., jj].copy() for a in cubes[ci])
            lam = self.decay
            maps.W1[:] = (1.0 - lam ** self._search_maps[-1]) / (1.0 - lam) if ci else 1.0
            peak = (r, c)
        center, reg, resolved, per_frame = self._measure(maps, obs if det is not None else
                                                         (slice(0, shape[0]), slice(0, shape[1])), peak)
        if _on_border(reg, shape):  # entering or leaving the field: wait until it is whole
            return TrackState.lost_state()
        self._search_maps = None
        self._within = None
        im = self._resolved_measure(f, center, reg) if (resolved and det is not None) else None
        if im is not None:
            center, box = im
        else:
            box = self._box_from(maps.C - maps.B, reg, center, resolved and det is not None)
        self.kf = self._new_xy(center)
        self.rf = self._new_range(gh.range_of(k_meas))
        self._acc = single
        self._remember(reg, box, resolved, per_frame)
        return self._state(center, 1.0 - p, sized=im is not None or (resolved and det is not None))

    # -- tracking ------------------------------------------------------------------------
    def _track(self, f, gh: GatedHistogram) -> TrackState:
        shape = f.intensity.shape
        self._ifov = f.ifov_deg
        kf, rf = self.kf, self.rf
        kf.predict()
        if rf is not None:
            rf.predict()
        pos = kf.position
        if not inside_image(pos, shape):
            return self._search(f, gh, None)
        g, guard = self._gate_bins(gh)
        K = gh.n_bins
        # 2. range gate
        ap = self._aperture(pos, shape)
        rng = None
        if rf is None:  # range unknown (after intensity-only frames): search the whole gate
            if ap is not None:
                rng = self._range_search(gh, ap, 0, K - 1)
            if rng is None or not rng[2]:
                return self._miss(f, gh)
            rf = self.rf = self._new_range(gh.range_of(rng[1]))
            rng = None
            kp, delta = gh.bin_of(rf.range_m), 0.0
        else:
            kp = gh.bin_of(rf.range_m)
            delta = min(max(self.range_search_m, 3.0 * rf.std_m) / gh.bin_width_m, K / 4.0)
            if ap is not None and -g <= kp <= K - 1 + g:
                rng = self._range_search(gh, ap, int(math.floor(kp - delta)), int(math.ceil(kp + delta)))
        if rng is not None and rng[2]:
            k_gate = rng[0]
            n_range = max(2.0 * delta / (g + 1), 1.0)
        else:
            k_gate = int(round(min(max(kp, 0), K - 1)))
            n_range = 1.0
        # 3. gated maps in the observation window
        sx, sy = math.sqrt(max(kf.P[0, 0], 0.0)), math.sqrt(max(kf.P[1, 1], 0.0))
        half = (min(max(self.search_radius_px, 3 * sx, self.extent[0] / 2 + 2), self.max_search_px),
                min(max(self.search_radius_px, 3 * sy, self.extent[1] / 2 + 2), self.max_search_px))
        roi = _slices(pos, half, shape)
        if roi is None:
            return self._miss(f, gh)
        obs = _grow(roi, 1, shape)
        G, mu0, var0 = gate_maps(gh.h[obs], gh.pulses, k_gate - g, k_gate + g + 1, guard, gh.profile)
        single = _Maps.single(shape, G, mu0, var0, obs)
        # 4. accumulation along the predicted motion
        v = kf.x[2:4]
        if self.decay > 0 and self._acc is not None:
            self._acc.accumulate(self.decay, v, G, mu0, var0, obs)
        else:
            self._acc = single
        # 5. detection: the current frame, then the accumulation
        anchor = None
        if self.resolved:
            bw = (self.extent[0] / 2 + self.pad_px, self.extent[1] / 2 + self.pad_px)
            ms = mean_shift(np.maximum(single.C - single.B, 0.0), pos, bw)
            if ms is not None:
                anchor = window_slices(ms[0], bw, shape)
        det, maps = self._test(single, roi, n_range), single
        if det is None and self.decay > 0:
            if not self._consistent(single, pos, shape):
                self._acc = single
            elif self._acc is not single:
                det, maps = self._test(self._acc, roi, n_range), self._acc
        if det is None:
            return self._miss(f, gh)
        center, reg, resolved, per_frame = self._measure(maps, obs, det[:2], anchor)
        single_det = maps is single
        im = self._resolved_measure(f, center, reg) if (resolved and single_det) else None
        on_border = _on_border(reg, shape)
        if im is None and (self.resolved or not single_det) and on_border:
            return self._leaving()
        self._last_on_border = on_border
        if im is not None:
            center = im[0]
        # an unresolved or accumulated centroid is noisier than a resolved one
        r = self.measurement_noise_px * (1.0 if (resolved and single_det) else 2.0)
        kf.R = np.eye(2) * r * r
        if kf.mahalanobis2(center) > self.gate_chi2:
            return self._miss(f, gh)
        kf.update(center)
        self.misses = 0
        # range on the detected region's pixels, within the gate: the detection in this
        # gate is the significance test, so the profile's excess centroid is a measurement
        x0, y0, x1, y1 = reg.bbox
        ref = self._range_search(gh, (slice(max(y0 - 1, 0), y1 + 2), slice(max(x0 - 1, 0), x1 + 2)),
                                 k_gate - g, k_gate + g)
        if ref is not None and ref[3] > 0:
            # a detection on the accumulation says little about this frame's profile: its
            # centroid is then given the std of a uniform position in the gate
            r_std = (self.range_measurement_noise_m if single_det else
                     max(self.range_measurement_noise_m, self.gate_halfwidth_m / math.sqrt(3.0)))
            rf.update(gh.range_of(ref[1]), r_std)
        elif rng is not None and rng[2]:
            rf.update(gh.range_of(rng[1]))
        box = im[1] if im is not None else self._box_from(maps.C - maps.B, reg, center,
                                                          resolved and single_det)
        self._remember(reg, box, resolved, per_frame)
        report = center if (resolved and single_det) else kf.position
        return self._state(report, 1.0 - det[2], sized=im is not None or (resolved and single_det))

    def _consistent(self, single: _Maps, pos, shape) -> bool:
        """False when the frame's aperture counts are too few for the track's signal."""
        if not self.signal > 0:
            return True
        ap = self._aperture(pos, shape)
        if ap is None:
            return True
        c, mu = float(single.C[ap].sum()), float(single.B[ap].sum())
        lam = mu + 0.5 * self.signal
        if not lam > 0:
            return True
        p = float(gammaincc(c + 1.0, lam))  # P(Poisson(lam) <= c)
        return p >= self.alpha

    def _leaving(self) -> TrackState:
        """A region on the image border that the intensity measurement does not find,
        of a resolved target or found only in the accumulation: the target is leaving the
        field, the gated centroid of what is left is biased inwards and the accumulated
        evidence is that of frames before. The filter coasts on its prediction
        (no update) and the target is reported lost, as ``improved-meanshift`` does, until
        it is whole again; after ``max_misses`` such frames the track is dropped."""
        self.misses += 1
        if self.misses > self.max_misses:
            self._drop_track()
        return TrackState.lost_state()

    def _miss(self, f, gh: GatedHistogram) -> TrackState:
        if self._last_on_border:  # it was leaving the field: do not coast it on the border
            return self._leaving()
        self.misses += 1
        pos = self.kf.position
        faint = self._unresolved_run >= UNRESOLVED_RUN_FOR_LONG_COAST
        limit = self.max_misses_unresolved if faint else self.max_misses
        if self.misses > limit or not inside_image(pos, f.intensity.shape):
            return self._search(f, gh, None)
        return self._state(pos, 0.0)
