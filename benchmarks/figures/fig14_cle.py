"""Paper Fig. 14: centre location error per frame of the weighted centroid, the maximum
value and the centroid, over the 100 frames of level flight of Fig. 12."""
from __future__ import annotations

import numpy as np

from ..analysis import as_data, centre_errors
from .common import (METHOD_LINE_COLOUR, METHOD_STYLE, frame_window, integer_ticks, plt, save,
                     scene_of, true_range, window_label)
from .registry import figure

METHODS = ("weighted-centroid", "max-value", "centroid")
PAPER_LIMIT_PX = 3.0  # "one-fifth of the target size ... about 3 pixels" (Sec. 4.1)


@figure("fig14_cle", scenes="elf4_hover_100m",
        caption="Fig. 14: centre error per frame, weighted centroid vs maximum value vs centroid")
def draw_fig14(data, path, *, frames=range(0, 100), results=None):
    """CLE against frame for the three grey-level methods, the paper's 2 px and 3 px lines;
    the legend gives each method's mean CLE and the fraction of frames under 2 px."""
    data = as_data(data)
    idx = frame_window(data, frames)
    err = centre_errors(data, idx)
    p = plt()
    fig, ax = p.subplots(figsize=(9, 4.2))
    top = 2.5
    for m in METHODS:
        e = err[m]
        ok = np.isfinite(e)
        top = max(top, float(np.nanmax(e)) if ok.any() else 0.0)
        ax.plot(idx, e, "-", marker=METHOD_STYLE[m][1], ms=3.5, lw=1.1, color=METHOD_LINE_COLOUR[m],
                label=f"{METHOD_STYLE[m][0]}: mean {np.nanmean(e) if ok.any() else np.nan:.2f} px, "
                      f"< 2 px in {np.mean(ok & (e < 2)):.0%} of frames")
    ax.axhline(2.0, color="0.3", ls="--", lw=1, label="2 px (paper: most frames below)")
    ax.axhline(PAPER_LIMIT_PX, color="0.3", ls=":", lw=1, label="3 px (paper's limit, 1/5 target size)")
    ax.set(xlabel="frame", ylabel="centre location error [px]", ylim=(0, min(top * 1.1, 12.0)),
           xlim=(idx[0] - 0.5, idx[-1] + 0.5))
    ax.set_title(f"Fig. 14 - centre location error per frame, {window_label(idx)} of "
                 f"{scene_of(data)} (R = {true_range(data, idx[0]):.0f}-{true_range(data, idx[-1]):.0f} m)",
                 fontsize=10)
    ax.grid(alpha=0.3)
    integer_ticks(ax)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return save(fig, path)
