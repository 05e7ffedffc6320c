"""Paper Figs. 15 and 16: the rectangle steps of the improved Mean-Shift (Sec. 3.2) on a
frame where the drone turns (left, right): intensity, target region, Canny edge points,
weighted centroid, box size (extents about the centroid), PCA-rotated box."""
from __future__ import annotations

import math

import numpy as np

from ..analysis import as_data, rectangle_steps
from .common import (TRACK_COLOUR, TRUTH_COLOUR, draw_box, draw_truth, frame_window, plt, save,
                     scene_of, show_intensity, true_range, zoom)
from .registry import figure

ZOOM_HALF_PX = 9.0


def box_angle_deg(corners) -> float:
    """Angle [deg] of a rectangle's long side from +x towards +y, folded to (-90, 90]."""
    c = np.asarray(corners, float)
    if not np.isfinite(c).all():
        return math.nan
    a, b = c[1] - c[0], c[2] - c[1]
    d = a if np.hypot(*a) >= np.hypot(*b) else b
    th = math.degrees(math.atan2(d[1], d[0]))
    return th - 180.0 if th > 90 else th + 180.0 if th <= -90 else th


def most_oblique_frame(data, frames=None) -> int:
    """The present frame (of ``frames``) whose true box's long side is rotated most from the
    image's x axis (the bank of a turning drone seen from the side)."""
    idx = np.arange(data.n_frames) if frames is None else frame_window(data, frames)
    best, best_i = -1.0, int(idx[0])
    for i in idx:
        if not data.present[i]:
            continue
        a = abs(box_angle_deg(data.corners_px[i]))
        if not math.isnan(a) and a > best:
            best, best_i = a, int(i)
    return best_i


def rectangle_panels(fig, axes, f, steps, *, where: str, panel_titles=None) -> None:
    """Fill six axes with the rectangle steps of frame ``f`` (shared by Figs. 15, 16, 19)."""
    img = f.intensity
    vmax = float(np.nanmax(img))
    titles = panel_titles or ["(a) intensity image", "(b) target region (threshold + component)",
                              "(c) Canny edge points", "(d) centre: weighted centroid",
                              "(e) box size: extents about the centre", "(f) direction: PCA-rotated box"]
    show_intensity(axes[0], img, title=f"{titles[0]}\n{where}", vmin=0, vmax=vmax)
    if steps is None:
        for ax, t in zip(axes[1:], titles[1:]):
            show_intensity(ax, np.zeros_like(img), title=f"{t}\n(no significant target region)",
                           vmin=0, vmax=1, colorbar=False)
        return
    reg, c, pts, up, box = (steps[k] for k in ("region", "center", "edges", "upright", "box"))
    centre = c
    from matplotlib.patches import Rectangle


    show_intensity(axes[1], reg.mask.astype(float), title=f"{titles[1]}\n{reg.n_pixels} px above "
                   f"b + 3 sigma = {reg.background.threshold(3.0):.1f}", vmin=0, vmax=1,
                   cmap="gray", label="in region")
    show_intensity(axes[2], img, title=f"{titles[2]}\n{len(pts)} points (subpixel)", vmin=0, vmax=vmax)
    if len(pts):
        axes[2].plot(pts[:, 0], pts[:, 1], "o", ms=3.5, mfc="white", mec="black", mew=0.6, ls="none")
    show_intensity(axes[3], img, title=f"{titles[3]}\n(x0, y0) = ({c[0]:.2f}, {c[1]:.2f}); truth +",
                   vmin=0, vmax=vmax)
    axes[3].plot(*c, "*", ms=14, mfc=TRACK_COLOUR, mec="black", mew=0.8)
    draw_truth(axes[3], f, box=False, ms=12)
    show_intensity(axes[4], img, title=f"{titles[4]}\nw = {up.w:.2f} px, h = {up.h:.2f} px" if up
                   else titles[4], vmin=0, vmax=vmax)
    if up is not None:
        draw_box(axes[4], up.corners, colour=TRACK_COLOUR, lw=1.8)
        if len(pts):
            axes[4].plot(pts[:, 0], pts[:, 1], ".", ms=3, color="white")
    axes[4].plot(*c, "*", ms=10, mfc=TRACK_COLOUR, mec="black", mew=0.6)
    true_ang = box_angle_deg(f.truth.corners_px)
    show_intensity(axes[5], img, title=f"{titles[5]}\ntheta = {math.degrees(box.theta):.1f} deg "
                   f"(truth {true_ang:.1f}), {box.w:.2f} x {box.h:.2f} px", vmin=0, vmax=vmax)
    draw_box(axes[5], box.corners, colour=TRACK_COLOUR, ls="--", lw=1.8, label="fitted box")
    draw_box(axes[5], f.truth.corners_px, colour=TRUTH_COLOUR, lw=1.0, label="true box")
    axes[5].plot(*c, "*", ms=10, mfc=TRACK_COLOUR, mec="black", mew=0.6)
    axes[5].legend(fontsize=7, loc="lower right", facecolor="0.3", labelcolor="white", framealpha=0.8)
    half = ZOOM_HALF_PX
    tk = np.asarray(f.truth.corners_px, float)
    if np.isfinite(tk).all():  # show the whole true box
        half = max(half, float(np.max(np.abs(tk - centre))) + 1.5)
    for ax in axes[1:]:
        zoom(ax, centre, half, img.shape)
    axes[0].add_patch(Rectangle((centre[0] - half, centre[1] - half), 2 * half, 2 * half,
                                fill=False, ec="white", ls=":", lw=1))


def _draw(data, path, *, direction: str, number: int, frame=None, results=None):
    data = as_data(data)
    i = most_oblique_frame(data) if frame is None else int(frame_window(data, [frame])[0])
    f = data.frames[i]
    steps = rectangle_steps(f.intensity)
    p = plt()
    fig, axes = p.subplots(2, 3, figsize=(14, 8.6))
    where = f"{scene_of(data)}, frame {i}, R = {true_range(data, i):.1f} m"
    rectangle_panels(fig, axes.ravel(), f, steps, where=where)
    fig.suptitle(f"Fig. {number} - rectangle fitting while the drone turns {direction} "
                 f"(frame of the largest true box rotation, {box_angle_deg(f.truth.corners_px):.1f} deg)",
                 fontsize=12)
    fig.tight_layout()
    return save(fig, path)


@figure("fig15_rectangle_left", scenes="elf4_turn_left",
        caption="Fig. 15: rectangle steps (edges, centre, box size, rotated box), flying to the left")
def draw_fig15(data, path, *, frame=None, results=None):
    """The rectangle steps on the most oblique frame of the left turn (or ``frame``)."""
    return _draw(data, path, direction="left", number=15, frame=frame)


@figure("fig16_rectangle_right", scenes="elf4_turn_right",
        caption="Fig. 16: rectangle steps (edges, centre, box size, rotated box), flying to the right")
def draw_fig16(data, path, *, frame=None, results=None):
    """The rectangle steps on the most oblique frame of the right turn (or ``frame``)."""
    return _draw(data, path, direction="right", number=16, frame=frame)
