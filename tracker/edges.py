"""Canny edge points of a target region (paper Sec. 3.2.2, Fig. 7).

Steps: Gaussian smoothing of the intensity, gradient, hysteresis thresholds (cv2.Canny,
L2 gradient magnitude), done on a small window around the region so that noise edges
elsewhere in the frame never enter, then only edge pixels within ``dilate`` px of the
region are kept.

Scaling (documented choice): cv2.Canny needs an 8-bit image and absolute thresholds, and
the intensity scale (counts out of M pulses) varies by orders of magnitude with range.
So the window is mapped to 0..255 by ``(I - b) / (peak - b)``, ``b`` the background level
and ``peak`` the region's maximum, and the thresholds are fractions of the gradient
magnitude of a full-contrast step, ``4 * 255`` for the 3x3 Sobel operator: ``high = 0.3``,
``low = 0.12`` by default, i.e. an edge is a step of at least ~30 % of the target's peak
contrast after smoothing.

Subpixel refinement (documented addition, on by default): each Canny pixel is moved, by
at most half a step, to the vertex of the parabola through the gradient magnitude at the
pixel and its two neighbours along the gradient direction quantised to 0/45/90/135 deg
(the neighbours Canny's non-maximum suppression compares; Devernay, INRIA RR-2724, 1995). The paper uses the pixel positions; the refinement removes up
to a pixel from the extents w, h of a diagonal target (tests/tracker/test_rectangle.py).
"""
from __future__ import annotations

import cv2
import numpy as np

from .region import Region

__all__ = ["target_edges"]

_STEP = 4.0 * 255.0  # |Sobel 3x3| of a full-contrast 8-bit step
_DILATE = np.ones((3, 3), np.uint8)
# steps to the neighbour along the gradient for direction sectors 0, 45, 90, 135 deg
_SX = np.array([1, 1, 0, -1])
_SY = np.array([0, 1, 1, 1])


def target_edges(intensity: np.ndarray, region: Region, *, sigma: float = 0.7,
                 low: float = 0.12, high: float = 0.3, margin: int = 3,
                 dilate: int = 1, subpixel: bool = True) -> np.ndarray:
    """Canny edge points (x, y) of ``region`` in ``intensity``.

    Parameters
    ----------
    intensity : (H, W) array
    region : Region
        Found in ``intensity`` (same coordinates).
    sigma : float
        Gaussian smoothing [px] (0.7); 0 for none.
    low, high : float
        Hysteresis thresholds as fractions of a full-contrast step (0.12, 0.3).
    margin : int
        Pixels added around the region's bounding box for the Canny window (3).
    dilate : int
        Keep edge pixels within this many pixels (chessboard) of the region (1).
    subpixel : bool
        Refine each edge pixel along its gradient (True), see the module docstring.

    Returns
    -------
    (N, 2) float64 edge pixel coordinates (x, y); N may be 0.
    """
    H, W = intensity.shape
    x0, y0, x1, y1 = region.bbox
    x0, y0 = max(x0 - margin, 0), max(y0 - margin, 0)
    x1, y1 = min(x1 + margin, W - 1), min(y1 + margin, H - 1)
    patch = np.asarray(intensity[y0:y1 + 1, x0:x1 + 1], dtype=np.float32)
    mask = region.mask[y0:y1 + 1, x0:x1 + 1]
    b = region.background.level
    contrast = region.peak - b
    if not contrast > 0:
        return np.empty((0, 2))
    if sigma > 0:
        patch = cv2.GaussianBlur(patch, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
    norm = (patch - b) * (1.0 / contrast)
    img8 = cv2.convertScaleAbs(np.maximum(norm, 0.0), alpha=255.0)  # clip(255 norm, 0, 255)
    edges = cv2.Canny(img8, low * _STEP, high * _STEP, L2gradient=True)
    if dilate > 0:
        near = cv2.dilate(mask.view(np.uint8), _DILATE, iterations=int(dilate))
        edges &= near * np.uint8(255)
    ys, xs = np.nonzero(edges)
    if not subpixel or xs.size == 0:
        return np.column_stack((xs + x0, ys + y0)).astype(np.float64)
    gx = cv2.Sobel(norm, cv2.CV_32F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    gy = cv2.Sobel(norm, cv2.CV_32F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    magp = cv2.copyMakeBorder(cv2.magnitude(gx, gy), 1, 1, 1, 1, cv2.BORDER_REPLICATE).ravel()
    wp = edges.shape[1] + 2
    ex, ey = gx[ys, xs], gy[ys, xs]
    # gradient direction quantised to 0, 45, 90, 135 deg (the neighbours Canny's
    # non-maximum suppression compares): sector -> step (sx, sy) to the neighbour
    sector = np.rint(np.arctan2(ey, ex) * (4.0 / np.pi)).astype(np.intp) & 3
    sx, sy = _SX[sector], _SY[sector]
    flat = (ys + 1) * wp + (xs + 1)
    step = sy * wp + sx
    gm, g0, gp = magp[flat - step], magp[flat], magp[flat + step]
    curv = gm - 2.0 * g0 + gp  # < 0 at a maximum
    t = np.divide(0.5 * (gm - gp), curv, out=np.zeros(curv.shape), where=curv < 0)
    t = np.minimum(np.maximum(t, -0.5), 0.5)
    return np.column_stack((xs + x0 + t * sx, ys + y0 + t * sy))
