"""Target size from its image extent and range (paper Sec. 3.2.3, Eq. 28).

``W = 2 tan(ifov_deg * pi / 180 * w / 2) * L``, likewise ``H`` from ``h``, with ``w, h``
the rectangle's sides [px], ``ifov_deg`` the field of view of one pixel [deg] and ``L``
the range [m] at the weighted-centroid pixel.

Range choice (:func:`target_range`, documented): the range image value at the pixel
nearest the centroid; when that pixel has no return (NaN, or not positive), the median
of the valid ranges inside the target region; when the region has none either, the last
range the tracker knew (``last``); else None, and the size is None.
"""
from __future__ import annotations

import numpy as np

__all__ = ["size_from_extent", "target_range"]


def size_from_extent(w_px: float, h_px: float, range_m: float, ifov_deg: float) -> np.ndarray:
    """(W, H) [m] of a target whose image is ``w_px`` x ``h_px`` at ``range_m`` (Eq. 28).

    Raises
    ------
    ValueError
        If ``range_m`` or ``ifov_deg`` is not a positive finite number, or a side is negative.
    """
    if not (np.isfinite(range_m) and range_m > 0):
        raise ValueError(f"range_m must be a positive finite number, got {range_m!r}")
    if not (np.isfinite(ifov_deg) and ifov_deg > 0):
        raise ValueError(f"ifov_deg must be a positive finite number, got {ifov_deg!r}")
    if w_px < 0 or h_px < 0:
        raise ValueError(f"image extents must be >= 0, got w_px={w_px!r}, h_px={h_px!r}")
    half = np.deg2rad(ifov_deg) / 2.0  # ifov [rad] / 2
    return 2.0 * np.tan(half * np.array([w_px, h_px], dtype=np.float64)) * range_m


def target_range(range_image: np.ndarray | None, center, region_mask: np.ndarray | None = None,
                 last: float | None = None) -> float | None:
    """Range [m] for the size: at the centroid pixel, else region median, else ``last``, else None.

    Parameters
    ----------
    range_image : (H, W) array or None
        Range [m], NaN where no return.
    center : (x, y)
        Weighted centroid [px].
    region_mask : (H, W) bool, optional
        The target region.
    last : float, optional
        The last range known to the caller.
    """
    if range_image is not None:
        H, W = range_image.shape
        col, row = int(round(float(center[0]))), int(round(float(center[1])))
        if 0 <= row < H and 0 <= col < W:
            r = float(range_image[row, col])
            if np.isfinite(r) and r > 0:
                return r
        if region_mask is not None:
            vals = range_image[region_mask]
            vals = vals[np.isfinite(vals) & (vals > 0)]
            if vals.size:
                return float(np.median(vals))
    if last is not None and np.isfinite(last) and last > 0:
        return float(last)
    return None
