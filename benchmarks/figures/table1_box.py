"""Paper Table 1: the first-frame rectangle (corners, centre, sides w, h), the range L at the
centroid pixel and the size W x H of Eq. 28, next to the paper's values and the truth.

:func:`benchmarks.analysis.first_frame_box` computes it (also used by
:mod:`benchmarks.claims`); :func:`draw_table1` draws it as a PNG table, beside the paper's
values (:mod:`benchmarks.paper`).
"""
from __future__ import annotations

import numpy as np

from ..analysis import as_data, first_frame_box
from ..paper import PAPER_ELF4_MM
from ..paper import PAPER_TABLE1 as P
from .common import plt, save, scene_of
from .registry import figure


def _xy(v) -> str:
    return f"({v[0]:.2f}, {v[1]:.2f})"


def table_rows(box: dict | None) -> list[list[str]]:
    """Rows (quantity, paper, simulated, truth) of Table 1."""
    dash = "-"
    rows = []
    for k in range(4):
        rows.append([f"corner {k + 1} (x, y) [px]", _xy(P["corners_px"][k]),
                     _xy(box["corners_px"][k]) if box else dash, dash])
    rows += [
        ["centre (x0, y0) [px]", _xy(P["center_px"]), _xy(box["center_px"]) if box else dash,
         _xy(box["true_center_px"]) if box else dash],
        ["w (long side) [px]", f"{P['w_px']:.2f}", f"{box['w_px']:.2f}" if box else dash, dash],
        ["h (short side) [px]", f"{P['h_px']:.2f}", f"{box['h_px']:.2f}" if box else dash, dash],
        ["angle [deg]", dash, f"{box['theta_deg']:.1f}" if box else dash, dash],
        ["range L [m]", f"{P['range_m']:.0f}",
         f"{box['range_m']:.2f}" if box and box["range_m"] else dash,
         f"{box['true_range_m']:.2f}" if box else dash],
        ["size W x H [mm] (Eq. 28)", f"{P['size_mm'][0]:.1f} x {P['size_mm'][1]:.1f}",
         (f"{box['size_mm'][0]:.1f} x {box['size_mm'][1]:.1f}" if box and np.isfinite(box["size_mm"]).all()
          else dash), dash],
        ["fuselage W x H [mm]", f"{PAPER_ELF4_MM['body'][0]:.1f} x {PAPER_ELF4_MM['body'][1]:.1f}", dash,
         f"{box['body_mm'][0]:.1f} x {box['body_mm'][1]:.1f}" if box else dash],
        ["deployed W x H [mm]", f"{PAPER_ELF4_MM['deployed'][0]:.1f} x {PAPER_ELF4_MM['deployed'][1]:.1f}",
         dash, f"{box['deployed_mm'][0]:.1f} x {box['deployed_mm'][1]:.1f}" if box else dash],
    ]
    if box and np.isfinite(box["size_mm"]).all():
        e = np.abs(box["size_mm"] - box["body_mm"])
        pe = np.abs(np.asarray(P["size_mm"]) - np.asarray(PAPER_ELF4_MM["body"]))
        rows.append(["|size - fuselage| W, H [mm]", f"{pe[0]:.1f}, {pe[1]:.1f}",
                     f"{e[0]:.1f}, {e[1]:.1f}", dash])
    return rows


@figure("table1_box", scenes="elf4_hover_100m",
        caption="Table 1: first-frame box (corners, centre, w, h), range and size vs the paper")
def draw_table1(data, path, *, frame=None, results=None):
    """Table 1 as a PNG: quantity, the paper's value, the simulated value, the truth."""
    data = as_data(data)
    box = first_frame_box(data, frame)
    rows = table_rows(box)
    p = plt()
    fig, ax = p.subplots(figsize=(10.5, 0.3 * len(rows) + 0.6))
    ax.axis("off")
    where = (f"{scene_of(data)}, frame {box['frame']}" if box
             else f"{scene_of(data)}: no target region in the first frame")
    tab = ax.table(cellText=rows, colLabels=["quantity", "paper (Table 1, real Elf 4 at 51 m)",
                                             f"simulated ({where})", "truth (simulator)"],
                   loc="center", cellLoc="left", colLoc="left")
    tab.auto_set_font_size(False)
    tab.set_fontsize(9)
    tab.scale(1.0, 1.35)
    for (r, _), cell in tab.get_celld().items():
        if r == 0:
            cell.set_facecolor("#dde3f0")
            cell.set_text_props(weight="bold")
    tab.auto_set_column_width([0, 1, 2, 3])
    ax.set_title("Table 1 - first-frame rectangle and size (improved Mean-Shift automatic start; "
                 "corners in the order of the paper)", fontsize=10)
    return save(fig, path)
