"""Drawn targets whose answer is known, for tests and the performance benchmark.

Independent of the simulator: a target is a filled ellipse or rectangle drawn by exact
pixel coverage (polygon intersection areas), so its centre, axes and angle are exact,
plus Poisson or Gaussian noise from a caller-supplied ``numpy.random.Generator``.

Coordinates follow docs/architecture.md#image-coordinates: x = column, y = row, pixel centres at integers; a pixel
(row i, col j) covers ``[j - 0.5, j + 0.5] x [i - 0.5, i + 0.5]``. Angles are in degrees,
measured from +x towards +y (clockwise on screen, as OpenCV draws).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from .base import FrameView

__all__ = ["outline", "coverage", "polygon_coverage", "draw", "add_noise", "MovingTarget", "moving_target_frames"]


def outline(center: tuple[float, float], size: tuple[float, float], angle_deg: float = 0.0, *,
            kind: str = "ellipse", n_vertices: int = 720) -> np.ndarray:
    """Vertices (N, 2) of the shape's outline: rectangle corners, or an ellipse polygon.

    The ellipse polygon has ``n_vertices`` vertices placed so that it has the same area
    as the ellipse (radii scaled by ``sqrt(2 pi / (n sin(2 pi / n)))``); its centroid is
    the ellipse's centre exactly (central symmetry).
    """
    if kind not in ("ellipse", "rectangle"):
        raise ValueError(f"kind must be 'ellipse' or 'rectangle', got {kind!r}")
    a, b = size[0] / 2.0, size[1] / 2.0
    if kind == "ellipse":
        n = int(n_vertices)
        t = 2 * np.pi * np.arange(n) / n
        f = np.sqrt(2 * np.pi / (n * np.sin(2 * np.pi / n)))
        u, v = f * a * np.cos(t), f * b * np.sin(t)
    else:
        u = np.array([-a, a, a, -a])
        v = np.array([-b, -b, b, b])
    th = np.deg2rad(angle_deg)
    c, s = np.cos(th), np.sin(th)
    return np.column_stack((center[0] + u * c - v * s, center[1] + u * s + v * c))


def coverage(
    shape: tuple[int, int],
    center: tuple[float, float],
    size: tuple[float, float],
    angle_deg: float = 0.0,
    *,
    kind: str = "ellipse",
) -> np.ndarray:
    """Fraction of each pixel covered by a filled ellipse or rectangle (exact polygon areas).

    Parameters
    ----------
    shape : (H, W)
        Image shape [px].
    center : (x, y)
        Shape centre [px].
    size : (w, h)
        Full lengths of the shape's axes [px] before rotation: ellipse diameters or
        rectangle sides. ``w`` lies along the direction ``angle_deg``.
    angle_deg : float
        Rotation of the ``w`` axis from +x towards +y [deg].
    kind : {"ellipse", "rectangle"}
        The ellipse is a 720-gon of the same area (:func:`outline`).

    Returns
    -------
    (H, W) float32 in [0, 1]: area of pixel ∩ shape, by shapely polygon intersection.
    """
    return polygon_coverage(shape, outline(center, size, angle_deg, kind=kind))


def polygon_coverage(shape: tuple[int, int], vertices: np.ndarray) -> np.ndarray:
    """Fraction (H, W) float32 of each pixel covered by the polygon ``vertices`` (N, 2) (x, y)."""
    H, W = shape
    poly = shapely.Polygon(np.asarray(vertices, dtype=np.float64))
    out = np.zeros((H, W), np.float32)
    x0, y0, x1, y1 = poly.bounds
    c0, c1 = max(int(np.floor(x0 + 0.5)), 0), min(int(np.ceil(x1 + 0.5)), W)
    r0, r1 = max(int(np.floor(y0 + 0.5)), 0), min(int(np.ceil(y1 + 0.5)), H)
    if c0 >= c1 or r0 >= r1:
        return out
    cols, rows = np.meshgrid(np.arange(c0, c1), np.arange(r0, r1))
    cells = shapely.box(cols - 0.5, rows - 0.5, cols + 0.5, rows + 0.5)
    out[r0:r1, c0:c1] = shapely.area(shapely.intersection(cells, poly))
    return out


def draw(
    shape: tuple[int, int],
    center: tuple[float, float],
    size: tuple[float, float],
    angle_deg: float = 0.0,
    *,
    amplitude: float = 1.0,
    background: float = 0.0,
    kind: str = "ellipse",
) -> np.ndarray:
    """Noise-free image ``background + amplitude * coverage`` (float32), see :func:`coverage`."""
    cov = coverage(shape, center, size, angle_deg, kind=kind)
    return (background + amplitude * cov).astype(np.float32)


def add_noise(image: np.ndarray, rng: np.random.Generator, *, kind: str = "poisson",
              sigma: float = 0.0) -> np.ndarray:
    """Noisy copy of a mean image (float32).

    ``kind="poisson"``: counts drawn with mean ``image`` (negative means clipped to 0).
    ``kind="gaussian"``: ``image + N(0, sigma^2)`` per pixel.
    """
    if kind == "poisson":
        return rng.poisson(np.clip(image, 0.0, None)).astype(np.float32)
    if kind == "gaussian":
        return (image + rng.normal(0.0, sigma, image.shape)).astype(np.float32)
    raise ValueError(f"kind must be 'poisson' or 'gaussian', got {kind!r}")


@dataclass(frozen=True)
class MovingTarget:
    """One drawn frame of a moving target and its truth (``center``, ``size``, ``angle_deg``)."""

    frame: FrameView
    center: tuple[float, float]
    size: tuple[float, float]
    angle_deg: float
    visible: bool


def moving_target_frames(
    n_frames: int,
    rng: np.random.Generator,
    *,
    ifov_deg: float,
    shape: tuple[int, int] = (64, 64),
    size: tuple[float, float] = (12.0, 8.0),
    path_center: tuple[float, float] = (32.0, 32.0),
    path_radii: tuple[float, float] = (16.0, 10.0),
    speed_px: float = 1.0,
    amplitude: float = 30.0,
    background: float = 1.0,
    range_m: float = 51.0,
    kind: str = "ellipse",
) -> list[MovingTarget]:
    """An ellipse-shaped drone moving along an elliptical path with Poisson noise.

    The target moves ``speed_px`` per frame (arc length, approximately) along the path
    ``path_center + path_radii * (cos t, sin t)``; its ``w`` axis follows the direction of
    motion. The range image holds ``range_m`` where the target covers a pixel, NaN
    elsewhere. Intensity is Poisson counts with mean ``background + amplitude * coverage``.
    ``ifov_deg`` is the drawn sensor's pixel field of view [deg] (no histogram: intensity
    and range only).
    """
    out = []
    t = 0.0
    rx, ry = path_radii
    for _ in range(n_frames):
        cx = path_center[0] + rx * np.cos(t)
        cy = path_center[1] + ry * np.sin(t)
        vx, vy = -rx * np.sin(t), ry * np.cos(t)
        ang = float(np.degrees(np.arctan2(vy, vx)))
        cov = coverage(shape, (cx, cy), size, ang, kind=kind)
        img = add_noise(background + amplitude * cov, rng, kind="poisson")
        rng_img = np.where(cov > 0, np.float32(range_m), np.float32(np.nan)).astype(np.float32)
        fr = FrameView(img, rng_img, ifov_deg)
        out.append(MovingTarget(fr, (float(cx), float(cy)), tuple(size), ang, bool(cov.any())))
        t += speed_px / max(np.hypot(vx, vy), 1e-9)
    return out
