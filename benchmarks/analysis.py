"""What the paper's figures draw and its claims measure, computed on one loaded sequence:
the sequence itself (:func:`as_data`), the frames the drone is in view, the five centre
methods over frames, a tracker's result, the first-frame box of Table 1, the return budget
of a pixel and the track-loss frame. Metrics come from :mod:`benchmarks.metrics`; the
figures (:mod:`benchmarks.figures`) draw these, :mod:`benchmarks.claims` measures them.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

import tracker
from tracker.centers import METHODS, weighted_centroid
from tracker.edges import target_edges
from tracker.rectangle import pca_rectangle
from tracker.region import find_regions, target_region
from tracker.size import size_from_extent, target_range

from .harness import SequenceData, load_sequence, prediction_arrays, resolve_trackers, track_sequence
from .metrics import center_location_error, track_loss_frame


# ------------------------------------------------------------------------- sequences

def as_data(seq):
    """A :class:`benchmarks.harness.SequenceData` (with images) from a store path, an open
    :class:`sim.sequence.Sequence` or a SequenceData (returned as is).

    Raises
    ------
    ValueError
        A SequenceData whose images were released (:meth:`SequenceData.release_images`).
    sim.store.StoreError
        The path is not a complete sequence store.
    """
    if isinstance(seq, SequenceData):
        if len(seq.frames) != seq.n_frames:
            raise ValueError(f"sequence {seq.id!r}: its images were released; load it again")
        return seq
    path = getattr(seq, "path", seq)
    return load_sequence(Path(path))


def in_view(data) -> np.ndarray:
    """(N,) bool: the drone covers some pixel of the frame (its true centre is finite).

    Wider than ``data.present``: the simulator flags a frame absent also when the drone is
    in view but returns less than one expected signal photoelectron per frame (beyond
    ~770 m in ``elf4_long_range``); the long-range figures and claims are about those
    frames too."""
    cov = np.array([float(np.nansum(f.truth.coverage)) for f in data.frames])
    return (cov > 0) & np.isfinite(data.center_px).all(axis=1)


# ------------------------------------------------------------------- centre methods

def centre_table(data, frames) -> dict[str, np.ndarray]:
    """Centres (len(frames), 2) [px] of the five methods (:data:`tracker.centers.METHODS`),
    NaN where a method finds nothing; every method uses the same target region per frame
    (:func:`tracker.region.target_region`), as in the tracker."""
    idx = list(frames)
    out = {m: np.full((len(idx), 2), np.nan) for m in METHODS}
    for j, i in enumerate(idx):
        img = data.frames[i].intensity
        reg = target_region(img)
        if reg is None:
            continue
        for m, fn in METHODS.items():
            c = fn(img, reg)
            if c is not None:
                out[m][j] = c
    return out


def centre_errors(data, frames, table=None) -> dict[str, np.ndarray]:
    """CLE [px] per method over ``frames`` (NaN where the method finds nothing or the target
    is absent)."""
    idx = np.asarray(list(frames), dtype=int)
    table = table if table is not None else centre_table(data, idx)
    return {m: center_location_error(c, data.center_px[idx], present=data.present[idx])
            for m, c in table.items()}


# ------------------------------------------------------------------------- trackers

def tracker_result(data, name: str, results=None) -> dict:
    """The result record of tracker ``name`` on ``data``: from ``results`` (a dict name ->
    record, or a list of records) when it holds one for this sequence, else run now
    (:func:`benchmarks.harness.track_sequence`)."""
    if results:
        recs = results.values() if isinstance(results, dict) else results
        for r in recs:
            if (r.get("tracker") == name and r.get("status") == "ok"
                    and r["sequence"].get("n_frames") == data.n_frames
                    and r["sequence"].get("id") in (data.id, None)):
                return r
    rec = track_sequence(resolve_trackers([name])[0], data)
    if rec["status"] != "ok":
        e = rec["error"]
        raise RuntimeError(f"tracker {name} crashed on {data.id} at frame {e['frame']}: "
                           f"{e['type']}: {e['message']}")
    return rec


def loss_frame(data, rec, mask=None) -> int | None:
    """Track-loss frame of ``rec`` (:func:`benchmarks.metrics.track_loss_frame` over the
    frames of ``mask``, default the frames in view, :func:`in_view`), an index
    into the sequence; None if never lost."""
    mask = in_view(data) if mask is None else np.asarray(mask, bool)
    e = center_location_error(prediction_arrays(rec)["center_px"], data.center_px, present=mask)
    p = np.flatnonzero(mask)
    if p.size == 0:
        return None
    k = track_loss_frame(e[p])
    return None if k is None else int(p[k])


# ----------------------------------------------------------- first frame and budget

def rectangle_steps(intensity, *, tracker_params=None) -> dict | None:
    """The steps of the paper's first-frame detection and rectangle (Sec. 3.2, Figs. 15, 16, 19)
    with the improved Mean-Shift tracker's own settings: target region, weighted centroid,
    Canny edge points, extents along x/y about the centroid, PCA rotated box. None when the
    frame holds no significant target region."""
    t = tracker.create("improved-meanshift", **(tracker_params or {}))
    img = np.asarray(intensity, dtype=np.float32)
    regs = find_regions(img, k=t.k, alpha=t.alpha, max_regions=1)
    if not regs:
        return None
    reg = regs[0]
    c = np.asarray(weighted_centroid(img, reg))
    pts = target_edges(img, reg, sigma=t.canny_sigma, low=t.canny_low, high=t.canny_high,
                       subpixel=t.subpixel_edges)
    upright = pca_rectangle(pts, c, theta=0.0) if len(pts) >= 2 else None
    box = t.rectangle(img, reg, c)
    return {"region": reg, "center": c, "edges": pts, "upright": upright, "box": box}


def first_frame_box(data, frame=None) -> dict | None:
    """The improved Mean-Shift's first-frame box on ``frame`` (default the sequence's
    initialisation frame, the first with the target present), as its automatic start
    computes it: target region, weighted centroid, Canny + PCA box, Eq. 28 size at the
    centroid pixel's range. None when the frame holds no significant target region.

    Returns
    -------
    dict with ``frame``, ``corners_px`` (4, 2), ``center_px`` (2,), ``w_px``, ``h_px``,
    ``theta_deg``, ``range_m`` (None when no range), ``size_mm`` (2,) (NaN without range),
    and the truth: ``true_center_px``, ``true_corners_px``, ``true_range_m``,
    ``body_mm`` and ``deployed_mm`` (the store's projected sizes).
    """
    data = as_data(data)
    i = data.init_frame if frame is None else int(frame)
    f = data.frames[i]
    steps = rectangle_steps(f.intensity)
    if steps is None:
        return None
    box, c = steps["box"], steps["center"]
    L = target_range(f.range_m, c, steps["region"].mask)
    size = (size_from_extent(box.w, box.h, L, f.ifov_deg) * 1e3 if L is not None
            else np.full(2, np.nan))
    return {
        "frame": i, "corners_px": box.corners, "center_px": np.asarray(c, float),
        "w_px": box.w, "h_px": box.h, "theta_deg": math.degrees(box.theta), "range_m": L,
        "size_mm": size, "true_center_px": np.asarray(f.truth.center_px, float),
        "true_corners_px": np.asarray(f.truth.corners_px, float),
        "true_range_m": float(f.truth.range_m), "body_mm": 1e3 * np.asarray(data.size_body_m[i]),
        "deployed_mm": 1e3 * np.asarray(data.size_deployed_m[i]),
    }


def return_budget(frame, pulses: int) -> dict:
    """Expected detections of the target's brightest pixel against the background
    (docs/physics.md#first-photon-law, one pixel, ``pulses`` pulses): ``signal_pe`` [pe/pulse] (truth), ``background_pe``
    [primary events/gate] at that pixel, ``excess`` = M e^-b (1 - e^-s) [detections/frame],
    ``noise`` = sqrt(M p (1 - p)) with p = 1 - e^-b, ``snr`` = excess / noise, ``pixel``
    (x, y). NaN when the frame holds no signal."""
    s_img = np.asarray(frame.signal_photons, dtype=float)
    if not np.isfinite(s_img).any() or not np.nanmax(s_img) > 0:
        return {"signal_pe": 0.0, "background_pe": float(np.nanmean(frame.background_pe)),
                "excess": 0.0, "noise": math.nan, "snr": 0.0, "pixel": (math.nan, math.nan),
                "pulses": int(pulses)}
    row, col = np.unravel_index(int(np.nanargmax(s_img)), s_img.shape)
    s = float(s_img[row, col])
    b = float(np.asarray(frame.background_pe, dtype=float)[row, col])
    m = int(pulses)
    excess = m * math.exp(-b) * (1.0 - math.exp(-s))
    p = 1.0 - math.exp(-b)
    noise = math.sqrt(m * p * (1.0 - p)) if 0 < p < 1 else math.nan
    return {"signal_pe": s, "background_pe": b, "excess": excess, "noise": noise,
            "snr": excess / noise if noise and math.isfinite(noise) else math.nan,
            "pixel": (float(col), float(row)), "pulses": m}
