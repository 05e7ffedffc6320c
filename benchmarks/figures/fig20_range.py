"""Paper Fig. 20: the first-frame range image (the paper reads 51 m off it)."""
from __future__ import annotations

import numpy as np

from tracker.size import target_range

from ..analysis import as_data, rectangle_steps
from .common import RANGE_CMAP, draw_truth, integer_ticks, plt, save, scene_of, zoom
from .registry import figure


@figure("fig20_range", scenes="elf4_hover_100m",
        caption="Fig. 20: first-frame range image (target at about 51 m)")
def draw_fig20(data, path, *, frame=None, results=None):
    """(a) the whole range image (no return grey), (b) a zoom on the target with a tight
    colour scale; the title gives the range at the weighted-centroid pixel (what Eq. 28
    uses), the median over the target region and the truth."""
    data = as_data(data)
    i = data.init_frame if frame is None else int(frame)
    f = data.frames[i]
    r = np.asarray(f.range_m, dtype=float)
    ok = np.isfinite(r)
    steps = rectangle_steps(f.intensity)
    L = med = None
    if steps is not None:
        L = target_range(r, steps["center"], steps["region"].mask)
        vals = r[steps["region"].mask & ok]
        med = float(np.median(vals)) if vals.size else None
    p = plt()
    import matplotlib

    cmap = matplotlib.colormaps[RANGE_CMAP].with_extremes(bad="0.82")
    fig, axes = p.subplots(1, 2, figsize=(12, 5.0))
    lo, hi = ((float(np.nanmin(r)), float(np.nanmax(r))) if ok.any()
              else (f.truth.range_m - 1, f.truth.range_m + 1))
    centre = f.truth.center_px if np.isfinite(f.truth.center_px).all() else (
        steps["center"] if steps else (31.5, 31.5))
    near = ok & (np.hypot(*np.meshgrid(np.arange(r.shape[1]) - centre[0],
                                       np.arange(r.shape[0]) - centre[1])) <= 9)
    zlo, zhi = ((float(np.nanpercentile(r[near], 2)), float(np.nanpercentile(r[near], 98)))
                if near.sum() > 2 else (lo, hi))
    if zhi - zlo < 0.2:
        zlo, zhi = zlo - 0.1, zhi + 0.1
    for ax, (vmin, vmax), t in ((axes[0], (lo, hi), f"(a) range image, {scene_of(data)}, frame {i}\n"
                                 f"{int(ok.sum())} pixels with a return (grey: none)"),
                                (axes[1], (zlo, zhi), "(b) zoom on the target")):
        im = ax.imshow(np.ma.masked_invalid(r), cmap=cmap, vmin=vmin, vmax=vmax,
                       interpolation="nearest", origin="upper")
        h, w = r.shape
        ax.set(xlim=(-0.5, w - 0.5), ylim=(h - 0.5, -0.5), xlabel="x [px]", ylabel="y [px]")
        integer_ticks(ax, "xy")
        ax.set_title(t, fontsize=9)
        cb = fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03)
        cb.set_label("range [m]", fontsize=8)
        draw_truth(ax, f, box=False, ms=12)
        if steps is not None:
            ax.plot(*steps["center"], "*", ms=12, mfc="magenta", mec="black", mew=0.7,
                    label="weighted centroid")
    zoom(axes[1], centre, 8.0, r.shape)
    axes[1].legend(fontsize=8, loc="lower right")
    at_pixel = False
    if steps is not None:
        col, row = (int(round(float(v))) for v in steps["center"])
        at_pixel = 0 <= row < r.shape[0] and 0 <= col < r.shape[1] and bool(ok[row, col])
    txt = ("no range for the target" if L is None else
           f"L = {L:.2f} m at the centroid pixel" if at_pixel else
           f"L = {L:.2f} m (no return at the centroid pixel: region median)")
    if med is not None and at_pixel:
        txt += f", region median {med:.2f} m"
    fig.suptitle(f"Fig. 20 - first-frame range image: {txt}; truth {f.truth.range_m:.2f} m "
                 f"(paper: 51 m)", fontsize=11)
    fig.tight_layout()
    return save(fig, path)
