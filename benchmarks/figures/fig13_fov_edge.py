"""Paper Fig. 13: frames 40-60, the drone drifting to the edge of the field of view, with
the five centre methods on each frame and their errors against frame."""
from __future__ import annotations

import math

import numpy as np

from ..analysis import as_data, centre_errors, centre_table
from .common import (METHOD_LINE_COLOUR, METHOD_STYLE, OPEN_MARKERS, draw_truth, frame_window,
                     integer_ticks, method_marker, plt, save, scene_of, show_intensity, true_range,
                     zoom)
from .registry import figure

CLE_AXIS_PX = 10.0


@figure("fig13_fov_edge", scenes="elf4_fov_edge",
        caption="Fig. 13: frames 40-60 at the edge of the field of view, five centre methods")
def draw_fig13(data, path, *, frames=range(40, 61), cols: int = 7, zoom_half: float = 10.0,
               results=None):
    """A montage of ``frames`` (one colour scale, truth ``+`` and the five methods' centres;
    each panel a +-``zoom_half`` px window around the truth, kept inside the image), and
    below it each method's centre error against frame (no fit: a tick at the top)."""
    data = as_data(data)
    idx = frame_window(data, frames)
    tab = centre_table(data, idx)
    err = centre_errors(data, idx, tab)
    cols = min(cols, len(idx))
    rows = math.ceil(len(idx) / cols)
    p = plt()
    fig = p.figure(figsize=(2.05 * cols + 1.2, 2.05 * rows + 3.6))
    gs = fig.add_gridspec(rows + 1, cols + 1, height_ratios=[1] * rows + [1.5],
                          width_ratios=[1] * cols + [0.07], hspace=0.45, wspace=0.12)
    vmax = max(float(max(np.nanmax(data.frames[i].intensity) for i in idx)), 1.0)
    im = None
    for k, i in enumerate(idx):
        r, c = divmod(k, cols)
        ax = fig.add_subplot(gs[r, c])
        f = data.frames[i]
        im = show_intensity(ax, f.intensity, vmin=0, vmax=vmax, colorbar=False, fontsize=8,
                            title=f"frame {i}" + ("" if f.truth.visible else " (out of view)"))
        draw_truth(ax, f, box=False, ms=10)
        for m in METHOD_STYLE:
            method_marker(ax, m, tab[m][k], ms=6)
        if np.isfinite(f.truth.center_px).all():
            zoom(ax, f.truth.center_px, zoom_half, f.intensity.shape)
        if c:  # every panel has its own window: keep its ticks, label the axes once
            ax.set_ylabel("")
        if r < rows - 1 and k + cols < len(idx):
            ax.set_xlabel("")
    cax = fig.add_subplot(gs[:rows, cols])
    cb = fig.colorbar(im, cax=cax)
    cb.set_label("detections per frame", fontsize=8)
    handles = [p.Line2D([], [], marker="+", ls="none", color="black", ms=9, mew=1.6, label="truth")]
    for m, (label, marker, colour) in METHOD_STYLE.items():
        open_ = m in OPEN_MARKERS
        handles.append(p.Line2D([], [], marker=marker, ls="none", ms=8, label=label,
                                mfc="none" if open_ else colour, mec=colour if open_ else "black",
                                mew=2.0 if open_ else 0.8))
    labels = [h.get_label() for h in handles]
    ax = fig.add_subplot(gs[rows, :cols])
    top = CLE_AXIS_PX
    for j, (m, (label, marker, colour)) in enumerate(METHOD_STYLE.items()):
        e = err[m]
        mc = METHOD_LINE_COLOUR[m]
        ok = np.isfinite(e)
        frac = float(np.mean(ok & (e < 2.0)))
        ax.plot(idx, np.clip(e, 0, top), "-", marker=marker, color=mc, mec=mc,
                ms=5, lw=1, label=f"{label}: < 2 px in {frac:.0%} of frames")
        miss = ~ok & data.present[idx]
        if miss.any():
            ax.plot(idx[miss], np.full(miss.sum(), top * (0.96 - 0.04 * j)), "|", color=mc, ms=9,
                    mew=2)
    ax.axhline(2.0, color="k", ls=":", lw=1, label="2 px")
    ax.set(xlabel="frame", ylabel="centre error [px]", ylim=(0, top * 1.02),
           xlim=(idx[0] - 0.5, idx[-1] + 0.5))
    ax.set_title(f"centre error against frame (clipped at {top:g} px; ticks at the top: the "
                 f"method found no centre)", fontsize=9)
    ax.grid(alpha=0.3)
    integer_ticks(ax)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.005, 1.0))
    fig.legend(handles, labels, loc="upper center", ncol=6, fontsize=8,
               bbox_to_anchor=(0.5, 0.965))
    fig.suptitle(f"Fig. 13 - Gm-APD intensity images near the edge of the field of view, "
                 f"frames {idx[0]}-{idx[-1]} ({scene_of(data)}, R = {true_range(data, idx[0]):.0f} m)",
                 fontsize=11, y=0.995)
    return save(fig, path)
