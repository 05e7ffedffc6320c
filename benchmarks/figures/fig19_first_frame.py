"""Paper Fig. 19: the first-frame detection flow of the improved Mean-Shift (automatic
start): intensity, target region, edges, weighted centroid, extents, rotated box with the
corners of Table 1."""
from __future__ import annotations

from ..analysis import as_data, rectangle_steps
from .common import plt, save, scene_of, true_range
from .fig15_16_rectangle import rectangle_panels
from .registry import figure

TITLES = ["(a) first intensity frame", "(b) target region found without a box",
          "(c) Canny edge points", "(d) weighted centroid: the Mean-Shift start",
          "(e) extents about the centroid", "(f) PCA-rotated box (corners of Table 1)"]


@figure("fig19_first_frame", scenes="elf4_hover_100m",
        caption="Fig. 19: first-frame detection flow (region, edges, weighted centroid, rotated box)")
def draw_fig19(data, path, *, frame=None, results=None):
    """The rectangle steps on the initialisation frame (first frame with the target), the
    fitted box's corners numbered as in Table 1."""
    data = as_data(data)
    i = data.init_frame if frame is None else int(frame)
    f = data.frames[i]
    steps = rectangle_steps(f.intensity)
    p = plt()
    fig, axes = p.subplots(2, 3, figsize=(14, 8.6))
    axes = axes.ravel()
    rectangle_panels(fig, axes, f, steps, where=f"{scene_of(data)}, frame {i}, "
                     f"R = {true_range(data, i):.1f} m", panel_titles=TITLES)
    if steps is not None:
        for k, (x, y) in enumerate(steps["box"].corners):
            axes[5].annotate(f"{k + 1}", (x, y), color="white", fontsize=9, weight="bold",
                             xytext=(3, 3), textcoords="offset points")
    fig.suptitle("Fig. 19 - first-frame detection and rectangle of the improved Mean-Shift "
                 "(automatic start, no box given)", fontsize=12)
    fig.tight_layout()
    return save(fig, path)
