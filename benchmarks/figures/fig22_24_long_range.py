"""Paper Figs. 22-24: long-range images at about 789 m, 949 m and beyond 1.2 km, taken from
the long-range sequence's frame nearest that range (first frame past it for Fig. 24).

Each figure shows what the detector recorded (intensity, range image) next to what the
simulator knows (the expected signal photoelectrons per pulse), so that a target the raw
image cannot show is still located; the title gives the return budget of the brightest
target pixel (:func:`benchmarks.figures.common.return_budget`)."""
from __future__ import annotations

import numpy as np

from ..analysis import as_data, return_budget, tracker_result
from ..harness import prediction_arrays
from .common import (RANGE_CMAP, TRACK_COLOUR, draw_box, draw_truth, frame_nearest_range,
                     integer_ticks, plt, robust_low, save, scene_of, show_intensity, true_range,
                     zoom)
from .registry import figure

LONG_SCENES = ("elf4_long_range", "elf4_recede_100m_1500m")
TRACKER = "improved-meanshift"
ZOOM_HALF_PX = 5.0


def draw_long_range(data, path, *, range_m: float, number: int, beyond: bool = False,
                    results=None):
    """Four panels of the frame nearest ``range_m`` (``beyond``: the first past it):
    (a) intensity with the truth and the improved Mean-Shift's box (its result from
    ``results``, else run now), (b) a zoom on the target, (c) the expected signal [pe/pulse] there (truth),
    (d) the range image."""
    import matplotlib

    data = as_data(data)
    i = frame_nearest_range(data, range_m, beyond=beyond)
    f = data.frames[i]
    bud = return_budget(f, f.pulses)
    rec = tracker_result(data, TRACKER, results)
    p = plt()
    fig, axes = p.subplots(1, 4, figsize=(20, 5.0))
    img = f.intensity
    where = f"{scene_of(data)}, frame {i}, R = {true_range(data, i):.0f} m"
    lo = robust_low([img])
    lab = "detections per frame (floor: 1st percentile)"
    show_intensity(axes[0], img, title=f"(a) intensity image, {where}", vmin=lo, label=lab)
    show_intensity(axes[1], img, title="(b) intensity, zoom on the true position", vmin=lo, label=lab)
    s = np.asarray(f.signal_photons, dtype=float)
    show_intensity(axes[2], s, title="(c) expected signal at the target [pe/pulse] (simulator truth)",
                   label="signal photoelectrons per pulse", cmap="magma", vmin=0,
                   vmax=max(float(np.nanmax(s)), 1e-12), cbar_format="%.1e")
    _range_panel(axes[3], f, bud)
    for ax in axes:
        draw_truth(ax, f, box=False, ms=12)
    pr = prediction_arrays(rec)
    if True:
        if not pr["lost"][i] and np.isfinite(pr["center_px"][i]).all():
            for ax in (axes[0], axes[3]):
                draw_box(ax, pr["corners_px"][i], colour=TRACK_COLOUR, ls="--", lw=1.6)
                ax.plot(*pr["center_px"][i], "x", color=TRACK_COLOUR, ms=8, mew=1.5,
                        label="improved Mean-Shift")
            axes[0].legend(fontsize=7, loc="lower right")
        else:
            axes[0].text(0.02, 0.02, "improved Mean-Shift: no target reported", color="white",
                         fontsize=8, transform=axes[0].transAxes,
                         bbox={"facecolor": "black", "alpha": 0.6, "lw": 0})
    if np.isfinite(f.truth.center_px).all():
        for ax in (axes[1], axes[2]):
            zoom(ax, f.truth.center_px, ZOOM_HALF_PX, img.shape)
    cover = float(np.nansum(f.truth.coverage))
    r_i = true_range(data, i)
    short = (r_i <= range_m) if beyond else abs(r_i - range_m) > 25.0
    note = (f" (the sequence does not get to {range_m:.0f} m: its nearest frame)" if short else "")
    fig.suptitle(
        f"Fig. {number} - long-range image at about {range_m:.0f} m{' and beyond' if beyond else ''}: "
        f"{where}{note}\ntarget area {cover:.2f} px; brightest target pixel: {bud['signal_pe']:.1e} signal "
        f"pe/pulse vs {bud['background_pe']:.2f} background events/gate -> expected excess "
        f"{bud['excess']:.2g} detections in {bud['pulses']} pulses against noise "
        f"{bud['noise']:.2g} (SNR {bud['snr']:.2g})", fontsize=11)
    fig.tight_layout()
    return save(fig, path)


def _range_panel(ax, f, bud: dict) -> None:
    """Panel (d): the range image of frame ``f``. Each pixel with a return is drawn as a
    marker as well (at long range there are a few, one pixel each, invisible at 64 px), with
    a colour bar of their ranges; whether one is on the target (its covered pixels) is
    written on the panel. With no return at all the panel says why and has no colour bar."""
    import matplotlib

    cmap = matplotlib.colormaps[RANGE_CMAP].with_extremes(bad="0.82")
    rng = np.asarray(f.range_m, dtype=float)
    h, w = rng.shape
    ys, xs = np.nonzero(np.isfinite(rng))
    n_ret = len(xs)
    on_target = np.asarray(f.truth.coverage, float) > 0
    n_hit = int((np.isfinite(rng) & on_target).sum())
    if n_ret:
        vals = rng[ys, xs]
        lo, hi = float(vals.min()), float(vals.max())
        norm = matplotlib.colors.Normalize(vmin=min(lo, f.gate_start_m), vmax=max(hi, lo + 1.0))
        im = ax.imshow(np.ma.masked_invalid(rng), cmap=cmap, norm=norm, interpolation="nearest", origin="upper")
        if n_ret <= 50:
            ax.scatter(xs, ys, c=vals, cmap=cmap, norm=norm, s=60, marker="s", edgecolors="black", linewidths=0.8,
                       zorder=3, clip_on=False)
        cb = ax.figure.colorbar(im, ax=ax, fraction=0.046, pad=0.03)
        cb.set_label("range [m]", fontsize=8)
        cb.ax.tick_params(labelsize=7)
        if n_hit:
            hit = float(np.nanmedian(np.where(on_target, rng, np.nan)))
            note = f"{n_hit} on the target (median {hit:.1f} m), {n_ret - n_hit} elsewhere"
        else:
            note = (f"none on the target: {'it is a false alarm' if n_ret == 1 else 'they are false alarms'} "
                    f"of the matched filter")
    else:
        ax.imshow(np.full((h, w), np.nan), cmap=cmap, interpolation="nearest", origin="upper")
        note = (f"no pixel has a significant return:\nthe brightest target pixel expects {bud['signal_pe']:.1e} "
                f"signal pe/pulse,\n{bud['excess']:.2g} detections in {bud['pulses']} pulses against a "
                f"noise of {bud['noise']:.2g}")
    ax.text(0.5, 0.03, note, transform=ax.transAxes, ha="center", va="bottom", fontsize=8,
            bbox={"facecolor": "white", "alpha": 0.85, "lw": 0})
    ax.set(xlim=(-0.5, w - 0.5), ylim=(h - 0.5, -0.5))
    ax.set_xlabel("x [px]", fontsize=8)
    ax.set_ylabel("y [px]", fontsize=8)
    ax.tick_params(labelsize=7)
    integer_ticks(ax, "xy")
    ax.set_title(f"(d) range image: {n_ret} pixel{'' if n_ret == 1 else 's'} with a return (grey: none)", fontsize=9)


@figure("fig22_789m", scenes=LONG_SCENES, trackers=(TRACKER,),
        caption="Fig. 22: long-range image at about 789 m")
def draw_fig22(data, path, *, range_m: float = 789.0, results=None):
    return draw_long_range(data, path, range_m=range_m, number=22, results=results)


@figure("fig23_949m", scenes=LONG_SCENES, trackers=(TRACKER,),
        caption="Fig. 23: long-range image at about 949 m")
def draw_fig23(data, path, *, range_m: float = 949.0, results=None):
    return draw_long_range(data, path, range_m=range_m, number=23, results=results)


@figure("fig24_beyond_1200m", scenes=LONG_SCENES, trackers=(TRACKER,),
        caption="Fig. 24: long-range image beyond 1.2 km")
def draw_fig24(data, path, *, range_m: float = 1200.0, results=None):
    return draw_long_range(data, path, range_m=range_m, number=24, beyond=True, results=results)
