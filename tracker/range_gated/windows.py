"""Pixel windows of the range-gated tracker: the (rows, cols) slices of a box around a
point, grown, and whether a region touches the image border.

Coordinates as :mod:`tracker.base`: x = column, y = row, pixel centres at integers.
"""
from __future__ import annotations

import math

__all__ = ["pixel_window", "grow_window", "touches_border"]


def pixel_window(center, half, shape) -> tuple[slice, slice] | None:
    """Pixels within ``half`` (hx, hy) px of ``center`` (x, y), clipped; None if off the image."""
    H, W = shape
    cx, cy = float(center[0]), float(center[1])
    if not (math.isfinite(cx) and math.isfinite(cy)):
        return None
    c0, c1 = max(int(math.floor(cx - half[0] + 0.5)), 0), min(int(math.ceil(cx + half[0] - 0.5)) + 1, W)
    r0, r1 = max(int(math.floor(cy - half[1] + 0.5)), 0), min(int(math.ceil(cy + half[1] - 0.5)) + 1, H)
    if c0 >= c1 or r0 >= r1:
        return None
    return slice(r0, r1), slice(c0, c1)


def grow_window(sl: tuple[slice, slice], n: int, shape) -> tuple[slice, slice]:
    """``sl`` (rows, cols) grown by ``n`` px on every side, clipped to the image ``shape``."""
    rs, cs = sl
    return (slice(max(rs.start - n, 0), min(rs.stop + n, shape[0])),
            slice(max(cs.start - n, 0), min(cs.stop + n, shape[1])))


def touches_border(reg, shape) -> bool:
    """Whether region ``reg`` touches the image border (a target partly outside the field)."""
    x0, y0, x1, y1 = reg.bbox
    return x0 <= 0 or y0 <= 0 or x1 >= shape[1] - 1 or y1 >= shape[0] - 1
