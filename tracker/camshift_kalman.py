"""``camshift-kalman``: cv2.CamShift with a Kalman filter predicting its search window
(paper Sec. 4.3 baseline, after the same group's Remote Sens. 2025, 17, 165).

Per frame: the constant-velocity Kalman filter (:class:`tracker.kalman.ConstantVelocityKF`)
predicts the centre; CamShift starts from a window of the last size centred there and
returns a rotated box and a new window; the measurement is the centroid of the
back-projection over that window, gated by Mahalanobis distance, and corrects the filter.

Choices (documented):

* **Back-projection** = thresholded, normalised intensity
  ``255 * clip((I - t) / (scale - t), 0, 1)`` on the frame's significant regions
  (:mod:`tracker.region`) and 0 elsewhere, ``t = b + k sigma`` the detection threshold
  and ``scale`` the target's peak at acquisition. On a one-channel image of a bright
  target on a dark sky a grey-histogram back-projection is close to a monotone map of
  intensity; keeping only significant regions sets the noise to 0, which CamShift needs:
  it measures its moments on its window grown by 10 px on each side (OpenCV's
  TOLERANCE), and the few noise pixels above ``t`` there would inflate the window frame
  after frame (tests/tracker/test_robustness.py, one-pixel target).
* **Measurement** = the back-projection's centroid over CamShift's returned window
  (subpixel, pixel-centre coordinates), not ``RotatedRect.center``, which OpenCV rounds to
  whole pixels and computes as ``x + w / 2`` of an integer window. The angle and sides
  of the box come from CamShift's RotatedRect (``size.height`` is its major axis,
  4 standard deviations of the back-projection along it); the reported corners start
  with the major side, like the other trackers' boxes.
* **Miss**: no significant region touches CamShift's window, or the measurement fails
  the gate; the filter then coasts.
  Lost after ``max_misses`` consecutive misses or when the prediction leaves the image;
  then the strongest region of a later frame starts a new track (re-acquisition).
* ``size_m``: Eq. 28 with the box's (major, minor) sides and the range at the centre
  (:mod:`tracker.size`), None while coasting.
* ``score`` = ``exp(-d^2 / 2)`` of the measurement, 0 while coasting.
"""
from __future__ import annotations

import cv2
import numpy as np

from .base import FrameView, TrackState, Tracker, as_frame, box_pixels, check_param, inside_image, register
from .kalman import _KalmanParams
from .rectangle import rotated_corners
from .region import Background, Region, background, find_regions
from .size import size_from_extent, target_range

__all__ = ["CamShiftKalman"]


def _centroid(w: np.ndarray, x0: int, y0: int) -> np.ndarray | None:
    """Centroid (x, y) of weights ``w`` whose top-left pixel is (x0, y0); None if no weight.
    (Not cv2.moments: it reads an (N, 2) array as a list of points.)"""
    w = w.astype(np.float64)
    m00 = w.sum()
    if not m00 > 0:
        return None
    return np.array([(w.sum(axis=0) @ np.arange(x0, x0 + w.shape[1])) / m00,
                     (w.sum(axis=1) @ np.arange(y0, y0 + w.shape[0])) / m00])


@register("camshift-kalman")
class CamShiftKalman(_KalmanParams, Tracker):
    """CamShift + constant-velocity Kalman filter (module docstring).

    Parameters (keyword-only, defaults in brackets)
    -----------------------------------------------
    process_noise : float [0.5], measurement_noise_px : float [0.5],
    init_velocity_std : float [2.0], gate_chi2 : float [13.8], max_misses : int [5]
        Kalman filter and gate (:class:`tracker.kalman.KalmanTracker`).
    k : float [3.0], alpha : float [1e-3]
        Threshold and false-alarm probability (:mod:`tracker.region`).
    max_iter : int [10], eps_px : float [1.0]
        CamShift's mean-shift termination (OpenCV TermCriteria COUNT | EPS).
    margin_px : int [1]
        Pixels added around the acquired region for the first window.
    max_regions : int [8]
        Strongest significant regions kept in the back-projection per frame.

    ``init(frame, box=None)``: with a box the first track starts on the strongest region
    touching it, without one on the strongest region of the frame.
    """

    sees = ("intensity", "range")  # range: the size (Eq. 28)

    def __init__(self, *, process_noise: float = 0.5, measurement_noise_px: float = 0.5,
                 init_velocity_std: float = 2.0, gate_chi2: float = 13.8, max_misses: int = 5,
                 k: float = 3.0, alpha: float = 1e-3, max_iter: int = 10, eps_px: float = 1.0,
                 margin_px: int = 1, max_regions: int = 8):
        self._init_kalman(process_noise, measurement_noise_px, init_velocity_std, gate_chi2,
                          max_misses, k, alpha)
        self.max_iter = check_param("max_iter", max_iter, integer=True)
        self.eps_px = check_param("eps_px", eps_px)
        self.margin_px = check_param("margin_px", margin_px, integer=True, strict=False)
        self.max_regions = check_param("max_regions", max_regions, integer=True)
        self.criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, self.max_iter, self.eps_px)
        self.win_size = (3, 3)
        self.scale = 1.0
        self.last_range: float | None = None
        self.last_box = None

    def backprojection(self, intensity: np.ndarray, bg: Background,
                       regions: list[Region]) -> np.ndarray:
        """uint8 back-projection of ``intensity`` over the union of ``regions`` (module docstring)."""
        t = bg.threshold(self.k)
        span = max(self.scale - t, 1e-12)
        # 255 * clip((I - t) / span, 0, 1): saturating conversion of max(., 0) to uint8
        prob = cv2.convertScaleAbs(np.maximum(intensity - t, 0.0), alpha=255.0 / span)
        keep = np.zeros(intensity.shape, bool)
        for r in regions:
            keep |= r.mask
        prob[~keep] = 0
        return prob

    def init(self, frame, box=None) -> TrackState:
        f = as_frame(frame)
        self.kf, self.misses, self.last_range, self.last_box = None, 0, None, None
        within = None
        if box is not None:
            within = box_pixels(box, f.intensity.shape)
            if within is None:
                return TrackState.lost_state()
        bg = background(f.intensity)
        return self._acquire(f, bg, self._regions(f, bg), within)

    def _regions(self, f: FrameView, bg: Background) -> list[Region]:
        return find_regions(f.intensity, k=self.k, alpha=self.alpha, bg=bg,
                            max_regions=self.max_regions)

    def _acquire(self, f: FrameView, bg: Background, regions: list[Region], within=None) -> TrackState:
        self.kf = None
        if within is not None:
            regions = [r for r in regions if r.mask[within].any()]
        if not regions:
            return TrackState.lost_state()
        reg = regions[0]
        self.scale = float(f.intensity[reg.mask].max())
        x0, y0, x1, y1 = reg.bbox
        m = self.margin_px
        self.win_size = (x1 - x0 + 1 + 2 * m, y1 - y0 + 1 + 2 * m)
        prob = self.backprojection(f.intensity, bg, regions)
        rs, cs = reg.slices
        z = _centroid(np.where(reg.mask[rs, cs], prob[rs, cs], 0), cs.start, rs.start)
        if z is None:
            return TrackState.lost_state()
        self.kf = self._new_filter(z)
        self.misses = 0
        # the box of the first frame: CamShift on the region's own window
        return self._camshift_state(f, prob, regions, z, reg, score=1.0)

    def update(self, frame) -> TrackState:
        f = as_frame(frame)
        bg = background(f.intensity)
        regions = self._regions(f, bg)
        if self.kf is None:
            return self._acquire(f, bg, regions)
        self.kf.predict()
        pred = self.kf.position
        if not inside_image(pred, f.intensity.shape):
            self.kf = None
            return TrackState.lost_state()
        prob = self.backprojection(f.intensity, bg, regions)
        meas = self._measure(prob, regions, pred)
        if meas is not None:
            z, reg, rot = meas
            d2 = self.kf.mahalanobis2(z)
            if d2 <= self.gate_chi2:
                self.kf.update(z)
                self.misses = 0
                return self._box_state(f, rot, reg, float(np.exp(-d2 / 2)))
        self.misses += 1
        if self.misses > self.max_misses:
            self.kf = None
            return TrackState.lost_state()
        c = self.kf.position
        corners = None
        if self.last_box is not None:
            (w, h, ang) = self.last_box
            corners = rotated_corners(c, w, h, ang)
        return TrackState(c, corners, None, False, 0.0)

    def _window(self, center, shape):
        H, W = shape
        w, h = self.win_size
        x = int(round(center[0] - (w - 1) / 2))
        y = int(round(center[1] - (h - 1) / 2))
        x0, y0 = max(x, 0), max(y, 0)
        x1, y1 = min(x + w, W), min(y + h, H)
        if x1 - x0 < 1 or y1 - y0 < 1:
            return None
        return (x0, y0, x1 - x0, y1 - y0)

    def _measure(self, prob: np.ndarray, regions: list[Region], center):
        """CamShift from ``center``: (centroid z, region, RotatedRect) or None (a miss)."""
        win = self._window(center, prob.shape)
        if win is None:
            return None
        try:
            rot, new = cv2.CamShift(prob, win, self.criteria)
        except cv2.error:
            return None
        x, y, w, h = (int(v) for v in new)
        if w < 1 or h < 1:
            return None
        rs, cs = slice(y, y + h), slice(x, x + w)
        touching = [r for r in regions if r.mask[rs, cs].any()]  # strongest first
        z = _centroid(prob[rs, cs], x, y) if touching else None
        if z is None:
            return None
        self.win_size = (max(w, 3), max(h, 3))
        return z, touching[0], rot

    def _camshift_state(self, f, prob, regions, z, reg, *, score) -> TrackState:
        meas = self._measure(prob, regions, z)
        if meas is None:  # keep the region's extent as the box
            x0, y0, x1, y1 = reg.bbox
            rot = ((z[0], z[1]), (float(x1 - x0 + 1), float(y1 - y0 + 1)), 0.0)
        else:
            rot = meas[2]
        return self._box_state(f, rot, reg, score)

    def _box_state(self, f: FrameView, rot, reg: Region, score: float) -> TrackState:
        c = self.kf.position
        (w, h), ang = rot[1], np.deg2rad(rot[2])
        if not (w > 0 and h > 0):
            x0, y0, x1, y1 = reg.bbox
            w, h, ang = float(x1 - x0 + 1), float(y1 - y0 + 1), 0.0
        if w < h:  # first side along the major axis, as the other trackers' boxes
            w, h, ang = h, w, ang + np.pi / 2
        self.last_box = (float(w), float(h), float(ang))
        L = target_range(f.range_m, c, reg.mask, self.last_range)
        size = None
        if L is not None:
            self.last_range = L
            if f.ifov_deg is not None:
                size = size_from_extent(w, h, L, f.ifov_deg)
        return TrackState(c, rotated_corners(c, w, h, ang), size, False, score)
