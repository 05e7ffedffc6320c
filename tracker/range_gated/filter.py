"""The (x, y, R) constant-velocity filter of the range-gated tracker.

Azimuth and elevation are kept in pixel units (one pixel = ``ifov_deg``; the small-angle
map is linear over the field), so the filter is one 6-state constant-velocity filter
whose process and measurement noise are block-diagonal per axis, run as its independent
blocks: :class:`tracker.kalman.ConstantVelocityKF` for the image position [px,
px/frame] and :class:`RangeFilter` for the range [m, m/frame].
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["RangeFilter"]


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
