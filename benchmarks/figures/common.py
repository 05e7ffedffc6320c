"""What the paper figures share: loading a sequence, drawing an intensity image as the paper
does, the five centre methods over frames, tracker results, frame selection by range.

Drawing conventions (every figure)
----------------------------------
* Images in image coordinates (docs/architecture.md#image-coordinates): origin top-left, x = column to the right,
  y = row downwards, pixel centres at integers (``imshow`` extent -0.5 .. W - 0.5).
* Intensity (detections per pixel and frame) in false colour (``jet``, as the paper
  draws its intensity images) with a colour bar; range in ``turbo`` with "no return"
  shown grey.
* Truth: white ``+`` and a white box (``cv2.minAreaRect`` of the whole drone, propellers
  included); a tracker: a magenta dashed box and ``x``.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

INTENSITY_CMAP = "jet"
RANGE_CMAP = "turbo"
TRUTH_COLOUR = "white"
TRACK_COLOUR = "magenta"
METHOD_STYLE = {  # centre method -> (label, marker, colour); open markers for the
    # centroid and the edge circle so that the weighted centroid's star shows inside them
    "max-value": ("maximum value", "s", "black"),
    "centroid": ("centroid", "o", "magenta"),
    "weighted-centroid": ("weighted centroid", "*", "white"),
    "hough-circle": ("Hough circle", "^", "yellow"),
    "edge-circle": ("edge circle fit", "D", "lime"),
}
OPEN_MARKERS = ("centroid", "edge-circle")
METHOD_LINE_COLOUR = {  # the same methods on a white background (curves, scatter)
    "max-value": "black", "centroid": "magenta", "weighted-centroid": "tab:red",
    "hough-circle": "goldenrod", "edge-circle": "tab:green",
}
TRACKER_STYLE = {  # tracker -> (label, colour, line style); Fig. 18 draws Kalman in black
    "kalman": ("Kalman", "black", "-"),
    "camshift-kalman": ("CamShift + Kalman", "tab:blue", "--"),
    "improved-meanshift": ("improved Mean-Shift", "tab:red", "-"),
    "meanshift": ("Mean-Shift", "tab:green", ":"),
}


def plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as pyplot

    return pyplot


def save(fig, path) -> Path:
    """Save ``fig`` as a PNG at ``path`` (parents made) and close it."""
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"path: figures are PNG files, got {str(path)!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt().close(fig)
    return path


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
    from ..harness import SequenceData, load_sequence

    if isinstance(seq, SequenceData):
        if len(seq.frames) != seq.n_frames:
            raise ValueError(f"sequence {seq.id!r}: its images were released; load it again")
        return seq
    path = getattr(seq, "path", seq)
    return load_sequence(Path(path))


def scene_of(data) -> str:
    return f"{data.scenario} seed {data.seed}"


def frame_window(data, frames) -> np.ndarray:
    """Frame indices of ``frames`` (range, slice or list) that exist in ``data``.

    Raises
    ------
    ValueError
        None of them exists.
    """
    n = data.n_frames
    if isinstance(frames, slice):
        idx = np.arange(n)[frames]
    else:
        idx = np.asarray(list(frames), dtype=int)
        idx = idx[(idx >= 0) & (idx < n)]
    if idx.size == 0:
        raise ValueError(f"frames: none of {frames!r} is in {data.id!r} ({n} frames)")
    return idx


def window_label(idx: np.ndarray) -> str:
    return f"frames {idx[0]}-{idx[-1]}" if len(idx) > 1 else f"frame {idx[0]}"


def true_range(data, i: int) -> float:
    return float(data.frames[i].truth.range_m)


def in_view(data) -> np.ndarray:
    """(N,) bool: the drone covers some pixel of the frame (its true centre is finite).

    Wider than ``data.present``: the simulator flags a frame absent also when the drone is
    in view but returns less than one expected signal photoelectron per frame (beyond
    ~770 m in ``elf4_long_range``); the long-range figures and claims are about those
    frames too."""
    cov = np.array([float(np.nansum(f.truth.coverage)) for f in data.frames])
    return (cov > 0) & np.isfinite(data.center_px).all(axis=1)


def frame_nearest_range(data, range_m: float, *, beyond: bool = False) -> int:
    """Index of the frame in view (:func:`in_view`) whose true range is nearest ``range_m``
    (with ``beyond``: the first such frame past it, else the farthest frame)."""
    r = np.array([f.truth.range_m for f in data.frames], dtype=float)
    ok = in_view(data) & np.isfinite(r)
    if not ok.any():
        ok = np.isfinite(r)
    idx = np.flatnonzero(ok)
    if beyond:
        past = idx[r[idx] > range_m]
        return int(past[0]) if past.size else int(idx[np.argmax(r[idx])])
    return int(idx[np.argmin(np.abs(r[idx] - range_m))])


# ------------------------------------------------------------------------- drawing

def show_intensity(ax, img, *, title: str, vmin=None, vmax=None, colorbar: bool = True,
                   label: str = "detections per frame", cmap: str = INTENSITY_CMAP,
                   fontsize: float = 9, cbar_format: str | None = None):
    """``imshow`` of an image in image coordinates, with a colour bar; returns the image."""
    a = np.asarray(img, dtype=float)
    im = ax.imshow(a, cmap=cmap, vmin=vmin, vmax=vmax, interpolation="nearest", origin="upper")
    h, w = a.shape
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_xlabel("x [px]", fontsize=fontsize - 1)
    ax.set_ylabel("y [px]", fontsize=fontsize - 1)
    ax.tick_params(labelsize=fontsize - 2)
    integer_ticks(ax, "xy", nbins=4 if fontsize <= 8 else "auto")  # small panels: few ticks
    ax.set_title(title, fontsize=fontsize)
    if colorbar:
        cb = ax.figure.colorbar(im, ax=ax, fraction=0.046, pad=0.03, format=cbar_format)
        cb.set_label(label, fontsize=fontsize - 1)
        cb.ax.tick_params(labelsize=fontsize - 2)
    return im


def robust_low(images, q: float = 1.0) -> float:
    """The ``q``-th percentile of the pixels of ``images``: a colour-scale floor that keeps a
    few dead pixels (0 counts) from flattening a bright background."""
    return float(np.nanpercentile(np.stack([np.asarray(i, float) for i in images]), q))


def zoom(ax, center, half: float, shape) -> None:
    """Limit ``ax`` to a square of half side ``half`` px around ``center`` inside the image."""
    h, w = shape
    cx = float(np.clip(center[0], half - 0.5, w - 0.5 - half)) if w > 2 * half else (w - 1) / 2
    cy = float(np.clip(center[1], half - 0.5, h - 0.5 - half)) if h > 2 * half else (h - 1) / 2
    ax.set_xlim(cx - half, cx + half)
    ax.set_ylim(cy + half, cy - half)


def integer_ticks(ax, which: str = "x", nbins="auto") -> None:
    """Whole-number ticks on the x axis (frames), or on ``which="xy"`` (pixels)."""
    from matplotlib.ticker import MaxNLocator

    for a in which:
        getattr(ax, f"{a}axis").set_major_locator(MaxNLocator(nbins=nbins, integer=True))


def draw_box(ax, corners, *, colour: str, ls: str = "-", lw: float = 1.4, label=None) -> None:
    from matplotlib.patches import Polygon

    c = np.asarray(corners, dtype=float)
    if c.shape == (4, 2) and np.isfinite(c).all():
        ax.add_patch(Polygon(c, closed=True, fill=False, ec=colour, ls=ls, lw=lw, label=label))


def draw_truth(ax, frame, *, box: bool = True, ms: float = 10) -> None:
    t = frame.truth  # drawn wherever the drone is in view, also when flagged absent (< 1 pe)
    if not np.isfinite(t.center_px).all():
        return
    if box:
        draw_box(ax, t.corners_px, colour=TRUTH_COLOUR, lw=1.0)
    import matplotlib.patheffects as pe

    ax.plot(*t.center_px, "+", color=TRUTH_COLOUR, ms=ms, mew=1.6, label="truth", zorder=10,
            path_effects=[pe.Stroke(linewidth=3.2, foreground="black"), pe.Normal()])


def method_marker(ax, method: str, xy, *, ms: float = 8) -> None:
    label, marker, colour = METHOD_STYLE[method]
    if xy is None or not np.isfinite(xy).all():
        return
    if method in OPEN_MARKERS:
        ax.plot(xy[0], xy[1], marker, ms=ms * 1.5, mfc="none", mec=colour, mew=2.0, ls="none",
                label=label, zorder=6)
    else:
        ax.plot(xy[0], xy[1], marker, ms=ms * (1.4 if marker == "*" else 1.0), mfc=colour,
                mec="black", mew=0.8, ls="none", label=label, zorder=7 if marker == "*" else 5)


# ------------------------------------------------------------------- centre methods

def centre_table(data, frames) -> dict[str, np.ndarray]:
    """Centres (len(frames), 2) [px] of the five methods (:data:`tracker.centers.METHODS`),
    NaN where a method finds nothing; every method uses the same target region per frame
    (:func:`tracker.region.target_region`), as in the tracker."""
    from tracker.centers import METHODS
    from tracker.region import target_region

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
    truth = np.where(data.present[idx, None], data.center_px[idx], np.nan)
    return {m: np.hypot(*(c - truth).T) for m, c in table.items()}


# ------------------------------------------------------------------------- trackers

def tracker_result(data, name: str, results=None) -> dict:
    """The result record of tracker ``name`` on ``data``: from ``results`` (a dict name ->
    record, or a list of records) when it holds one for this sequence, else run now
    (:func:`benchmarks.harness.track_sequence`)."""
    from .. import harness

    if results:
        recs = results.values() if isinstance(results, dict) else results
        for r in recs:
            if (r.get("tracker") == name and r.get("status") == "ok"
                    and r["sequence"].get("n_frames") == data.n_frames
                    and r["sequence"].get("id") in (data.id, None)):
                return r
    rec = harness.track_sequence(harness.resolve_trackers([name])[0], data)
    if rec["status"] != "ok":
        e = rec["error"]
        raise RuntimeError(f"tracker {name} crashed on {data.id} at frame {e['frame']}: "
                           f"{e['type']}: {e['message']}")
    return rec


def predictions(rec: dict) -> dict[str, np.ndarray]:
    from ..harness import prediction_arrays

    return prediction_arrays(rec)


def cle(pred_center, data, mask=None) -> np.ndarray:
    """(N,) CLE [px]; NaN where no prediction or outside ``mask`` (default: frames where
    the target is present)."""
    mask = data.present if mask is None else np.asarray(mask, bool)
    truth = np.where(mask[:, None], data.center_px, np.nan)
    return np.hypot(*(np.asarray(pred_center, float) - truth).T)


def corner_error(pred, true) -> float:
    """Mean distance [px] between the corners of two rectangles (4, 2), corners matched by
    the best of the 8 cyclic orders and windings (a rectangle's corner order is arbitrary);
    NaN when either is not finite."""
    p, t = np.asarray(pred, float), np.asarray(true, float)
    if p.shape != (4, 2) or t.shape != (4, 2) or not (np.isfinite(p).all() and np.isfinite(t).all()):
        return math.nan
    best = math.inf
    for q in (p, p[::-1]):
        for s in range(4):
            best = min(best, float(np.mean(np.hypot(*(np.roll(q, s, axis=0) - t).T))))
    return best


def rectangle_steps(intensity, *, tracker_params=None) -> dict | None:
    """The steps of the paper's first-frame detection and rectangle (Sec. 3.2, Figs. 15, 16, 19)
    with the improved Mean-Shift tracker's own settings: target region, weighted centroid,
    Canny edge points, extents along x/y about the centroid, PCA rotated box. None when the
    frame holds no significant target region."""
    import tracker
    from tracker.centers import weighted_centroid
    from tracker.edges import target_edges
    from tracker.rectangle import pca_rectangle
    from tracker.region import find_regions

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
