"""The range-gated tracker: the gating, accumulation, detection, search and (x, y, R)
filter of the package composed into ``init`` / ``update`` (see :mod:`tracker.range_gated`
for the method, step by step).
"""
from __future__ import annotations

import math

import cv2
import numpy as np
from scipy.special import gammaincc

from ..base import FrameView, TrackState, Tracker, as_frame, box_pixels, check_param, inside_image, register
from ..centers import weighted_centroid
from ..improved_meanshift import ImprovedMeanShift
from ..kalman import ConstantVelocityKF
from ..meanshift import mean_shift, window_slices
from ..rectangle import RotatedBox
from ..region import Region, background, find_regions
from ..size import size_from_extent
from .accumulation import AccumulatedMaps
from .detection import detect, measure_region
from .filter import RangeFilter
from .gating import GatedHistogram, gate_bins, gate_maps, range_search
from .search import SearchAccumulation, compact_windows, most_significant_cell, search_cubes
from .windows import grow_window, pixel_window, touches_border

__all__ = ["RangeGatedTracker", "UNRESOLVED_RUN_FOR_LONG_COAST", "INTENSITY_AREA_RATIO"]

UNRESOLVED_RUN_FOR_LONG_COAST = 10
"""Consecutive unresolved detections after which a track coasts ``max_misses_unresolved``."""
INTENSITY_AREA_RATIO = 3.0
"""The intensity measurement of a resolved target is used when its region is at most this
many times the gated region (+ 4 px): a larger one is a wall or trees behind the target."""


@register("range-gated")
class RangeGatedTracker(Tracker):
    """Range-gated, accumulating, range-aware tracker (see :mod:`tracker.range_gated`).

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
        self._search_maps: SearchAccumulation | None = None  # accumulated search cubes
        self._within = None  # the first box's pixels, searched alone for a few frames
        self._within_left = 0
        self._ifov: float | None = None  # the frame's pixel field of view [deg]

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
        self._acc: AccumulatedMaps | None = None

    def _gate_bins(self, gh: GatedHistogram) -> tuple[int, int]:
        return gate_bins(self.gate_halfwidth_m, self.guard_m, gh.bin_width_m)

    def _histogram(self, f: FrameView) -> GatedHistogram | None:
        """The frame's usable histogram (:meth:`GatedHistogram.from_frame`, with at least
        twice the gate and its guard bands in bins), or None (then the fallback)."""
        try:
            bw = float(f.bin_width_m)
            g, guard = gate_bins(self.gate_halfwidth_m, self.guard_m, bw)
        except (TypeError, ValueError, OverflowError, ZeroDivisionError):
            return None
        if not (math.isfinite(bw) and bw > 0):
            return None
        smooth = g  # the background profile is smoothed over about the gate's half-width
        return GatedHistogram.from_frame(f, 2 * (2 * g + 1 + 2 * guard), smooth)

    # -- interface ---------------------------------------------------------------------
    def init(self, frame, box=None) -> TrackState:
        f = as_frame(frame)
        self._reset()
        gh = self._histogram(f)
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
        gh = self._histogram(f)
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
        """:func:`~tracker.range_gated.gating.range_search` with this tracker's gate."""
        g, guard = self._gate_bins(gh)
        return range_search(gh, aperture, k_lo, k_hi, g, guard, self.alpha)

    def _aperture(self, center, shape):
        half = (max(self.extent[0] / 2 + 1.0, 1.5), max(self.extent[1] / 2 + 1.0, 1.5))
        return pixel_window(center, half, shape)

    # -- detection -----------------------------------------------------------------------
    def _test(self, maps: AccumulatedMaps, roi, n_extra: float):
        return detect(maps, roi, n_extra, alpha=self.alpha, accumulating=self.decay > 0)

    def _measure(self, maps: AccumulatedMaps, obs, peak, anchor=None):
        return measure_region(maps, obs, peak, anchor, k=self.k, min_resolved_px=self.min_resolved_px)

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
        if sized and self.rf is not None and self.rf.range_m > 0 and self._ifov is not None:
            size = size_from_extent(box.w, box.h, self.rf.range_m, self._ifov)
        return TrackState(c, box.corners, size, False, float(min(max(score, 0.0), 1.0)))

    def _remember(self, reg: Region, box: RotatedBox, resolved: bool, per_frame: float) -> None:
        x0, y0, x1, y1 = reg.bbox
        self.extent = np.array([x1 - x0 + 1.0, y1 - y0 + 1.0])
        self.box = box
        self.resolved = resolved
        self._unresolved_run = 0 if resolved else self._unresolved_run + 1
        self.signal = per_frame if self.signal <= 0 else 0.5 * (self.signal + per_frame)

    def _gated_maps(self, gh: GatedHistogram, k_gate: int, obs, shape):
        """Step 3: the gated counts, background and its variance in the observation window
        ``obs`` for the gate centred at bin ``k_gate``, as one frame's maps; returns
        (maps, G, mu0, var0)."""
        g, guard = self._gate_bins(gh)
        G, mu0, var0 = gate_maps(gh.h[obs], gh.pulses, k_gate - g, k_gate + g + 1, guard, gh.profile)
        return AccumulatedMaps.single(shape, G, mu0, var0, obs), G, mu0, var0

    # -- acquisition ---------------------------------------------------------------------
    def _restrict_search(self, within) -> None:
        """Search ``within`` the first box's pixels for the next ``max_misses + 1``
        searches (a manual start); later searches cover the whole frame."""
        if within is not None:
            self._within, self._within_left = within, self.max_misses + 1
        elif self._within is not None:
            self._within_left -= 1
            if self._within_left <= 0:
                self._within = None

    def _search(self, f, gh: GatedHistogram, within) -> TrackState:
        """Full-frame (or ``within`` the first box) search over position and range
        (:mod:`tracker.range_gated.search`); a track starts at the most significant cell."""
        self._drop_track()
        self._ifov = f.ifov_deg
        self._restrict_search(within)
        g, guard = self._gate_bins(gh)
        c_win, mu, var, centres, step = search_cubes(gh, g, guard)
        shape = f.intensity.shape
        cubes = [(c_win, mu, mu, var)]  # (C, B, D, V) as in AccumulatedMaps
        if self.decay > 0:
            self._search_maps = SearchAccumulation.update(self._search_maps, c_win, mu, var, gh, step,
                                                          self.decay)
            if self._search_maps.frames > 1:
                cubes.append(tuple(self._search_maps.cubes))
        sel = np.zeros(shape, bool)
        if self._within is not None:
            sel[self._within] = True
        else:
            sel[:] = True
        n_sel = int(sel.sum())
        trials = 2.0 * n_sel * c_win.shape[-1] * len(cubes)
        cell_mask = None if self._within is None else compact_windows(c_win, mu, sel)
        best = most_significant_cell(cubes, cell_mask, trials)
        if best is None or not best[0] < self.alpha:
            return TrackState.lost_state()
        return self._start_track(f, gh, best, cubes, centres[best[3]], step)

    def _start_track(self, f, gh: GatedHistogram, best, cubes, kc, step: int) -> TrackState:
        """Start the filters at the search's cell ``best`` (corrected p, row, col, window,
        cube index) whose window is centred at bin ``kc``: the range refined at bin
        resolution, the first position measured on this frame's gated maps (or on the
        accumulated cubes' window when only they show the target)."""
        p, r, c, jj, ci = best
        shape = f.intensity.shape
        # range: refine at bin resolution in the 3 x 3 aperture around the cell
        ap = pixel_window((c, r), (1.5, 1.5), shape)
        rng = self._range_search(gh, ap, int(math.floor(kc - step)), int(math.ceil(kc + step)))
        if rng is not None and rng[2]:
            k_gate, k_meas = rng[0], rng[1]
        else:
            k_gate, k_meas = int(round(kc)), kc
        roi = pixel_window((c, r), (self.max_search_px, self.max_search_px), shape)
        obs = grow_window(roi, 1, shape)
        single = self._gated_maps(gh, k_gate, obs, shape)[0]
        det = self._test(single, roi, 1.0)
        if det is not None:
            maps, peak = single, det[:2]
        else:  # found on the accumulated search cubes: measure on their slice
            maps = AccumulatedMaps(shape)
            maps.C, maps.B, maps.D, maps.V = (a[..., jj].copy() for a in cubes[ci])
            maps.W1[:] = self._search_maps.weight(self.decay) if ci else 1.0
            peak = (r, c)
        center, reg, resolved, per_frame = self._measure(maps, obs if det is not None else
                                                         (slice(0, shape[0]), slice(0, shape[1])), peak)
        if touches_border(reg, shape):  # entering or leaving the field: wait until it is whole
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
        """One frame of a running track: prediction, range gate, gated maps, accumulation,
        detection, then the measurement updates the filters (steps 1-8)."""
        shape = f.intensity.shape
        self._ifov = f.ifov_deg
        kf = self.kf
        kf.predict()
        if self.rf is not None:
            self.rf.predict()
        pos = kf.position
        if not inside_image(pos, shape):
            return self._search(f, gh, None)
        gate = self._range_gate(gh, pos, shape)
        if gate is None:
            return self._miss(f, gh)
        k_gate, n_range, rng = gate
        # 3. gated maps in the observation window
        sx, sy = math.sqrt(max(kf.P[0, 0], 0.0)), math.sqrt(max(kf.P[1, 1], 0.0))
        half = (min(max(self.search_radius_px, 3 * sx, self.extent[0] / 2 + 2), self.max_search_px),
                min(max(self.search_radius_px, 3 * sy, self.extent[1] / 2 + 2), self.max_search_px))
        roi = pixel_window(pos, half, shape)
        if roi is None:
            return self._miss(f, gh)
        obs = grow_window(roi, 1, shape)
        single, G, mu0, var0 = self._gated_maps(gh, k_gate, obs, shape)
        # 4. accumulation along the predicted motion
        v = kf.x[2:4]
        if self.decay > 0 and self._acc is not None:
            self._acc.accumulate(self.decay, v, G, mu0, var0, obs)
        else:
            self._acc = single
        found = self._detect(single, pos, shape, roi, n_range)
        if found is None:
            return self._miss(f, gh)
        det, maps, anchor = found
        return self._update_track(f, gh, det, maps, single, obs, anchor, k_gate, rng)

    def _range_gate(self, gh: GatedHistogram, pos, shape):
        """Step 2: the gate's centre bin around the predicted range (a search of the whole
        gate when the range is unknown, after intensity-only frames).

        Returns (k_gate, n_range, rng): the gate's centre bin, the number of independent
        range candidates searched (look-elsewhere factor) and the range search's result
        (or None); None when the range is unknown and the whole gate shows no return."""
        g, guard = self._gate_bins(gh)
        K = gh.n_bins
        rf = self.rf
        ap = self._aperture(pos, shape)
        rng = None
        if rf is None:  # range unknown (after intensity-only frames): search the whole gate
            if ap is not None:
                rng = self._range_search(gh, ap, 0, K - 1)
            if rng is None or not rng[2]:
                return None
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
        return k_gate, n_range, rng

    def _detect(self, single: AccumulatedMaps, pos, shape, roi, n_range: float):
        """Step 5: the current frame's maps tested, then (when they fail and the frame is
        consistent with the track's signal) the accumulation. Returns (detection, the
        maps it was found on, Mean-Shift anchor of a resolved target or None), or None."""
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
            return None
        return det, maps, anchor

    def _update_track(self, f, gh: GatedHistogram, det, maps: AccumulatedMaps, single: AccumulatedMaps,
                      obs, anchor, k_gate: int, rng) -> TrackState:
        """Steps 6-7: measure the detection ``det`` on ``maps``, update the position and
        range filters, and report (the measured centre of a resolved target found in this
        frame alone, else the filter's)."""
        shape = f.intensity.shape
        kf, rf = self.kf, self.rf
        g = self._gate_bins(gh)[0]
        center, reg, resolved, per_frame = self._measure(maps, obs, det[:2], anchor)
        single_det = maps is single
        im = self._resolved_measure(f, center, reg) if (resolved and single_det) else None
        on_border = touches_border(reg, shape)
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

    def _consistent(self, single: AccumulatedMaps, pos, shape) -> bool:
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
