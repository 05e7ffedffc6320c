"""Paper Figs. 4 and 12: the five centre-fitting methods (maximum value, centroid, weighted
centroid, Hough circle, edge circle fit; :mod:`tracker.centers`) on one frame, and over
100 frames of level flight against the truth (the paper's manual marks; here the
simulator's projected target centre)."""
from __future__ import annotations

import numpy as np

from ..analysis import as_data, centre_table
from .common import (METHOD_LINE_COLOUR, METHOD_STYLE, draw_truth, frame_window, integer_ticks,
                     method_marker, plt, save, scene_of, show_intensity, true_range, window_label,
                     zoom)
from .registry import figure

ERR_AXIS_PX = 6.0  # Fig. 12 axes: +- this many px around the truth


@figure("fig04_centers_frame", scenes="elf4_hover_100m",
        caption="Fig. 4: the five centre-fitting methods on one frame of level flight")
def draw_fig04(data, path, *, frame: int = 0, results=None):
    """Two panels: the whole frame and a zoom on the target, each method's centre and the
    truth marked; the legend gives each method's error [px]."""
    data = as_data(data)
    i = int(frame_window(data, [frame])[0])
    f = data.frames[i]
    tab = centre_table(data, [i])
    p = plt()
    fig, axes = p.subplots(1, 2, figsize=(12.5, 4.9), gridspec_kw={"wspace": 0.45})
    vmax = float(np.nanmax(f.intensity))
    where = f"{scene_of(data)}, frame {i}, R = {true_range(data, i):.1f} m"
    show_intensity(axes[0], f.intensity, title=f"(a) intensity image, {where}", vmin=0, vmax=vmax)
    show_intensity(axes[1], f.intensity, title="(b) zoom on the target", vmin=0, vmax=vmax)
    for ax in axes:
        draw_truth(ax, f, box=False, ms=14)
        for m in METHOD_STYLE:
            method_marker(ax, m, tab[m][0], ms=7 if ax is axes[0] else 11)
    centre = f.truth.center_px if np.isfinite(f.truth.center_px).all() else tab["weighted-centroid"][0]
    if np.isfinite(centre).all():
        zoom(axes[1], centre, 7.0, f.intensity.shape)
    handles, labels = [], []
    for h, lab in zip(*axes[1].get_legend_handles_labels()):
        if lab == "truth":
            labels.append(f"truth ({f.truth.center_px[0]:.2f}, {f.truth.center_px[1]:.2f})")
        else:
            m = next(k for k, v in METHOD_STYLE.items() if v[0] == lab)
            err = float(np.hypot(*(tab[m][0] - f.truth.center_px)))
            labels.append(f"{lab}: {err:.2f} px")
        handles.append(h)
    missing = [METHOD_STYLE[m][0] for m in METHOD_STYLE if not np.isfinite(tab[m][0]).all()]
    if missing:
        labels.append("no fit: " + ", ".join(missing))
        handles.append(p.Line2D([], [], ls="none"))
    axes[1].legend(handles, labels, fontsize=8, loc="upper left", bbox_to_anchor=(1.32, 1.0),
                   title="centre error", title_fontsize=8)
    fig.suptitle("Fig. 4 - centre-fitting methods on one Gm-APD intensity frame", fontsize=11)
    return save(fig, path)


@figure("fig12_centers_100frames", scenes="elf4_hover_100m",
        caption="Fig. 12: centres of the five methods over 100 frames of level flight against truth")
def draw_fig12(data, path, *, frames=range(0, 100), results=None):
    """(a) the fitted centres relative to the truth (2 px circle), (b) x and (c) y against
    frame for each method and the truth. Points beyond +-6 px are drawn on the border."""
    data = as_data(data)
    idx = frame_window(data, frames)
    tab = centre_table(data, idx)
    truth = np.where(data.present[idx, None], data.center_px[idx], np.nan)
    p = plt()
    fig = p.figure(figsize=(13, 5.4))
    gs = fig.add_gridspec(2, 2, width_ratios=[1, 1.6])
    ax0 = fig.add_subplot(gs[:, 0])
    axx = fig.add_subplot(gs[0, 1])
    axy = fig.add_subplot(gs[1, 1], sharex=axx)
    lim = ERR_AXIS_PX
    for m, (label, marker, _) in METHOD_STYLE.items():
        colour = METHOD_LINE_COLOUR[m]
        d = tab[m] - truth
        ok = np.isfinite(d).all(axis=1)
        out = ok & (np.abs(d) > lim).any(axis=1)
        dd = np.clip(d[ok], -lim, lim)
        mean_cle = np.nanmean(np.hypot(*d[ok].T)) if ok.any() else np.nan
        ax0.plot(dd[:, 0], dd[:, 1], marker, ms=5, mfc=colour, mec="black", mew=0.4, ls="none",
                 alpha=0.75, label=f"{label}: mean {mean_cle:.2f} px, {int(ok.sum())} fits"
                                  + (f", {int(out.sum())} off axis" if out.any() else ""))
        axx.plot(idx, tab[m][:, 0], "-", marker=marker, ms=3.5, lw=0.9, color=colour, mec=colour,
                 label=label)
        axy.plot(idx, tab[m][:, 1], "-", marker=marker, ms=3.5, lw=0.9, color=colour, mec=colour)
    axx.plot(idx, truth[:, 0], "k--", lw=1.3, label="truth", zorder=10)
    axy.plot(idx, truth[:, 1], "k--", lw=1.3, zorder=10)
    t = np.linspace(0, 2 * np.pi, 200)
    ax0.plot(2 * np.cos(t), 2 * np.sin(t), "k--", lw=1, label="2 px (paper's bound)")
    ax0.axhline(0, color="0.6", lw=0.6)
    ax0.axvline(0, color="0.6", lw=0.6)
    ax0.set(xlim=(-lim, lim), ylim=(lim, -lim), aspect="equal", xlabel="x - x_true [px]",
            ylabel="y - y_true [px] (down)")
    ax0.set_title(f"(a) fitted centre relative to truth, {window_label(idx)}", fontsize=9)
    ax0.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=1)
    ax0.grid(alpha=0.3)
    for ax, k, lab in ((axx, 0, "x [px]"), (axy, 1, "y [px]")):
        tr = truth[:, k]
        if np.isfinite(tr).any():
            ax.set_ylim(np.nanmin(tr) - lim, np.nanmax(tr) + lim)
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    axx.set_title(f"(b) x and (c) y of the centre against frame ({scene_of(data)}); "
                  f"values beyond +-{lim:g} px of the truth are off the axes", fontsize=9)
    axy.set_xlabel("frame")
    integer_ticks(axy)
    axx.legend(fontsize=7, ncol=3, loc="upper left")
    fig.suptitle(f"Fig. 12 - centre-fitting methods over {len(idx)} frames of level flight "
                 f"({scene_of(data)}, R = {true_range(data, idx[0]):.0f}-"
                 f"{true_range(data, idx[-1]):.0f} m)", fontsize=11)
    fig.tight_layout()
    return save(fig, path)
