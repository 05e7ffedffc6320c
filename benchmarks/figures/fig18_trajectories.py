"""Paper Fig. 18: the tracking centres of the Kalman filter, CamShift + Kalman and the
improved Mean-Shift against the truth over 200 frames (x, y against frame, and CLE)."""
from __future__ import annotations

import numpy as np

from ..analysis import as_data, tracker_result
from ..harness import prediction_arrays
from ..metrics import center_location_error
from .common import (TRACKER_STYLE, frame_window, integer_ticks, plt, save, scene_of, true_range,
                     window_label)
from .registry import figure

TRACKERS = ("kalman", "camshift-kalman", "improved-meanshift")


@figure("fig18_trajectories", scenes="elf4_hover_100m", trackers=TRACKERS,
        caption="Fig. 18: tracking centres of Kalman, CamShift + Kalman and improved Mean-Shift vs truth")
def draw_fig18(data, path, *, frames=range(0, 200), trackers=TRACKERS, results=None):
    """Three stacked panels over ``frames``: x, y of each tracker's centre and of the truth,
    and each tracker's CLE (mean in the legend). The trackers ran over the whole sequence
    from its first frame (the harness protocol)."""
    data = as_data(data)
    idx = frame_window(data, frames)
    p = plt()
    fig, (ax_x, ax_y, ax_e) = p.subplots(3, 1, figsize=(10, 8.6), sharex=True,
                                         gridspec_kw={"height_ratios": [1, 1, 0.8]})
    truth = np.where(data.present[:, None], data.center_px, np.nan)
    ax_x.plot(idx, truth[idx, 0], color="0.6", lw=3.2, label="truth", zorder=0)
    ax_y.plot(idx, truth[idx, 1], color="0.6", lw=3.2, zorder=0)
    top = 2.5
    for name in trackers:
        label, colour, ls = TRACKER_STYLE.get(name, (name, None, "-"))
        rec = tracker_result(data, name, results)
        c = prediction_arrays(rec)["center_px"]
        e = center_location_error(c, data.center_px, present=data.present)[idx]
        ok = np.isfinite(e)
        ax_x.plot(idx, c[idx, 0], ls, color=colour, lw=1.3, label=label)
        ax_y.plot(idx, c[idx, 1], ls, color=colour, lw=1.3)
        ax_e.plot(idx, e, ls, color=colour, lw=1.2,
                  label=f"{label}: mean {np.nanmean(e) if ok.any() else np.nan:.2f} px, "
                        f"{np.mean(ok & (e <= 2)):.0%} <= 2 px")
        if ok.any():
            top = max(top, float(np.nanmax(e)))
    ax_e.axhline(2.0, color="0.3", ls=":", lw=1)
    ax_x.set_ylabel("x [px]")
    ax_y.set_ylabel("y [px]")
    ax_e.set(ylabel="CLE [px]", xlabel="frame", ylim=(0, min(top * 1.1, 15)))
    for ax in (ax_x, ax_y, ax_e):
        ax.grid(alpha=0.3)
    ax_x.legend(fontsize=8, ncol=4, loc="upper left")
    ax_e.legend(fontsize=8, loc="upper left")
    ax_x.set_xlim(idx[0] - 0.5, idx[-1] + 0.5)
    integer_ticks(ax_e)
    ax_x.set_title(f"Fig. 18 - tracking centres against truth, {window_label(idx)} of {scene_of(data)} "
                   f"(R = {true_range(data, idx[0]):.0f}-{true_range(data, idx[-1]):.0f} m)", fontsize=10)
    fig.tight_layout()
    return save(fig, path)
