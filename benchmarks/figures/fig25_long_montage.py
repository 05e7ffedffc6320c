"""Paper Fig. 25: the improved Mean-Shift on the long-range flight, frames from the first
one beyond 1.2 km up to the loss (the paper loses the track at the fifth), and its centre
error against range over the whole flight."""
from __future__ import annotations

import numpy as np

from ..analysis import as_data, in_view, loss_frame, tracker_result
from ..harness import prediction_arrays
from ..metrics import LOSS_MIN_FRAMES, LOSS_THRESHOLD_PX, center_location_error
from .common import save, scene_of
from .fig17_montage import montage
from .fig22_24_long_range import LONG_SCENES
from .registry import figure

TRACKER = "improved-meanshift"
LOSS_RANGE_M = 1200.0


@figure("fig25_long_montage", scenes=LONG_SCENES, trackers=(TRACKER,),
        caption="Fig. 25: long-range tracking from 1.2 km up to the loss, and CLE against range")
def draw_fig25(data, path, *, panels: int = 8, start_range_m: float = LOSS_RANGE_M,
               zoom_half: float | None = 6.0, results=None):
    """``panels`` consecutive frames from the first beyond ``start_range_m`` (when the
    sequence does not get there: ending at its last frame), each zoomed to +-``zoom_half`` px
    around the truth (None: whole frames; beyond 1.2 km the drone is one pixel of 64, which a
    whole frame does not show), the loss frame marked, and the CLE against true range below,
    over every frame with the drone in view (also those the simulator flags absent for
    returning less than one photoelectron)."""
    data = as_data(data)
    rec = tracker_result(data, TRACKER, results)
    rng = np.array([f.truth.range_m for f in data.frames], dtype=float)
    past = np.flatnonzero(rng > start_range_m)
    n = min(panels, data.n_frames)
    if past.size:
        first = int(past[0])
        start = min(first, data.n_frames - n)
        why = f"from the first frame beyond {start_range_m / 1e3:g} km (frame {first})"
    else:
        start = data.n_frames - n
        why = (f"the sequence ends at {rng[-1]:.0f} m, before {start_range_m / 1e3:g} km: "
               f"its last {n} frames")
    idx = np.arange(start, start + n)
    view = in_view(data)
    lost_at = loss_frame(data, rec, view)
    err = center_location_error(prediction_arrays(rec)["center_px"], data.center_px, present=view)
    absent = view & ~data.present

    def extra(ax):
        ok = view
        if absent.any():
            ax.axvspan(rng[absent].min(), rng[absent].max(), color="0.9", lw=0,
                       label="flagged absent: < 1 expected signal pe/frame")
        ax.plot(rng[ok], np.clip(err[ok], 0, 30), ".", ms=3, color="tab:red",
                label=f"{TRACKER} CLE (clipped at 30 px)")
        miss = ok & ~np.isfinite(err)
        if miss.any():
            ax.plot(rng[miss], np.full(miss.sum(), 30.0), "|", color="k", ms=6,
                    label="no target reported")
        ax.axhline(LOSS_THRESHOLD_PX, color="0.3", ls=":", lw=1,
                   label=f"loss: CLE > {LOSS_THRESHOLD_PX:g} px for {LOSS_MIN_FRAMES} frames")
        ax.axvline(start_range_m, color="0.3", ls="--", lw=1, label=f"{start_range_m / 1e3:g} km")
        if lost_at is not None:
            ax.axvline(rng[lost_at], color="tab:red", ls="-", lw=1,
                       label=f"track lost: frame {lost_at}, R = {rng[lost_at]:.0f} m")
        ax.set(xlabel="true range [m]", ylabel="CLE [px]", ylim=(0, 31))
        ax.set_title(f"centre error against range over the whole flight ({data.n_frames} frames)",
                     fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))

    lost_txt = (f"track lost at frame {lost_at} (R = {rng[lost_at]:.0f} m)" if lost_at is not None
                else "track never lost")
    zoomed = f"; zoomed to +-{zoom_half:g} px around the truth" if zoom_half else ""
    fig = montage(data, rec, idx, path, cols=min(4, n), extra=extra, mask=view, zoom_half=zoom_half,
                  title=f"Fig. 25 - long-range tracking with the improved Mean-Shift, {scene_of(data)}: "
                        f"{why}; {lost_txt}\n(magenta dashed: fitted box, white +: true position{zoomed})")
    return save(fig, path)
