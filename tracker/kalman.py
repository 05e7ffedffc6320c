"""Constant-velocity Kalman filter and the ``kalman`` tracker (paper Sec. 4.3 baseline).

Filter (filterpy naming): state ``x = [x, y, vx, vy]`` [px, px/frame], one step per frame,

* ``F = [[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]]``, ``H = [[1, 0, 0, 0], [0, 1, 0, 0]]``;
* ``Q``: continuous white-noise acceleration of spectral density ``q`` per axis,
  ``q [[dt^3/3, dt^2/2], [dt^2/2, dt]]``; ``R = r^2 I`` (``r`` the detection's std [px]);
* gate: Mahalanobis ``d^2 = y' S^-1 y`` of the innovation, accepted when ``d^2 <= gate_chi2``
  (13.8 = the 99.9 % point of chi^2 with 2 degrees of freedom).

The tracker detects the target in every frame (all significant regions of
:mod:`tracker.region`, each reduced to its intensity-weighted centroid), associates the
gated detection nearest to the prediction (smallest d^2), and coasts on the prediction
through missed frames; after ``max_misses`` consecutive misses, or when the prediction
leaves the image, it reports lost, drops the track and starts a new one on the
strongest detection of a later frame (so it also re-acquires).
"""
from __future__ import annotations

import numpy as np

from .base import FrameView, TrackState, Tracker, as_frame, box_pixels, check_param, inside_image, register
from .centers import weighted_centroid
from .rectangle import rotated_corners
from .region import Region, background, find_regions

__all__ = ["ConstantVelocityKF", "KalmanTracker"]


class ConstantVelocityKF:
    """2-D constant-velocity Kalman filter (module docstring for the matrices).

    Parameters
    ----------
    z0 : (2,)
        First position measurement (x, y) [px]; velocity starts at 0.
    q : float
        Acceleration noise spectral density [px^2 / frame^3].
    r : float
        Measurement noise std [px].
    velocity_std : float
        Initial velocity std [px / frame].
    dt : float
        Time step [frames].
    """

    def __init__(self, z0, *, q: float, r: float, velocity_std: float, dt: float = 1.0):
        self.x = np.array([z0[0], z0[1], 0.0, 0.0], dtype=np.float64)
        self.P = np.diag([r * r, r * r, velocity_std ** 2, velocity_std ** 2])
        self.F = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=np.float64)
        self.H = np.array([[1, 0, 0, 0], [0, 1, 0, 0]], dtype=np.float64)
        q1 = q * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
        self.Q = np.zeros((4, 4))
        self.Q[np.ix_([0, 2], [0, 2])] = q1
        self.Q[np.ix_([1, 3], [1, 3])] = q1
        self.R = np.eye(2) * r * r

    @property
    def position(self) -> np.ndarray:
        return self.x[:2].copy()

    def predict(self) -> None:
        self.x = self.F @ self.x  # x = F x
        self.P = self.F @ self.P @ self.F.T + self.Q  # P = F P F' + Q

    def mahalanobis2(self, z) -> float:
        """Squared Mahalanobis distance of measurement ``z`` from the prediction."""
        y = np.asarray(z, dtype=np.float64) - self.H @ self.x  # y = z - H x
        S = self.H @ self.P @ self.H.T + self.R  # S = H P H' + R
        return float(y @ np.linalg.solve(S, y))  # d^2 = y' S^-1 y

    def update(self, z) -> None:
        y = np.asarray(z, dtype=np.float64) - self.H @ self.x  # y = z - H x
        S = self.H @ self.P @ self.H.T + self.R  # S = H P H' + R
        K = np.linalg.solve(S, self.H @ self.P).T  # K = P H' S^-1 (S, P symmetric)
        self.x = self.x + K @ y  # x = x + K y
        I_KH = np.eye(4) - K @ self.H
        self.P = I_KH @ self.P @ I_KH.T + K @ self.R @ K.T  # Joseph form: P = (I-KH) P (I-KH)' + K R K'


class _KalmanParams:
    """Validated Kalman parameters shared by ``kalman`` and ``camshift-kalman``."""

    def _init_kalman(self, process_noise, measurement_noise_px, init_velocity_std, gate_chi2,
                     max_misses, k, alpha):
        self.process_noise = check_param("process_noise", process_noise)
        self.measurement_noise_px = check_param("measurement_noise_px", measurement_noise_px)
        self.init_velocity_std = check_param("init_velocity_std", init_velocity_std, strict=False)
        self.gate_chi2 = check_param("gate_chi2", gate_chi2)
        self.max_misses = check_param("max_misses", max_misses, integer=True, strict=False)
        self.k = check_param("k", k, strict=False)
        self.alpha = check_param("alpha", alpha)
        self.kf: ConstantVelocityKF | None = None
        self.misses = 0

    def _new_filter(self, z) -> ConstantVelocityKF:
        return ConstantVelocityKF(z, q=self.process_noise, r=self.measurement_noise_px,
                                  velocity_std=self.init_velocity_std)


@register("kalman")
class KalmanTracker(_KalmanParams, Tracker):
    """Constant-velocity Kalman filter on per-frame detections (module docstring).

    Parameters (keyword-only, defaults in brackets)
    -----------------------------------------------
    process_noise : float [0.5]
        Acceleration noise spectral density q [px^2 / frame^3].
    measurement_noise_px : float [0.5]
        Detection noise std r [px].
    init_velocity_std : float [2.0]
        Initial velocity std [px / frame].
    gate_chi2 : float [13.8]
        Mahalanobis gate on d^2.
    max_misses : int [5]
        Consecutive missed frames coasted before the track is lost.
    k : float [3.0], alpha : float [1e-3]
        Detection threshold and false-alarm probability (:mod:`tracker.region`).
    max_detections : int [8]
        Strongest detections considered per frame.

    ``init(frame, box=None)``: with a box the first track starts on the strongest
    detection touching it, without one on the strongest of the frame. The reported box
    is the associated detection's axis-aligned pixel extent centred on the filtered
    position (the last one while coasting); ``size_m`` is None (a centre tracker).
    ``score`` = ``exp(-d^2 / 2)`` of the associated detection, 0 while coasting.
    """

    def __init__(self, *, process_noise: float = 0.5, measurement_noise_px: float = 0.5,
                 init_velocity_std: float = 2.0, gate_chi2: float = 13.8, max_misses: int = 5,
                 k: float = 3.0, alpha: float = 1e-3, max_detections: int = 8):
        self._init_kalman(process_noise, measurement_noise_px, init_velocity_std, gate_chi2,
                          max_misses, k, alpha)
        self.max_detections = check_param("max_detections", max_detections, integer=True)
        self.extent = np.array([1.0, 1.0])

    def _detections(self, f: FrameView, within=None) -> list[tuple[np.ndarray, Region]]:
        regs = find_regions(f.intensity, k=self.k, alpha=self.alpha, bg=background(f.intensity),
                            within=within, max_regions=self.max_detections)
        out = []
        for r in regs:
            c = weighted_centroid(f.intensity, r)
            if c is not None:
                out.append((np.asarray(c), r))
        return out

    def _start(self, det) -> TrackState:
        z, reg = det
        self.kf = self._new_filter(z)
        self.misses = 0
        self.extent = _extent(reg)
        return self._state(1.0)

    def init(self, frame, box=None) -> TrackState:
        f = as_frame(frame)
        self.kf, self.misses = None, 0
        within = None
        if box is not None:
            within = box_pixels(box, f.intensity.shape)
            if within is None:
                return TrackState.lost_state()
        dets = self._detections(f, within)
        return self._start(dets[0]) if dets else TrackState.lost_state()

    def update(self, frame) -> TrackState:
        f = as_frame(frame)
        dets = self._detections(f)
        if self.kf is None:
            return self._start(dets[0]) if dets else TrackState.lost_state()
        self.kf.predict()
        best, best_d2 = None, np.inf
        for det in dets:
            d2 = self.kf.mahalanobis2(det[0])
            if d2 <= self.gate_chi2 and d2 < best_d2:
                best, best_d2 = det, d2
        if best is not None:
            self.kf.update(best[0])
            self.misses = 0
            self.extent = _extent(best[1])
            return self._state(float(np.exp(-best_d2 / 2)))
        self.misses += 1
        if self.misses > self.max_misses or not inside_image(self.kf.position, f.intensity.shape):
            self.kf = None
            return TrackState.lost_state()
        return self._state(0.0)

    def _state(self, score: float) -> TrackState:
        c = self.kf.position
        return TrackState(c, rotated_corners(c, self.extent[0], self.extent[1], 0.0), None, False, score)


def _extent(reg: Region) -> np.ndarray:
    x0, y0, x1, y1 = reg.bbox
    return np.array([x1 - x0 + 1.0, y1 - y0 + 1.0])
