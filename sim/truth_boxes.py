"""The three truth boxes of a frame, with their names and reasons (docs/metrics.md#truth-boxes).

``body``
    The minimum-area rotated rectangle of the projected vertices of the target's *body*
    parts (fuselage, gear, motors; :attr:`sim.targets.Target.body`), without the
    propellers. The paper measures its tracker's sizes against the body, so this is the
    reference: centre error, IoU and size error use it by default.
``deployed``
    The same rectangle of every part as rendered, the propellers' swept discs included
    (the store's ``corners_px``). At 51 m the Elf 4's is about 20 x 8.5 px against the
    body's 12 x 8.5 px: a box no intensity tracker can fit, since the discs return little.
``imaged``
    The rectangle around the pixels that return at least half a full pixel's signal:
    pixels whose ``coverage`` (the fraction of the pixel the target covers, a translucent
    disc counted at its opacity) is at least :data:`IMAGED_MIN_COVERAGE`. For a target of
    one reflectance that is half the return of a pixel the opaque target fills at the same
    range: what an ideal tracker could see. A target that fills no pixel that much (a
    sub-pixel target) gives the box of its most-covered pixel.

Every box is ``(4, 2)`` corners [px] in ``cv2.boxPoints`` order; its centre is the mean
of its corners (the centre the toolkits use); NaN where the frame has no such box.
"""
from __future__ import annotations

import numpy as np

TRUTH_BOXES = ("body", "deployed", "imaged")
"""Names of the truth boxes, the default (``body``, the paper's reference) first."""
DEFAULT_TRUTH = "body"
IMAGED_MIN_COVERAGE = 0.5
"""A pixel is imaged when the target covers at least this fraction of it (half a full pixel's signal)."""
STORE_ARRAYS = {"body": "corners_body_px", "deployed": "corners_px", "imaged": "corners_imaged_px"}
"""Store array holding each truth box, (N, 4, 2) [px]."""


def check_truth(name: str) -> str:
    """``name`` if it is a truth box name, else ValueError naming the choices."""
    if name not in TRUTH_BOXES:
        raise ValueError(f"truth: must be one of {', '.join(TRUTH_BOXES)}, got {name!r}")
    return name


def min_area_box(points_2d: np.ndarray) -> np.ndarray:
    """(4, 2) float64 corners of ``cv2.minAreaRect`` of (N, 2) points, cv2.boxPoints order;
    NaN when there are no finite points."""
    import cv2

    p = np.asarray(points_2d, float)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) == 0:
        return np.full((4, 2), np.nan)
    return cv2.boxPoints(cv2.minAreaRect(p.astype(np.float32))).astype(np.float64)


def imaged_box(coverage: np.ndarray, *, min_coverage: float = IMAGED_MIN_COVERAGE) -> np.ndarray:
    """The ``imaged`` box (4, 2) [px] of one frame's coverage map (H, W).

    The minimum-area rectangle of the squares of the pixels with ``coverage >=
    min_coverage`` (pixel (r, c) spans x in [c - 0.5, c + 0.5], y in [r - 0.5, r + 0.5]);
    the square of the most-covered pixel when none reaches it; NaN when nothing is covered.
    """
    cov = np.nan_to_num(np.asarray(coverage, float))
    if cov.ndim != 2:
        raise ValueError(f"coverage must have shape (H, W), got {cov.shape}")
    rows, cols = np.nonzero(cov >= min_coverage)
    if rows.size == 0:
        if not (cov > 0).any():
            return np.full((4, 2), np.nan)
        r, c = np.unravel_index(int(np.argmax(cov)), cov.shape)
        rows, cols = np.array([r]), np.array([c])
    d = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    pts = (np.stack([cols, rows], axis=1)[:, None, :] + d[None]).reshape(-1, 2)
    return min_area_box(pts)


def imaged_boxes(coverage: np.ndarray) -> np.ndarray:
    """:func:`imaged_box` of every frame of (N, H, W) coverage maps -> (N, 4, 2) [px]."""
    return np.stack([imaged_box(c) for c in np.asarray(coverage)]) if len(coverage) else np.zeros((0, 4, 2))


def box_centers(corners: np.ndarray) -> np.ndarray:
    """Centres (..., 2) [px] of boxes (..., 4, 2): the mean of the corners (NaN propagates)."""
    return np.asarray(corners, float).mean(axis=-2)
