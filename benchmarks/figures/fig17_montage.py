"""Paper Fig. 17: improved Mean-Shift tracking over the whole flight, a montage of evenly
spaced frames with the fitted rotated box and size and the true box."""
from __future__ import annotations

import math

import numpy as np

from ..analysis import as_data, tracker_result
from ..harness import prediction_arrays
from ..metrics import center_location_error
from .common import (TRACK_COLOUR, draw_box, draw_truth, plt, robust_low, save, scene_of,
                     show_intensity, true_range, zoom)
from .registry import figure

TRACKER = "improved-meanshift"


def montage(data, rec, idx, path, *, title: str, cols: int = 4, zoom_half=None,
            extra=None, mask=None) -> object:
    """Frames ``idx`` of ``data`` with tracker ``rec`` (magenta dashed) and truth (white),
    one colour scale; each title: frame, range, CLE (over the frames of ``mask``, default
    those with the target present) and size. Returns the figure (unsaved); ``extra`` adds
    a wide bottom panel drawn by ``extra(ax)``."""
    pred = prediction_arrays(rec) if rec is not None else None
    shown = data.present if mask is None else mask
    err = (center_location_error(pred["center_px"], data.center_px, present=shown)
           if pred is not None else None)
    cols = min(cols, len(idx))
    rows = math.ceil(len(idx) / cols)
    p = plt()
    fig = p.figure(figsize=(3.1 * cols + 1.0, 3.1 * rows + (2.8 if extra else 0) + 0.6))
    hr = [1] * rows + ([0.85] if extra else [])
    gs = fig.add_gridspec(rows + (1 if extra else 0), cols + 1, height_ratios=hr,
                          width_ratios=[1] * cols + [0.06], hspace=0.42, wspace=0.25)
    vmax = max(float(max(np.nanmax(data.frames[i].intensity) for i in idx)), 1.0)
    vmin = robust_low([data.frames[i].intensity for i in idx])
    im = None
    for k, i in enumerate(idx):
        r, c = divmod(k, cols)
        ax = fig.add_subplot(gs[r, c])
        f = data.frames[i]
        line = f"frame {i}, R = {true_range(data, i):.0f} m"
        if not data.present[i] and np.isfinite(f.truth.center_px).all():
            line += " (< 1 pe: absent)"
        if pred is not None:
            if pred["lost"][i] or not np.isfinite(pred["center_px"][i]).all():
                line += "\nno target reported"
            else:
                e = err[i]
                line += f"\nCLE {e:.1f} px" if np.isfinite(e) else "\n(target absent)"
                s = pred["size_m"][i]
                if np.isfinite(s).all():
                    line += f", {1e3 * s[0]:.0f} x {1e3 * s[1]:.0f} mm"
        im = show_intensity(ax, f.intensity, title=line, vmin=vmin, vmax=vmax, colorbar=False,
                            fontsize=8)
        draw_truth(ax, f, ms=9)
        if pred is not None and not pred["lost"][i]:
            draw_box(ax, pred["corners_px"][i], colour=TRACK_COLOUR, ls="--", lw=1.6)
            if np.isfinite(pred["center_px"][i]).all():
                ax.plot(*pred["center_px"][i], "x", color=TRACK_COLOUR, ms=7, mew=1.5)
        if zoom_half and np.isfinite(f.truth.center_px).all():
            zoom(ax, f.truth.center_px, zoom_half, f.intensity.shape)
    cb = fig.colorbar(im, cax=fig.add_subplot(gs[:rows, cols]))
    cb.set_label("detections per frame (floor: 1st percentile)", fontsize=8)
    if extra:
        extra(fig.add_subplot(gs[rows, :cols]))
    fig.suptitle(title, fontsize=11)
    return fig


@figure("fig17_tracking_montage", scenes="elf4_hover_100m", trackers=(TRACKER,),
        caption="Fig. 17: improved Mean-Shift tracking over the flight (fitted box magenta, truth white)")
def draw_fig17(data, path, *, panels: int = 8, zoom_half: float | None = 16.0, results=None):
    """``panels`` evenly spaced frames of the sequence with the improved Mean-Shift box, each
    zoomed to +-``zoom_half`` px around the truth (None: whole frames)."""
    data = as_data(data)
    rec = tracker_result(data, TRACKER, results)
    idx = np.unique(np.linspace(0, data.n_frames - 1, min(panels, data.n_frames)).round().astype(int))
    fig = montage(data, rec, idx, path, zoom_half=zoom_half,
                  title=f"Fig. 17 - multi-frame tracking with the improved Mean-Shift, {scene_of(data)} "
                        f"({data.n_frames} frames; magenta dashed: fitted box, white: true box)")
    return save(fig, path)
