"""Mean-Shift (paper Sec. 3.1, docs/trackers.md#mean-shift) and the classical ``meanshift`` tracker.

Algorithm (Comaniciu, Ramesh & Meer, CVPR 2000, as the paper writes it):

* Kernel: Epanechnikov, profile ``k(r^2) = 1 - r^2`` for ``r^2 < 1`` (constant factors
  drop out after normalisation), ``r^2 = ((x - y_x) / h_x)^2 + ((y - y_y) / h_y)^2`` with
  the bandwidth (half-axes) ``h = (h_x, h_y)`` [px]: an elliptical window. Its derivative
  profile ``g = -k'`` is 1 inside the window, so each step is a weighted mean of the
  window's pixels.
* Feature: grey-level histogram of ``n_bins`` bins (16 by default) over ``[0, scale)``,
  ``b(x) = floor(I(x) * n_bins / scale)`` clipped to the last bin; ``scale`` is the
  template's peak intensity (fixed at init), so the bins follow the target's own
  brightness whatever the detections-per-frame scale.
* Template ``q_u = C sum_i k(r_i^2) delta[b(x_i) - u]`` at the initial centre; candidate
  ``p_u(y)`` likewise at ``y``; similarity ``rho = sum_u sqrt(p_u q_u)`` (Bhattacharyya).
* Weights ``w_i = sum_u sqrt(q_u / p_u(y0)) delta[b(x_i) - u]`` (0 for bins with p_u = 0,
  which no pixel of the window then holds); step ``y1 = sum x_i w_i g / sum w_i g``;
  iterate from the previous centre until ``|y1 - y0| < eps_px`` or ``max_iter`` steps.
* Not in the paper and not done: Comaniciu's step halving when rho decreases.

Accuracy: with a window larger than the target, the kernel histogram hardly changes
while the target stays inside it, so the Bhattacharyya surface is flat near the mode and
the iteration stops up to ~1 px from the target's centre (window 2 px wider than a
12 x 8 px target; a few tenths of a pixel for a window the target's size; tested). The
classical tracker reports that mode; ``improved-meanshift`` reports the weighted centroid.

:func:`mean_shift` is the same iteration on a fixed weight image (a back-projection), the
form ``cv2.meanShift`` implements; tests/tracker/test_meanshift.py compares the two.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .base import (FrameView, TrackState, Tracker, as_frame, box_corners, box_pixels, check_param,
                   register)
from .rectangle import rotated_corners
from .region import Background, background, find_regions

__all__ = ["Window", "window", "window_slices", "grey_bins", "kernel_histogram", "bhattacharyya",
           "HistogramModel", "histogram_mean_shift", "mean_shift", "signal_in_window", "MeanShift"]


@dataclass(frozen=True)
class Window:
    """Pixels of a kernel window: ``rows``/``cols`` slices of its bounding box, pixel
    coordinates ``xs`` (cols,) and ``ys`` (rows,), ``r2`` (rows, cols) normalised squared
    distance to the centre and ``inside`` (rows, cols) bool, the kernel's support."""

    rows: slice
    cols: slice
    xs: np.ndarray
    ys: np.ndarray
    r2: np.ndarray
    inside: np.ndarray


def window(center, bandwidth, shape, *, support: str = "ellipse") -> Window | None:
    """Kernel window at ``center`` (x, y) with half-axes ``bandwidth`` (h_x, h_y) [px].

    ``support="ellipse"``: pixels with ``r^2 < 1`` (Epanechnikov support).
    ``support="rect"``: pixels with ``-h <= x - c < h`` on each axis (a flat 2h x 2h box,
    what ``cv2.meanShift`` uses). None when no pixel of the image is inside.
    """
    cx, cy = float(center[0]), float(center[1])
    hx, hy = float(bandwidth[0]), float(bandwidth[1])
    H, W = shape
    c0, c1 = max(int(np.ceil(cx - hx)), 0), min(int(np.floor(cx + hx)) + 1, W)
    r0, r1 = max(int(np.ceil(cy - hy)), 0), min(int(np.floor(cy + hy)) + 1, H)
    if c0 >= c1 or r0 >= r1:
        return None
    xs = np.arange(c0, c1, dtype=np.float64)
    ys = np.arange(r0, r1, dtype=np.float64)
    dx = (xs - cx) / hx
    dy = (ys - cy) / hy
    r2 = dy[:, None] ** 2 + dx[None, :] ** 2
    if support == "ellipse":
        inside = r2 < 1.0
    elif support == "rect":
        inside = ((dy >= -1.0) & (dy < 1.0))[:, None] & ((dx >= -1.0) & (dx < 1.0))[None, :]
    else:
        raise ValueError(f"support must be 'ellipse' or 'rect', got {support!r}")
    if not inside.any():
        return None
    return Window(slice(r0, r1), slice(c0, c1), xs, ys, r2, inside)


def window_slices(center, bandwidth, shape) -> tuple[slice, slice] | None:
    """(rows, cols) slices of the kernel window's bounding box, clipped to the image;
    None when it misses the image."""
    cx, cy = float(center[0]), float(center[1])
    hx, hy = float(bandwidth[0]), float(bandwidth[1])
    H, W = shape
    c0, c1 = max(math.ceil(cx - hx), 0), min(math.floor(cx + hx) + 1, W)
    r0, r1 = max(math.ceil(cy - hy), 0), min(math.floor(cy + hy) + 1, H)
    if c0 >= c1 or r0 >= r1:
        return None
    return slice(r0, r1), slice(c0, c1)


def grey_bins(intensity: np.ndarray, scale: float, n_bins: int) -> np.ndarray:
    """Bin index ``b(x) = floor(I * n_bins / scale)`` clipped to [0, n_bins - 1], int64."""
    b = np.minimum(np.asarray(intensity, dtype=np.float32), np.float32(scale))  # no overflow
    b *= np.float32(n_bins / scale)
    np.maximum(b, 0, out=b)
    np.minimum(b, n_bins - 1, out=b)
    return b.astype(np.intp)  # astype truncates: floor for b >= 0


def kernel_histogram(bins: np.ndarray, win: Window, n_bins: int) -> np.ndarray | None:
    """Epanechnikov-weighted, normalised histogram ``p_u`` of the window (None if empty)."""
    b = bins[win.rows, win.cols][win.inside]
    k = 1.0 - win.r2[win.inside]  # k(r^2) = 1 - r^2
    p = np.bincount(b, weights=k, minlength=n_bins)
    s = p.sum()
    return p / s if s > 0 else None


_COORD = np.arange(4096, dtype=np.float64)


def _profile(cx: float, cy: float, hx: float, hy: float, shape):
    """Epanechnikov profile ``k = max(1 - r^2, 0)`` on the window's bounding box:
    (rows, cols, xs, ys, k), or None when the box misses the image (the fast path of
    :func:`window` for the histogram iteration; ``k > 0`` is the support)."""
    global _COORD
    H, W = shape
    if max(H, W) > _COORD.size:
        _COORD = np.arange(max(H, W), dtype=np.float64)
    c0, c1 = max(math.ceil(cx - hx), 0), min(math.floor(cx + hx) + 1, W)
    r0, r1 = max(math.ceil(cy - hy), 0), min(math.floor(cy + hy) + 1, H)
    if c0 >= c1 or r0 >= r1:
        return None
    xs, ys = _COORD[c0:c1], _COORD[r0:r1]
    dx, dy = (xs - cx) * (1.0 / hx), (ys - cy) * (1.0 / hy)
    k = 1.0 - np.add.outer(dy * dy, dx * dx)
    np.maximum(k, 0.0, out=k)
    return slice(r0, r1), slice(c0, c1), xs, ys, k


def bhattacharyya(p: np.ndarray, q: np.ndarray) -> float:
    """Bhattacharyya coefficient ``rho = sum_u sqrt(p_u q_u)`` in [0, 1]."""
    return float(np.sqrt(p * q).sum())


@dataclass(frozen=True)
class HistogramModel:
    """Target model: histogram ``q`` (n_bins,), bin ``scale``, kernel ``bandwidth`` (h_x, h_y)."""

    q: np.ndarray
    scale: float
    bandwidth: tuple[float, float]

    @property
    def n_bins(self) -> int:
        return int(self.q.size)

    @classmethod
    def build(cls, intensity: np.ndarray, center, bandwidth, scale: float, n_bins: int):
        """Template at ``center``; None when the window is empty."""
        win = window(center, bandwidth, intensity.shape)
        if win is None:
            return None
        q = kernel_histogram(grey_bins(intensity, scale, n_bins), win, n_bins)
        return None if q is None else cls(q, float(scale), (float(bandwidth[0]), float(bandwidth[1])))

    def similarity(self, bins: np.ndarray, center) -> float:
        """rho(p(center), q); 0 when the window is empty."""
        prof = _profile(float(center[0]), float(center[1]), *self.bandwidth, bins.shape)
        if prof is None:
            return 0.0
        rs, cs, _, _, k = prof
        p = np.bincount(bins[rs, cs].ravel(), weights=k.ravel(), minlength=self.q.size)
        s = p.sum()
        return float(np.sqrt(p * self.q).sum() / np.sqrt(s)) if s > 0 else 0.0


def histogram_mean_shift(bins: np.ndarray, model: HistogramModel, start, *, eps_px: float = 0.1,
                         max_iter: int = 20) -> tuple[np.ndarray, int, float] | None:
    """Mean-Shift iterations of the histogram tracker (module docstring) from ``start``.

    ``bins`` is the frame's bin image (:func:`grey_bins` with the model's scale). Returns
    the converged centre (x, y), the number of steps and the Bhattacharyya coefficient
    ``rho(p(y0), q)`` at the start ``y0`` of the last step (within ``eps_px`` of the
    centre when converged), or None when the window leaves the image or holds no pixel
    of the template's bins.
    """
    q, nb = model.q, model.n_bins
    hx, hy = model.bandwidth
    sq = np.sqrt(q)
    x, y = float(start[0]), float(start[1])
    it = 0
    for it in range(1, max_iter + 1):
        prof = _profile(x, y, hx, hy, bins.shape)
        if prof is None:
            return None
        rs, cs, xs, ys, k = prof
        bp = bins[rs, cs]
        p = np.bincount(bp.ravel(), weights=k.ravel(), minlength=nb)  # p_u(y0), unnormalised
        s = p.sum()
        if not s > 0:
            return None
        # w_i = sqrt(q_u / p_u(y0)) at u = b(x_i), p normalised by s; 0 outside the support
        ratio = np.divide(sq * math.sqrt(s), np.sqrt(p), out=np.zeros(nb), where=p > 0)
        w = ratio[bp]
        w[k <= 0.0] = 0.0
        sw = w.sum()
        if not sw > 0:
            return None
        # y1 = sum x_i w_i g / sum w_i g, g = -k' = 1 on the support
        x1, y1 = float(w.sum(axis=0) @ xs) / sw, float(w.sum(axis=1) @ ys) / sw
        shift = math.hypot(x1 - x, y1 - y)
        x, y = x1, y1
        if shift < eps_px:
            break
    rho = float(sq @ np.sqrt(p)) / math.sqrt(s)  # sum_u sqrt(q_u p_u / s)
    return np.array([x, y]), it, rho


def mean_shift(weights: np.ndarray, center, bandwidth, *, eps_px: float = 0.1, max_iter: int = 20,
               support: str = "ellipse") -> tuple[np.ndarray, int] | None:
    """Mean-Shift mode seeking on a fixed weight image (e.g. a back-projection).

    ``y1 = sum x_i w_i / sum w_i`` over the window at ``y0`` (flat ``g``: Epanechnikov
    kernel, or a box with ``support="rect"``), until the shift is below ``eps_px``.
    Subpixel throughout; see :func:`window` for the support. Returns the centre (x, y)
    and the number of steps, or None when the window holds no weight.
    """
    wimg = np.asarray(weights, dtype=np.float64)
    y = np.array(center, dtype=np.float64)
    for it in range(1, max_iter + 1):
        win = window(y, bandwidth, wimg.shape, support=support)
        if win is None:
            return None
        w = np.where(win.inside, wimg[win.rows, win.cols], 0.0)
        sw = w.sum()
        if not sw > 0:
            return None
        y1 = np.array([(w.sum(axis=0) @ win.xs) / sw, (w.sum(axis=1) @ win.ys) / sw])
        shift = np.hypot(*(y1 - y))
        y = y1
        if shift < eps_px:
            break
    return y, it


def signal_in_window(intensity: np.ndarray, bg: Background, center, bandwidth, *, k: float,
                     alpha: float):
    """Strongest significant region touching the kernel's bounding box at ``center``, or None.

    The look-elsewhere factor is the box's pixel count (what was searched).
    """
    within = window_slices(center, bandwidth, intensity.shape)
    if within is None:
        return None
    regs = find_regions(intensity, k=k, alpha=alpha, bg=bg, within=within, max_regions=1)
    return regs[0] if regs else None


@register("meanshift")
class MeanShift(Tracker):
    """Classical Mean-Shift: first box given, fixed window, no re-acquisition.

    The template is built at the box's centre with the bandwidth of half the box's
    axis-aligned extent (a rotated box is replaced by its bounding box); the window never
    changes size. The reported box is that fixed window (axis-aligned), and ``size_m`` is
    None (a fixed window carries no size information).

    Loss: when the converged window holds no significant region (:mod:`tracker.region`,
    searched over the window) or ``rho < rho_min``. A lost tracker keeps iterating from
    its last position, so it recovers if the target comes back into its window, but it
    never searches the frame.

    Parameters (keyword-only, defaults in brackets)
    -----------------------------------------------
    n_bins : int [16]
        Grey-level histogram bins.
    eps_px : float [0.1]
        Stop when a step is shorter than this [px].
    max_iter : int [20]
        Mean-Shift steps per frame.
    rho_min : float [0.5]
        Bhattacharyya coefficient below which the target is lost.
    k : float [3.0], alpha : float [1e-3]
        Threshold and false-alarm probability of the signal test (:func:`tracker.region.find_regions`).

    ``score`` is the Bhattacharyya coefficient at the converged centre (at the start of the
    last Mean-Shift step, within ``eps_px`` of it).
    """

    needs_box = True

    def __init__(self, *, n_bins: int = 16, eps_px: float = 0.1, max_iter: int = 20,
                 rho_min: float = 0.5, k: float = 3.0, alpha: float = 1e-3):
        self.n_bins = check_param("n_bins", n_bins, integer=True, minimum=1)
        self.eps_px = check_param("eps_px", eps_px)
        self.max_iter = check_param("max_iter", max_iter, integer=True)
        self.rho_min = check_param("rho_min", rho_min, strict=False)
        self.k = check_param("k", k, strict=False)
        self.alpha = check_param("alpha", alpha)
        self.model: HistogramModel | None = None
        self.center: np.ndarray | None = None
        self._ready = False

    def init(self, frame, box=None) -> TrackState:
        if box is None:
            raise ValueError("meanshift needs a first box: init(frame, box=corners (4, 2) or (x, y, w, h))")
        f = as_frame(frame)
        self._ready = True
        c = box_corners(box)
        lo, hi = c.min(axis=0), c.max(axis=0)
        self.center = (lo + hi) / 2
        bw = np.maximum((hi - lo) / 2, 0.5)
        pix = box_pixels(box, f.intensity.shape)
        peak = float(f.intensity[pix].max()) if pix is not None else 0.0
        scale = peak if peak > 0 else 1.0
        self.model = HistogramModel.build(f.intensity, self.center, bw, scale, self.n_bins)
        return self._state(f, self.center)

    def update(self, frame) -> TrackState:
        f = as_frame(frame)
        if not self._ready:
            raise RuntimeError("meanshift: update() called before init()")
        if self.model is None:  # the first box held no pixel of the image: nothing to track
            return TrackState.lost_state()
        bins = grey_bins(f.intensity, self.model.scale, self.n_bins)
        res = histogram_mean_shift(bins, self.model, self.center, eps_px=self.eps_px,
                                   max_iter=self.max_iter)
        if res is None:
            return TrackState.lost_state()
        self.center = res[0]
        return self._state(f, self.center, res[2])

    def _state(self, f: FrameView, center, rho=None) -> TrackState:
        if self.model is None:
            return TrackState.lost_state()
        if rho is None:
            rho = self.model.similarity(grey_bins(f.intensity, self.model.scale, self.n_bins), center)
        bw = self.model.bandwidth
        reg = signal_in_window(f.intensity, background(f.intensity), center, bw, k=self.k,
                               alpha=self.alpha)
        if reg is None or rho < self.rho_min:
            return TrackState.lost_state()
        corners = rotated_corners(center, 2 * bw[0], 2 * bw[1], 0.0)
        return TrackState(np.array(center, dtype=np.float64), corners, None, False, rho)
