"""Rotated target rectangle from edge points by PCA (paper Sec. 3.2.2, docs/trackers.md#rotated-rectangle).

Given edge points (x_i, y_i) and the weighted centroid (x0, y0):

* ``D`` = the points minus (x0, y0), one row per point; ``Sigma = D^T D / (n - 1)``;
* ``v1`` = eigenvector of the largest eigenvalue, ``theta = atan2(v1[1], v1[0])``;
* ``w``, ``h`` = extents (max - min) of the points along ``v1`` and ``v2 = (-v1[1], v1[0])``;
* corners = (x0, y0) + R(theta) (+-w/2, +-h/2), R = [[cos, -sin], [sin, cos]].

Choices (documented):

* The rectangle is centred on (x0, y0), as in the paper, not on the midpoint of the
  extents; when the edge points are not symmetric about the centroid the box is not
  the tightest one around them.
* ``theta`` is returned in (-90, 90] deg: the eigenvector's sign is arbitrary and a
  rectangle is unchanged by a half turn. It is computed in closed form for the 2x2
  symmetric matrix, ``theta = atan2(2 s_xy, s_xx - s_yy) / 2``, the same axis as
  ``atan2(v1[1], v1[0])``.
* Corner order: (-w/2, -h/2), (+w/2, -h/2), (+w/2, +h/2), (-w/2, +h/2) rotated, i.e.
  top-left, top-right, bottom-right, bottom-left at theta = 0 (the order of paper Table 1).

Accuracy on drawn targets (tests/tracker/test_rectangle.py): the angle of the edge-point
PCA is limited by the few pixel-quantised edge points of a small target. For elongated
targets (aspect >= 4, 20+ px long) it is within 2 deg over -60..60 deg; for a 12 x 8 px
drone-sized ellipse it is off by up to ~8 deg (rms ~4 deg), where the intensity second
moments (:func:`moment_angle`, what CamShift uses) stay within 0.5 deg. Extents are
within 1 px of the drawn size with the subpixel edge points of :mod:`tracker.edges`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RotatedBox", "rotated_corners", "pca_rectangle", "pca_angle", "moment_angle",
           "rectangle_from_corners"]


@dataclass(frozen=True)
class RotatedBox:
    """A rotated rectangle: ``center`` (x, y) [px], sides ``w`` (along ``theta``), ``h`` [px],
    ``theta`` [rad] from +x towards +y."""

    center: np.ndarray
    w: float
    h: float
    theta: float

    @property
    def corners(self) -> np.ndarray:
        """(4, 2) corners, see :func:`rotated_corners`."""
        return rotated_corners(self.center, self.w, self.h, self.theta)


def rotated_corners(center, w: float, h: float, theta: float) -> np.ndarray:
    """Corners (4, 2) of the rectangle centred at ``center`` with sides w, h rotated by theta.

    ``p' = c + R p`` for ``p`` in (-w/2, -h/2), (w/2, -h/2), (w/2, h/2), (-w/2, h/2),
    ``R = [[cos theta, -sin theta], [sin theta, cos theta]]``.
    """
    c, s = np.cos(theta), np.sin(theta)
    p = np.array([[-w, -h], [w, -h], [w, h], [-w, h]], dtype=np.float64) * 0.5
    R = np.array([[c, -s], [s, c]])
    return np.asarray(center, dtype=np.float64) + p @ R.T


def _axis_angle(sxx: float, syy: float, sxy: float) -> float:
    """Angle (-pi/2, pi/2] of the principal axis of [[sxx, sxy], [sxy, syy]]."""
    th = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
    return float(th + np.pi) if th <= -np.pi / 2 else float(th)


def pca_angle(points: np.ndarray, center) -> float | None:
    """Principal direction theta [rad] of ``points`` (N, 2) about ``center``; None if N < 2."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[0] < 2:
        return None
    D = pts - np.asarray(center, dtype=np.float64)
    S = D.T @ D / (D.shape[0] - 1)  # Sigma = D^T D / (n - 1)
    return _axis_angle(S[0, 0], S[1, 1], S[0, 1])


def moment_angle(intensity: np.ndarray, mask: np.ndarray) -> float | None:
    """Principal axis [rad] of the intensity distribution over ``mask`` (central second
    moments, as in CamShift); None if the mask holds no positive intensity."""
    ys, xs = np.nonzero(mask)
    wts = np.clip(np.asarray(intensity, dtype=np.float64)[ys, xs], 0, None)
    m = wts.sum()
    if not m > 0:
        return None
    x0, y0 = (wts @ xs) / m, (wts @ ys) / m
    dx, dy = xs - x0, ys - y0
    return _axis_angle((wts @ (dx * dx)) / m, (wts @ (dy * dy)) / m, (wts @ (dx * dy)) / m)


def pca_rectangle(points: np.ndarray, center, *, theta: float | None = None) -> RotatedBox | None:
    """Rotated rectangle of edge ``points`` (N, 2) centred at ``center`` (paper Sec. 3.2.2).

    Parameters
    ----------
    points : (N, 2) array
        Edge points (x, y) [px].
    center : (2,)
        The weighted centroid (x0, y0) the points are centred on [px].
    theta : float, optional
        Use this orientation [rad] instead of the PCA of the points.

    Returns
    -------
    RotatedBox, or None when there are fewer than 2 points.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[0] < 2:
        return None
    c = np.asarray(center, dtype=np.float64)
    if theta is None:
        theta = pca_angle(pts, c)
    D = pts - c
    v1 = np.array([np.cos(theta), np.sin(theta)])
    v2 = np.array([-v1[1], v1[0]])
    u, v = D @ v1, D @ v2
    return RotatedBox(c, float(u.max() - u.min()), float(v.max() - v.min()), float(theta))


def rectangle_from_corners(corners) -> RotatedBox:
    """Centre (mean of corners), side lengths and angle of a rectangle given by 4 corners.

    ``w`` = |c1 - c0|, ``h`` = |c2 - c1|, ``theta`` = angle of c0 -> c1 folded to (-90, 90].
    """
    c = np.asarray(corners, dtype=np.float64)
    if c.shape != (4, 2):
        raise ValueError(f"corners must have shape (4, 2), got {c.shape}")
    d01, d12 = c[1] - c[0], c[2] - c[1]
    th = float(np.arctan2(d01[1], d01[0]))
    if th > np.pi / 2:
        th -= np.pi
    elif th <= -np.pi / 2:
        th += np.pi
    return RotatedBox(c.mean(axis=0), float(np.hypot(*d01)), float(np.hypot(*d12)), th)
