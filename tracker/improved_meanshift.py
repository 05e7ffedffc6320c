"""``improved-meanshift``: the paper's tracker (Guo et al., Drones 2025, Sec. 3).

Per frame:

1. **Automatic start / re-acquisition** (no box needed): the strongest significant
   target region of the whole frame (:mod:`tracker.region`) and its intensity-weighted
   centroid (Eq. 9) give the initial centre; the Mean-Shift template ``q`` (16-bin grey
   histogram, Epanechnikov kernel, :mod:`tracker.meanshift`) is built there.
2. **Mean-Shift** from the previous centre to the new mode (iterated until the shift
   is below ``eps_px``).
3. **Centre**: the weighted centroid of the strongest significant region touching the
   converged window.
4. **Rectangle**: Canny edge points of that region (:mod:`tracker.edges`), PCA about the
   weighted centroid, extents (:mod:`tracker.rectangle`).
5. **Size**: Eq. 28 with the range at the centroid pixel (:mod:`tracker.size`).

Choices where the paper is not explicit (documented here, tested in
tests/tracker/test_improved_meanshift.py):

* **Reported centre** = the weighted centroid of step 3, not the raw Mean-Shift mode:
  the paper centres the rectangle on the weighted centroid (Sec. 3.2.2) and computes the
  size at its pixel (Sec. 3.2.3). Mean-Shift supplies the search position, and the next
  frame starts from this centre.
* **Kernel bandwidth** (half-axes of the elliptical window) = half the region's
  bounding box plus ``pad_px`` (2 px) of background on each side, at least
  ``min_bandwidth_px``; fixed while tracking (as in classical Mean-Shift), renewed at each
  re-acquisition. The template is not updated while tracking.
* **Histogram scale**: the bins span 0 .. the region's peak intensity at acquisition
  (brighter pixels go to the last bin).
* **Loss**: the converged window holds no significant region (signal test of
  :mod:`tracker.region` over the window: this is what an empty or all-noise frame, or
  a target that has left the field of view, fails), or the Bhattacharyya coefficient of
  the converged Mean-Shift candidate is below ``rho_min`` (0.5). On a loss the tracker searches the whole
  frame again in the same frame (step 1) and, when that finds nothing, reports lost.
* **Unresolved targets**: with fewer than ``min_edge_points`` (3) edge points the box
  is the region's axis-aligned pixel extent (a one-pixel target gives a 1 x 1 px box).
* **Orientation**: ``orientation="edges"`` (default, the paper) is the PCA of the edge
  points; ``"moments"`` uses the intensity second moments of the region instead (more
  accurate on drone-sized targets, see :mod:`tracker.rectangle`), with the extents still
  taken from the edge points.
* A ``box`` given to :meth:`ImprovedMeanShift.init` restricts the first search to the
  regions touching it (manual start, as classical Mean-Shift); without one the start is
  automatic.

``score`` is the Bhattacharyya coefficient between the template and the candidate at the
converged Mean-Shift position (at the start of its last step, within ``eps_px``; 1 in an
acquisition frame).
"""
from __future__ import annotations

import numpy as np

from .base import FrameView, TrackState, Tracker, as_frame, box_pixels, check_param, register
from .centers import weighted_centroid
from .edges import target_edges
from .meanshift import HistogramModel, grey_bins, histogram_mean_shift, window_slices
from .rectangle import RotatedBox, moment_angle, pca_rectangle
from .region import Background, Region, background, find_regions
from .size import size_from_extent, target_range

__all__ = ["ImprovedMeanShift"]


@register("improved-meanshift")
class ImprovedMeanShift(Tracker):
    """The paper's improved Mean-Shift tracker (see the module docstring).

    Parameters (keyword-only, defaults in brackets)
    -----------------------------------------------
    n_bins : int [16]
        Grey-level histogram bins.
    pad_px : float [2.0]
        Background margin added to the region's half extent for the kernel bandwidth [px].
    min_bandwidth_px : float [2.0]
        Smallest kernel half-axis [px].
    eps_px : float [0.1]
        Mean-Shift stops when a step is shorter than this [px].
    max_iter : int [20]
        Mean-Shift steps per frame.
    rho_min : float [0.5]
        Bhattacharyya coefficient below which the target is lost.
    k : float [3.0], alpha : float [1e-3]
        Threshold and false-alarm probability of the target region (:mod:`tracker.region`).
    canny_sigma : float [0.7], canny_low : float [0.12], canny_high : float [0.3]
        Edge detection (:func:`tracker.edges.target_edges`).
    subpixel_edges : bool [True]
        Subpixel edge points (:mod:`tracker.edges`).
    orientation : {"edges", "moments"} ["edges"]
        Source of the rectangle's angle.
    min_edge_points : int [3]
        Fewer edge points than this: axis-aligned pixel-extent box.
    """

    sees = ("intensity", "range")  # range: the size (Eq. 28)

    def __init__(self, *, n_bins: int = 16, pad_px: float = 2.0, min_bandwidth_px: float = 2.0,
                 eps_px: float = 0.1, max_iter: int = 20, rho_min: float = 0.5, k: float = 3.0,
                 alpha: float = 1e-3, canny_sigma: float = 0.7, canny_low: float = 0.12,
                 canny_high: float = 0.3, subpixel_edges: bool = True,
                 orientation: str = "edges", min_edge_points: int = 3):
        self.n_bins = check_param("n_bins", n_bins, integer=True, minimum=1)
        self.pad_px = check_param("pad_px", pad_px, strict=False)
        self.min_bandwidth_px = check_param("min_bandwidth_px", min_bandwidth_px)
        self.eps_px = check_param("eps_px", eps_px)
        self.max_iter = check_param("max_iter", max_iter, integer=True)
        self.rho_min = check_param("rho_min", rho_min, strict=False)
        self.k = check_param("k", k, strict=False)
        self.alpha = check_param("alpha", alpha)
        self.canny_sigma = check_param("canny_sigma", canny_sigma, strict=False)
        self.canny_low = check_param("canny_low", canny_low)
        self.canny_high = check_param("canny_high", canny_high)
        if self.canny_low > self.canny_high:
            raise ValueError(f"canny_low ({canny_low!r}) must not exceed canny_high ({canny_high!r})")
        self.subpixel_edges = bool(subpixel_edges)
        if orientation not in ("edges", "moments"):
            raise ValueError(f"orientation must be 'edges' or 'moments', got {orientation!r}")
        self.orientation = orientation
        self.min_edge_points = check_param("min_edge_points", min_edge_points, integer=True, minimum=2,
                                         strict=False)
        self.model: HistogramModel | None = None
        self.center: np.ndarray | None = None
        self.last_range: float | None = None

    # -- interface ---------------------------------------------------------------------
    def init(self, frame, box=None) -> TrackState:
        f = as_frame(frame)
        self.model, self.center, self.last_range = None, None, None
        within = None
        if box is not None:
            within = box_pixels(box, f.intensity.shape)
            if within is None:
                return TrackState.lost_state()
        return self._acquire(f, background(f.intensity), within)

    def update(self, frame) -> TrackState:
        f = as_frame(frame)
        bg = background(f.intensity)
        if self.model is None:
            return self._acquire(f, bg)
        bins = grey_bins(f.intensity, self.model.scale, self.model.n_bins)
        res = histogram_mean_shift(bins, self.model, self.center, eps_px=self.eps_px,
                                   max_iter=self.max_iter)
        within = None if res is None else window_slices(res[0], self.model.bandwidth, f.intensity.shape)
        if within is not None:
            regs = find_regions(f.intensity, k=self.k, alpha=self.alpha, bg=bg, within=within,
                                max_regions=1)
            c = weighted_centroid(f.intensity, regs[0]) if regs else None
            rho = res[2]
            if c is not None and rho >= self.rho_min:
                self.center = np.asarray(c)
                return self._measure(f, regs[0], self.center, rho)
        return self._acquire(f, bg)  # lost: search the whole frame again

    # -- steps -------------------------------------------------------------------------
    def _acquire(self, f: FrameView, bg: Background, within=None) -> TrackState:
        self.model, self.center = None, None
        regs = find_regions(f.intensity, k=self.k, alpha=self.alpha, bg=bg, within=within,
                            max_regions=1)
        if not regs:
            return TrackState.lost_state()
        reg = regs[0]
        c = weighted_centroid(f.intensity, reg)
        if c is None:
            return TrackState.lost_state()
        center = np.asarray(c)
        x0, y0, x1, y1 = reg.bbox
        bw = (max((x1 - x0 + 1) / 2 + self.pad_px, self.min_bandwidth_px),
              max((y1 - y0 + 1) / 2 + self.pad_px, self.min_bandwidth_px))
        peak = float(f.intensity[reg.mask].max())
        model = HistogramModel.build(f.intensity, center, bw, peak if peak > 0 else 1.0, self.n_bins)
        if model is None:
            return TrackState.lost_state()
        self.model, self.center = model, center
        return self._measure(f, reg, center, 1.0)

    def rectangle(self, intensity: np.ndarray, region: Region, center) -> RotatedBox:
        """The rotated rectangle of ``region`` centred at ``center`` (steps 4 of the module)."""
        pts = target_edges(intensity, region, sigma=self.canny_sigma, low=self.canny_low,
                           high=self.canny_high, subpixel=self.subpixel_edges)
        box = None
        if pts.shape[0] >= self.min_edge_points:
            theta = moment_angle(intensity, region.mask) if self.orientation == "moments" else None
            box = pca_rectangle(pts, center, theta=theta)
        if box is None or not (box.w > 0 and box.h > 0):
            x0, y0, x1, y1 = region.bbox
            box = RotatedBox(np.asarray(center, dtype=np.float64), float(x1 - x0 + 1),
                             float(y1 - y0 + 1), 0.0)
        return box

    def _measure(self, f: FrameView, reg: Region, center, rho: float) -> TrackState:
        box = self.rectangle(f.intensity, reg, center)
        L = target_range(f.range_m, center, reg.mask, self.last_range)
        size = None
        if L is not None:
            self.last_range = L
            if f.ifov_deg is not None:
                size = size_from_extent(box.w, box.h, L, f.ifov_deg)
        return TrackState(np.array(center, dtype=np.float64), box.corners, size, False, float(rho))
