"""Detection and measurement on gated (possibly accumulated) maps: the most significant
cell of a search window, and the region, centroid and excess around it.
"""
from __future__ import annotations

import cv2
import numpy as np

from ..region import Background, Region
from .accumulation import AccumulatedMaps, box3_sums
from .poisson import best_cell, poisson_z

__all__ = ["detect", "measure_region"]

_BOX3 = np.ones((3, 3), np.uint8)


def detect(maps: AccumulatedMaps, roi, n_extra: float, *, alpha: float, accumulating: bool):
    """Most significant 1 x 1 / 3 x 3 cell of ``maps`` in ``roi`` (rows, cols slices):
    (row, col, corrected p) or None when no cell passes ``alpha``.

    The p-value (:func:`best_cell` on the effective counts) is multiplied by the number
    of tests: 2 scales x the window's pixels x ``n_extra`` (range candidates) x 2 when
    ``accumulating`` (the current frame and the accumulation are both tested)."""
    rs, cs = roi
    n1, m1, n3, m3 = maps.effective()
    width = cs.stop - cs.start
    trials = 2.0 * (rs.stop - rs.start) * width * max(n_extra, 1.0) * (2.0 if accumulating else 1.0)
    best = None
    for n, m in ((n1, m1), (n3, m3)):
        cell = best_cell(n[rs, cs], m[rs, cs])
        if cell is None:
            continue
        r, c = divmod(cell[0], width)
        p = cell[1] * trials
        if best is None or p < best[2]:
            best = (r + rs.start, c + cs.start, p)
    if best is None or not best[2] < alpha:
        return None
    return best


def measure_region(maps: AccumulatedMaps, obs, peak, anchor=None, *, k: float, min_resolved_px: int):
    """Region, centre and excess of the detection at ``peak`` (row, col).

    The region is the 8-connected component of pixels of the observation window
    ``obs`` whose score (:func:`poisson_z` of the effective counts) exceeds ``k``,
    among those touching ``anchor`` (rows, cols slices; default the 3 x 3 pixels
    around ``peak``), with the largest excess; without one, the best pixel next to
    ``peak``. It is *resolved* with at least ``min_resolved_px`` pixels. The centre is
    the excess-weighted centroid of the region (grown by one pixel when unresolved:
    the sub-pixel position of a target smaller than a pixel).

    Returns (center (2,) [px], Region, resolved, per-frame excess in the aperture
    around the region [counts])."""
    shape = maps.C.shape
    n1, m1, _, _ = maps.effective()
    rs, cs = obs
    z = poisson_z(n1[rs, cs], m1[rs, cs])
    E = maps.C - maps.B  # excess (accumulated units)
    above = (z > k).astype(np.uint8)
    n_lab, labels = cv2.connectedComponents(above, connectivity=8, ltype=cv2.CV_32S)
    r0, c0 = rs.start, cs.start
    pr, pc = peak
    if anchor is None:
        anchor = (slice(max(pr - 1, 0), pr + 2), slice(max(pc - 1, 0), pc + 2))
    ar = slice(max(anchor[0].start, rs.start) - r0, min(anchor[0].stop, rs.stop) - r0)
    ac = slice(max(anchor[1].start, cs.start) - c0, min(anchor[1].stop, cs.stop) - c0)
    mask_sub = None
    if n_lab > 1 and ar.start < ar.stop and ac.start < ac.stop:
        cand = np.unique(labels[ar, ac])
        cand = cand[cand > 0]
        if cand.size:
            Es = E[rs, cs]
            sums = [float(Es[labels == lab].sum()) for lab in cand]
            mask_sub = labels == cand[int(np.argmax(sums))]
    if mask_sub is None:  # no pixel above k next to the detection: its best pixel
        win = (slice(max(pr - 1, rs.start), min(pr + 2, rs.stop)),
               slice(max(pc - 1, cs.start), min(pc + 2, cs.stop)))
        zz = z[win[0].start - r0:win[0].stop - r0, win[1].start - c0:win[1].stop - c0]
        j = int(np.argmax(zz))
        rr, cc = divmod(j, zz.shape[1])
        mask_sub = np.zeros(z.shape, bool)
        mask_sub[win[0].start - r0 + rr, win[1].start - c0 + cc] = True
    mask = np.zeros(shape, bool)
    mask[rs, cs] = mask_sub
    npx = int(mask.sum())
    resolved = npx >= min_resolved_px
    wmask = mask if resolved else cv2.dilate(mask.view(np.uint8), _BOX3).astype(bool)
    wts = np.where(wmask, np.maximum(E, 0.0), 0.0)
    sw = wts.sum()
    ys, xs = np.nonzero(mask)
    if sw > 0:
        center = np.array([(wts.sum(axis=0) @ np.arange(shape[1])) / sw,
                           (wts.sum(axis=1) @ np.arange(shape[0])) / sw])
    else:
        center = np.array([xs.mean(), ys.mean()], dtype=np.float64)
    bbox = (int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max()))
    ev = E[mask]
    e3 = box3_sums(E)[mask]
    reg = Region(mask=mask, bbox=bbox, n_pixels=npx, signal=float(ev.sum()),
                 excess=float(ev.sum()), peak=float(ev.max()), peak3=float(e3.max()),
                 trials=float(z.size), background=Background(0.0, 1.0, False))
    x0, y0, x1, y1 = bbox
    ap = (slice(max(y0 - 1, 0), y1 + 2), slice(max(x0 - 1, 0), x1 + 2))
    w1 = maps.W1[ap]
    per_frame = float(E[ap].sum() / max(float(w1.max()) if w1.size else 1.0, 1.0))
    return center, reg, resolved, per_frame
