"""Toolkit box text files (OTB, GOT-10k): the box conventions, reading and writing
``x,y,w,h`` lines, time files, and the boxes of a harness result record.

This project (docs/architecture.md#image-coordinates) uses continuous image coordinates
with x = column, y = row and *pixel centres at integers*: pixel (row i, col j) covers ``[j - 0.5, j + 0.5] x
[i - 0.5, i + 0.5]``. The toolkits' text files hold axis-aligned boxes ``x,y,w,h`` whose
``(x, y)`` is the top-left corner given as a *pixel index*:

* **OTB** (MATLAB toolkit): 1-based. A box whose top-left pixel is column ``j`` (0-based)
  has ``x = j + 1``. Mapping: left edge ``x - 1.5``, centre ``(x + w/2 - 1.5, y + h/2 - 1.5)``.
* **GOT-10k** (Python toolkit): 0-based. Left edge ``x - 0.5``, centre
  ``(x + w/2 - 0.5, y + h/2 - 0.5)``.

Both directions use these offsets (``OFFSET_PX``), so a box survives export and import
unchanged, and an outside tracker that reports boxes in the convention its first box
came in is scored exactly. Values are written with 12 decimals (sub-pixel boxes are
normal here, and the toolkits must score the boxes we score). A line of ``NaN`` (any field) or ``0,0,0,0`` means "no target"; a line with
finite ``x, y`` and ``w`` or ``h`` <= 0 reports a centre without a box (IoU 0). Fields may
be separated by commas, tabs or spaces.

The text format carries only an axis-aligned box. Beside it the harness writes a state
side file ``<seq>_state.txt`` (:data:`STATE_COLUMNS`: exact centre, rotated box and size
in this project's coordinates); the importer reads it when present, so a built-in result
exported and imported scores exactly as the built-in run. Without it an imported
result's centre is its box centre, its box axis-aligned, and it has no size estimate: a
rotated box then becomes its bounding rectangle (why the baseline's improved-meanshift on
``elf4_turn_left`` read AUC 0.571 imported against 0.540 built in: the rectangle around its
rotated box overlapped the rotated truth box more). Result files write ``0,0,0,0`` for
"no target" (the toolkits score it as a miss; a NaN line would make GOT-10k's mean NaN).
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

OFFSET_PX = {"otb": 1.5, "got10k": 0.5}
"""Continuous left/top edge = file x/y - offset (see the module docstring)."""

_SPLIT = re.compile(r"[,\t ]+")


def check_convention(convention: str) -> float:
    if convention not in OFFSET_PX:
        raise ValueError(f"format: must be 'otb' or 'got10k', got {convention!r}")
    return OFFSET_PX[convention]


def xywh_to_corners(xywh, convention: str) -> np.ndarray:
    """Corners (N, 4, 2) [px, project convention] of toolkit boxes ``x,y,w,h`` (N, 4).

    Rows that mean "no target" or "no box" (see the module docstring) give NaN corners.
    """
    off = check_convention(convention)
    b = np.asarray(xywh, dtype=float).reshape(-1, 4)
    x0, y0, w, h = b[:, 0] - off, b[:, 1] - off, b[:, 2], b[:, 3]
    c = np.stack([np.stack([x0, y0], 1), np.stack([x0 + w, y0], 1),
                  np.stack([x0 + w, y0 + h], 1), np.stack([x0, y0 + h], 1)], axis=1)
    nobox = ~np.isfinite(b).all(axis=1) | (w <= 0) | (h <= 0)
    c[nobox] = np.nan
    return c


def xywh_to_centers(xywh, convention: str) -> np.ndarray:
    """Centres (N, 2) [px]: ``(x + w/2 - offset, y + h/2 - offset)``; NaN for "no target"."""
    off = check_convention(convention)
    b = np.asarray(xywh, dtype=float).reshape(-1, 4)
    wh = np.clip(b[:, 2:], 0.0, None)
    c = b[:, :2] + wh / 2 - off
    none = ~np.isfinite(b).all(axis=1) | (b == 0).all(axis=1)
    c[none] = np.nan
    return c


def corners_to_xywh(corners, convention: str) -> np.ndarray:
    """Axis-aligned bounding boxes ``x,y,w,h`` (N, 4) in a toolkit convention of corners
    (N, 4, 2) [px]; NaN rows for non-finite corners."""
    off = check_convention(convention)
    k = np.asarray(corners, dtype=float).reshape(-1, 4, 2)
    lo, hi = k.min(axis=1), k.max(axis=1)
    out = np.concatenate([lo + off, hi - lo], axis=1)
    out[~np.isfinite(k).all(axis=(1, 2))] = np.nan
    return out


def result_boxes_xywh(rec: dict, *, convention: str = "otb") -> np.ndarray:
    """The toolkit boxes (N, 4) of a harness result record.

    A frame with a box gives its axis-aligned bounding rectangle; a centre without a box
    gives ``(cx + offset, cy + offset, 0, 0)``; lost or unreached frames give NaN.
    """
    off = check_convention(convention)
    fr = rec["frames"]
    n = len(fr["lost"])
    out = np.full((n, 4), np.nan)
    for i in range(n):
        if fr["lost"][i] is None or fr["lost"][i] or fr["center_px"][i] is None:
            continue
        if fr["corners_px"][i] is not None:
            out[i] = corners_to_xywh(np.asarray(fr["corners_px"][i])[None], convention)[0]
        else:
            cx, cy = fr["center_px"][i]
            out[i] = (cx + off, cy + off, 0.0, 0.0)
    return out


def format_boxes(xywh, *, none: str = "NaN,NaN,NaN,NaN") -> str:
    """Text lines ``x,y,w,h`` (12 decimals: the toolkits then score the numbers we do; ``none`` for no target: ``NaN,NaN,NaN,NaN``
    by default, ``0,0,0,0`` for result files, which the toolkits score as a miss where
    NaN would make GOT-10k's mean IoU NaN)."""
    lines = []
    for b in np.asarray(xywh, dtype=float).reshape(-1, 4):
        if not np.isfinite(b).all():
            lines.append(none)
        else:
            lines.append(",".join(f"{v:.12f}" for v in b))
    return "\n".join(lines) + "\n"


def read_boxes(path) -> np.ndarray:
    """Boxes (N, 4) from an OTB/GOT-10k text file (NaN where the line says so).

    Raises
    ------
    ValueError
        A line that does not hold 4 numbers, naming the file and line.
    """
    path = Path(path)
    rows = []
    for k, line in enumerate(path.read_text().splitlines(), 1):
        s = line.strip()
        if not s:
            continue
        parts = [p for p in _SPLIT.split(s) if p]
        if len(parts) != 4:
            raise ValueError(f"{path}:{k}: expected 4 values x,y,w,h, got {len(parts)}: {s!r}")
        try:
            rows.append([float(p) for p in parts])
        except ValueError:
            raise ValueError(f"{path}:{k}: not a number in {s!r}") from None
    return np.asarray(rows, dtype=float).reshape(-1, 4)


def read_times(path) -> np.ndarray:
    """Seconds per frame (N,) from a time file (one number per line; ``nan`` allowed)."""
    path = Path(path)
    out = []
    for k, line in enumerate(path.read_text().splitlines(), 1):
        s = line.strip()
        if not s:
            continue
        try:
            out.append(float(_SPLIT.split(s)[0]))
        except ValueError:
            raise ValueError(f"{path}:{k}: not a time in seconds: {s!r}") from None
    t = np.asarray(out, dtype=float)
    if np.any(t[np.isfinite(t)] < 0):
        raise ValueError(f"{path}: negative frame time")
    return t


STATE_COLUMNS = ("cx", "cy", "x0", "y0", "x1", "y1", "x2", "y2", "x3", "y3", "w_m", "h_m")
"""Columns of a result's state side file ``<seq>_state.txt``: centre (2), the four corners
of the rotated box (8), both in this project's pixel coordinates (pixel centres at
integers, 0-based, *not* a toolkit convention), and the size estimate (W, H) [m]; NaN
where there is none."""


def format_states(rec: dict) -> str:
    """The state side file of a harness result (:data:`STATE_COLUMNS`, one line a frame)."""
    fr = rec["frames"]
    lines = ["# " + ",".join(STATE_COLUMNS)]
    for i in range(len(fr["lost"])):
        v = np.full(12, np.nan)
        if not (fr["lost"][i] is None or fr["lost"][i] or fr["center_px"][i] is None):
            v[:2] = fr["center_px"][i]
            if fr["corners_px"][i] is not None:
                v[2:10] = np.asarray(fr["corners_px"][i], float).ravel()
            if fr["size_m"][i] is not None:
                v[10:] = fr["size_m"][i]
        lines.append(",".join("NaN" if not np.isfinite(x) else repr(float(x)) for x in v))
    return "\n".join(lines) + "\n"


def read_states(path) -> np.ndarray:
    """(N, 12) array of a state side file (:data:`STATE_COLUMNS`); ValueError naming the line."""
    path = Path(path)
    rows = []
    for k, line in enumerate(path.read_text().splitlines(), 1):
        t = line.strip()
        if not t or t.startswith("#"):
            continue
        parts = [q for q in _SPLIT.split(t) if q]
        if len(parts) != len(STATE_COLUMNS):
            raise ValueError(f"{path}:{k}: expected {len(STATE_COLUMNS)} values "
                             f"{','.join(STATE_COLUMNS)}, got {len(parts)}")
        try:
            rows.append([float(q) for q in parts])
        except ValueError:
            raise ValueError(f"{path}:{k}: not a number in {t!r}") from None
    return np.asarray(rows, float).reshape(-1, len(STATE_COLUMNS))
