"""Paper Fig. 25: the improved Mean-Shift on the long-range flight, frames from the first
one beyond 1.2 km up to the loss (the paper loses the track at the fifth), and its centre
error against range over the whole flight."""
from __future__ import annotations

import numpy as np

from . import figure
from .common import as_data, cle, in_view, predictions, save, scene_of, tracker_result
from .fig17_montage import montage
from .fig22_24_long_range import LONG_SCENES

TRACKER = "improved-meanshift"
LOSS_RANGE_M = 1200.0


def loss_frame(data, rec, mask=None) -> int | None:
    """Track-loss frame of ``rec`` (:func:`benchmarks.metrics.track_loss_frame` over the
    frames of ``mask``, default the frames in view, :func:`~.common.in_view`), an index
    into the sequence; None if never lost."""
    from ..metrics import track_loss_frame

    mask = in_view(data) if mask is None else np.asarray(mask, bool)
    e = cle(predictions(rec)["center_px"], data, mask)
    p = np.flatnonzero(mask)
    if p.size == 0:
        return None
    k = track_loss_frame(e[p])
    return None if k is None else int(p[k])


@figure("fig25_long_montage", scenes=LONG_SCENES, trackers=(TRACKER,),
        caption="Fig. 25: long-range tracking from 1.2 km up to the loss, and CLE against range")
def draw_fig25(data, path, *, panels: int = 8, start_range_m: float = LOSS_RANGE_M, results=None):
    """``panels`` consecutive frames from the first beyond ``start_range_m`` (when the
    sequence does not get there: ending at its last frame), the loss frame marked, and the
    CLE against true range below, over every frame with the drone in view (also those the
    simulator flags absent for returning less than one photoelectron)."""
    from ..metrics import LOSS_MIN_FRAMES, LOSS_THRESHOLD_PX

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
    err = cle(predictions(rec)["center_px"], data, view)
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
    fig = montage(data, rec, idx, path, cols=min(4, n), extra=extra, mask=view,
                  title=f"Fig. 25 - long-range tracking with the improved Mean-Shift, {scene_of(data)}: "
                        f"{why}; {lost_txt}\n(magenta dashed: fitted box, white +: true position)")
    return save(fig, path)
