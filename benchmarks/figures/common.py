"""What the paper figures share in drawing: an intensity image drawn as the paper does,
boxes, truth and method markers, frame selection by index or range. What they draw is
computed in :mod:`benchmarks.analysis` (and the metrics in :mod:`benchmarks.metrics`).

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

from pathlib import Path

import numpy as np

from ..analysis import in_view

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


# ------------------------------------------------------------------ frame selection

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

