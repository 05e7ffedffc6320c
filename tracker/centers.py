"""Centre-fitting methods compared in the paper (Sec. 3.2.1, Figs. 4, 12, 14).

Each is a plain function ``method(intensity, region=None) -> (x, y) | None`` [px]. All
return None when the image holds no significant target region ("nothing to fit",
:func:`tracker.region.target_region`); pass ``region`` to reuse one already found.

=====================  =======================================  ===========================================
method                 what it computes                         failure mode (tests/tracker/test_centers.py)
=====================  =======================================  ===========================================
``max_value``          the brightest pixel of the whole image   jumps to a hot pixel or a noise spike;
                       (first in raster order on ties)          whole pixels only; on a flat-topped
                                                                target the first plateau pixel (top-left)
``centroid``           mean (x, y) of the region's pixels       ignores intensity: pulled by dim pixels
                                                                (an appendage, partly covered edge
                                                                pixels, noise the threshold attaches)
``weighted_centroid``  sum x_i I_i / sum I_i over the region    (paper's choice) biased only by what the
                       (paper Eq. 9, docs/trackers.md)          region holds; fails when the region does
``hough_circle``       strongest circle of cv2.HoughCircles     needs a contour of some pixels: None, or a
                       (HOUGH_GRADIENT) on the whole image      spurious circle elsewhere, on small
                       normalised to 8 bits; 0.5 px accumulator (r < ~4 px) noisy targets; None on an
                                                                unresolved (1-2 px) target
``edge_circle``        algebraic least-squares circle (Kasa)    None on an unresolved (1 px) target (too
                       through the region's Canny edge points   few edge points); on a non-circular
                                                                outline the circle's centre, not the
                                                                target's (0.6 px off on an 8 px half-disc)
=====================  =======================================  ===========================================

Because ``edge_circle`` here uses only edge points next to the target region (those of
:mod:`tracker.edges`), it is about as good as the centroids on small noisy targets while
the region holds; the paper's edge-based methods (Fig. 13) degrade earlier, on edges of
the whole image.

Nothing here reads the range image: these are intensity-only methods.
"""
from __future__ import annotations

from typing import Callable

import cv2
import numpy as np

from .edges import target_edges
from .region import Region, target_region

__all__ = ["max_value", "centroid", "weighted_centroid", "hough_circle", "edge_circle",
           "kasa_circle", "METHODS"]

Center = tuple[float, float]


def _region(intensity: np.ndarray, region: Region | None) -> tuple[np.ndarray, Region | None]:
    img = np.asarray(intensity, dtype=np.float32)
    if img.ndim != 2 or img.size == 0:
        raise ValueError(f"intensity must be a non-empty 2-D array, got shape {img.shape}")
    return img, (region if region is not None else target_region(img))


def max_value(intensity: np.ndarray, region: Region | None = None) -> Center | None:
    """Position of the image's maximum (the whole image, not only the region)."""
    img, reg = _region(intensity, region)
    if reg is None:
        return None
    row, col = np.unravel_index(int(np.argmax(img)), img.shape)
    return float(col), float(row)


def centroid(intensity: np.ndarray, region: Region | None = None) -> Center | None:
    """Unweighted mean position of the target region's pixels."""
    img, reg = _region(intensity, region)
    if reg is None:
        return None
    rs, cs = reg.slices
    ys, xs = np.nonzero(reg.mask[rs, cs])
    return float(xs.mean() + cs.start), float(ys.mean() + rs.start)


def weighted_centroid(intensity: np.ndarray, region: Region | None = None) -> Center | None:
    """Intensity-weighted centroid over the target region (paper Eq. 9).

    ``x0 = sum x_i I_i / sum I_i``, ``y0 = sum y_i I_i / sum I_i``, i over the region's
    pixels, ``I`` the intensity as given (no background subtracted, as in the paper;
    the region holds only pixels well above the background). None when the region's
    summed intensity is not positive.
    """
    img, reg = _region(intensity, region)
    if reg is None:
        return None
    rs, cs = reg.slices
    w = np.where(reg.mask[rs, cs], img[rs, cs], np.float32(0)).astype(np.float64)
    m00 = w.sum()
    if not m00 > 0:
        return None
    x = (w.sum(axis=0) @ np.arange(cs.start, cs.stop)) / m00
    y = (w.sum(axis=1) @ np.arange(rs.start, rs.stop)) / m00
    return float(x), float(y)


def hough_circle(intensity: np.ndarray, region: Region | None = None, *, blur_sigma: float = 1.0,
                 canny_high: float = 100.0, votes: float = 10.0, min_radius: int = 1,
                 max_radius: int | None = None) -> Center | None:
    """Centre of the strongest circle found by ``cv2.HoughCircles`` (HOUGH_GRADIENT, dp=1).

    The whole image is mapped to 0..255 by ``(I - b) / (peak - b)`` (``b`` background,
    ``peak`` the region's maximum) and smoothed by a Gaussian of ``blur_sigma`` px.
    ``canny_high`` is HoughCircles' ``param1`` (its internal Canny upper threshold),
    ``votes`` its ``param2`` (accumulator threshold); radii in [min_radius, max_radius]
    (default half the image's smaller side).
    """
    img, reg = _region(intensity, region)
    if reg is None:
        return None
    b = reg.background.level
    peak = float(img[reg.mask].max())
    if not peak > b:
        return None
    img8 = np.clip((img - b) * (255.0 / (peak - b)), 0, 255).astype(np.uint8)
    if blur_sigma > 0:
        img8 = cv2.GaussianBlur(img8, (0, 0), blur_sigma)
    rmax = min(img.shape) // 2 if max_radius is None else int(max_radius)
    c = cv2.HoughCircles(img8, cv2.HOUGH_GRADIENT, dp=1, minDist=float(max(img.shape)),
                         param1=canny_high, param2=votes, minRadius=int(min_radius), maxRadius=rmax)
    if c is None or c.size == 0:
        return None
    return float(c[0, 0, 0]), float(c[0, 0, 1])


def kasa_circle(points: np.ndarray) -> tuple[float, float, float] | None:
    """Algebraic least-squares circle (Kasa 1976) through ``points`` (N, 2): (x, y, r).

    Solves ``x^2 + y^2 + D x + E y + F = 0`` in the least-squares sense on coordinates
    centred on the points' mean (for conditioning); centre ``(-D/2, -E/2)``,
    ``r = sqrt(D^2/4 + E^2/4 - F)``. None for fewer than 3 points or collinear points.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[0] < 3:
        return None
    m = pts.mean(axis=0)
    x, y = (pts - m).T
    A = np.column_stack((x, y, np.ones_like(x)))
    rhs = -(x * x + y * y)
    sol, _, rank, _ = np.linalg.lstsq(A, rhs, rcond=None)
    if rank < 3:
        return None
    D, E, F = sol
    r2 = D * D / 4 + E * E / 4 - F
    if not (np.isfinite(r2) and r2 > 0):
        return None
    return float(m[0] - D / 2), float(m[1] - E / 2), float(np.sqrt(r2))


def edge_circle(intensity: np.ndarray, region: Region | None = None, **edge_kw) -> Center | None:
    """Centre of the Kasa circle through the region's Canny edge points
    (:func:`tracker.edges.target_edges`, keywords passed on)."""
    img, reg = _region(intensity, region)
    if reg is None:
        return None
    fit = kasa_circle(target_edges(img, reg, **edge_kw))
    return None if fit is None else (fit[0], fit[1])


METHODS: dict[str, Callable[..., Center | None]] = {
    "max-value": max_value,
    "centroid": centroid,
    "weighted-centroid": weighted_centroid,
    "hough-circle": hough_circle,
    "edge-circle": edge_circle,
}
"""The five methods by name, in the paper's order of Fig. 12."""
