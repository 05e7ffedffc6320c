"""Outside trackers: export sequences in the OTB / GOT-10k layout, import their results.

Box conventions
---------------
This project (docs/architecture.md#image-coordinates) uses continuous image coordinates with x = column, y = row and
*pixel centres at integers*: pixel (row i, col j) covers ``[j - 0.5, j + 0.5] x
[i - 0.5, i + 0.5]``. The toolkits' text files hold axis-aligned boxes ``x,y,w,h`` whose
``(x, y)`` is the top-left corner given as a *pixel index*:

* **OTB** (MATLAB toolkit): 1-based. A box whose top-left pixel is column ``j`` (0-based)
  has ``x = j + 1``. Mapping: left edge ``x - 1.5``, centre ``(x + w/2 - 1.5, y + h/2 - 1.5)``.
* **GOT-10k** (Python toolkit): 0-based. Left edge ``x - 0.5``, centre
  ``(x + w/2 - 0.5, y + h/2 - 0.5)``.

Both directions use these offsets (``OFFSET_PX``), so a box survives export and import
unchanged, and an outside tracker that reports boxes in the convention its first box
came in is scored exactly. Values are written with 6 decimals (sub-pixel boxes are
normal here). A line of ``NaN`` (any field) or ``0,0,0,0`` means "no target"; a line with
finite ``x, y`` and ``w`` or ``h`` <= 0 reports a centre without a box (IoU 0). Fields may
be separated by commas, tabs or spaces.

The text format carries only an axis-aligned box: an imported result's centre is the box
centre, its box is axis-aligned, and it has no size estimate. A built-in tracker exported
this way (``results/<tracker>/<seq>.txt``) therefore reproduces its built-in scores
exactly when its centre is its box centre and its box is axis-aligned; otherwise its
centre metrics follow its box centre and its IoU the bounding rectangle.

Layouts
-------
Export (``export_sequence``), one sequence per directory:

* ``otb``:    ``img/0001.png ...``, ``groundtruth_rect.txt`` (1-based), ``absence.label``,
  ``meta.json``
* ``got10k``: ``00000001.png ...``, ``groundtruth.txt`` (0-based), ``absence.label``,
  ``meta.json``

Frames are 8-bit grey PNGs of the intensity: ``grey = rint(255 * detections / pulses)``
(:mod:`tracker.grey8`, the image OpenCV's trackers and ``--tracker-module`` trackers see
in the harness), one factor per sequence recorded in ``meta.json`` (``intensity_scale``),
so brightness is comparable across frames and sequences. Truth
lines of absent frames are ``NaN,NaN,NaN,NaN`` and ``absence.label`` holds 1 there (GOT-10k).
``meta.json`` also names the initialisation frame of the harness protocol (first
present frame, 0-based ``init_frame``); an outside tracker should start there from the
truth box and write one line per frame of the sequence (lines before it: ``NaN``).

Import (``import_results``): ``DIR`` holds one folder per tracker (or is one):

* OTB layout:     ``DIR/<tracker>/<seq>.txt`` [+ ``<seq>_time.txt``], 1-based boxes;
* GOT-10k layout: ``DIR/<tracker>/<seq>/<seq>_001.txt`` [+ ``<seq>_time.txt``], 0-based.

``<seq>`` is the sequence id (the store's directory name). Time files hold seconds per
frame, one per line; without one, FPS is not reported.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

OFFSET_PX = {"otb": 1.5, "got10k": 0.5}
"""Continuous left/top edge = file x/y - offset (see the module docstring)."""

_SPLIT = re.compile(r"[,\t ]+")


def _check_convention(convention: str) -> float:
    if convention not in OFFSET_PX:
        raise ValueError(f"format: must be 'otb' or 'got10k', got {convention!r}")
    return OFFSET_PX[convention]


def xywh_to_corners(xywh, convention: str) -> np.ndarray:
    """Corners (N, 4, 2) [px, project convention] of toolkit boxes ``x,y,w,h`` (N, 4).

    Rows that mean "no target" or "no box" (see the module docstring) give NaN corners.
    """
    off = _check_convention(convention)
    b = np.asarray(xywh, dtype=float).reshape(-1, 4)
    x0, y0, w, h = b[:, 0] - off, b[:, 1] - off, b[:, 2], b[:, 3]
    c = np.stack([np.stack([x0, y0], 1), np.stack([x0 + w, y0], 1),
                  np.stack([x0 + w, y0 + h], 1), np.stack([x0, y0 + h], 1)], axis=1)
    nobox = ~np.isfinite(b).all(axis=1) | (w <= 0) | (h <= 0)
    c[nobox] = np.nan
    return c


def xywh_to_centers(xywh, convention: str) -> np.ndarray:
    """Centres (N, 2) [px]: ``(x + w/2 - offset, y + h/2 - offset)``; NaN for "no target"."""
    off = _check_convention(convention)
    b = np.asarray(xywh, dtype=float).reshape(-1, 4)
    wh = np.clip(b[:, 2:], 0.0, None)
    c = b[:, :2] + wh / 2 - off
    none = ~np.isfinite(b).all(axis=1) | (b == 0).all(axis=1)
    c[none] = np.nan
    return c


def corners_to_xywh(corners, convention: str) -> np.ndarray:
    """Axis-aligned bounding boxes ``x,y,w,h`` (N, 4) in a toolkit convention of corners
    (N, 4, 2) [px]; NaN rows for non-finite corners."""
    off = _check_convention(convention)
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
    off = _check_convention(convention)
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


def format_boxes(xywh) -> str:
    """Text lines ``x,y,w,h`` (6 decimals; ``NaN,NaN,NaN,NaN`` for no target)."""
    lines = []
    for b in np.asarray(xywh, dtype=float).reshape(-1, 4):
        if not np.isfinite(b).all():
            lines.append("NaN,NaN,NaN,NaN")
        else:
            lines.append(",".join(f"{v:.6f}" for v in b))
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


def record_from_boxes(xywh, data, *, tracker_name: str, convention: str, times=None,
                      source: str = "") -> dict:
    """A harness result record (``init = "imported"``) from toolkit boxes on ``data``.

    Raises
    ------
    ValueError
        The number of boxes (or times) differs from the sequence's frame count.
    """
    from .harness import FORMAT, FORMAT_VERSION, score

    b = np.asarray(xywh, dtype=float).reshape(-1, 4)
    n = data.n_frames
    if len(b) != n:
        raise ValueError(f"{source or tracker_name}: has {len(b)} boxes, sequence "
                         f"{data.id!r} has {n} frames (one line per frame)")
    if times is not None and len(times) != n:
        raise ValueError(f"{source or tracker_name}: time file has {len(times)} lines, "
                         f"sequence {data.id!r} has {n} frames")
    centers = xywh_to_centers(b, convention)
    corners = xywh_to_corners(b, convention)
    reported = np.isfinite(centers).all(axis=1)
    fr = {"center_px": [c.tolist() if r else None for c, r in zip(centers, reported)],
          "corners_px": [k.tolist() if np.isfinite(k).all() else None for k in corners],
          "size_m": [None] * n, "lost": [bool(not r) for r in reported],
          "score": [1.0 if r else 0.0 for r in reported],
          "time_s": [None if times is None or not np.isfinite(t) else float(t)
                     for t in (times if times is not None else [None] * n)]}
    f0 = data.init_frame
    rec = {"format": FORMAT, "format_version": FORMAT_VERSION, "tracker": tracker_name,
           "params": {"source": source, "convention": convention}, "params_hash": "",
           "init": "imported", "sees": ["intensity-8bit"],  # the exported 8-bit frames
           "sequence": {"id": data.id, "path": str(data.path), "scenario": data.scenario,
                        "seed": data.seed, "n_frames": n, "fingerprint": data.fingerprint},
           "status": "ok", "error": None, "init_frame": f0, "scored_from": f0 + 1,
           "frames": fr, "init_time_s": None}
    rec["summary"] = score(rec, data)
    return rec


def _tracker_dirs(root: Path, ids: set[str]) -> list[Path]:
    def holds(d: Path) -> bool:
        return any((d / f"{s}.txt").is_file() or (d / s / f"{s}_001.txt").is_file() for s in ids)

    if holds(root):
        return [root]
    return sorted(d for d in root.iterdir() if d.is_dir() and holds(d))


def import_results(directory, sequences, *, taken=(), convention: str | None = None) -> list[dict]:
    """Result records of outside trackers in ``directory`` (layouts in the module docstring).

    Parameters
    ----------
    directory : folder of tracker folders, or one tracker folder
    sequences : the :class:`benchmarks.harness.SequenceData` to score on; files for other
        sequence ids are ignored
    taken : names already used (built-in trackers); an imported tracker of the same name
        becomes ``<name>-imported``
    convention : force ``"otb"`` or ``"got10k"`` boxes instead of inferring it from the layout

    Raises
    ------
    FileNotFoundError
        ``directory`` does not exist.
    ValueError
        No result file for any of the sequences, or a malformed file (named).
    """
    root = Path(directory)
    if not root.is_dir():
        raise FileNotFoundError(f"--import: {root}: no such directory")
    if convention is not None:
        _check_convention(convention)
    by_id = {d.id: d for d in sequences}
    out = []
    for tdir in _tracker_dirs(root, set(by_id)):
        name = tdir.name
        if name in taken:
            name = f"{name}-imported"
        for sid, data in by_id.items():
            otb, got = tdir / f"{sid}.txt", tdir / sid / f"{sid}_001.txt"
            if otb.is_file():
                path, conv, tfile = otb, convention or "otb", tdir / f"{sid}_time.txt"
            elif got.is_file():
                path, conv, tfile = got, convention or "got10k", tdir / sid / f"{sid}_time.txt"
            else:
                continue
            times = read_times(tfile) if tfile.is_file() else None
            out.append(record_from_boxes(read_boxes(path), data, tracker_name=name,
                                         convention=conv, times=times, source=str(path)))
    if not out:
        raise ValueError(f"--import: {root}: no result file for any of the sequences "
                         f"{sorted(by_id)} (expected <tracker>/<seq>.txt or "
                         f"<tracker>/<seq>/<seq>_001.txt)")
    return out


def export_sequence(store, out, *, fmt: str = "otb", seq_id: str | None = None) -> Path:
    """Write a sequence store in the OTB or GOT-10k layout (see the module docstring).

    Returns the output directory. Raises StoreError for a bad store, ValueError for a bad
    format or an output directory that exists and is not empty.
    """
    import cv2

    from sim.sequence import open_sequence
    from tracker.grey8 import full_scale, to_grey8

    conv = "otb" if fmt == "otb" else fmt
    _check_convention(conv)
    seq = open_sequence(store)
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"--out: {out} exists and is not empty")
    inten = np.asarray(seq.array("intensity"), dtype=float)
    corners = np.asarray(seq.array("corners_px"), dtype=float)
    present = np.asarray(seq.array("visible")).astype(bool)
    full = full_scale(seq.scenario.detector.pulses_per_frame)
    scale = 255.0 / full
    img_dir = out / "img" if fmt == "otb" else out
    img_dir.mkdir(parents=True, exist_ok=True)
    for i, im in enumerate(inten):
        g8 = to_grey8(im, full)
        name = f"{i + 1:04d}.png" if fmt == "otb" else f"{i + 1:08d}.png"
        if not cv2.imwrite(str(img_dir / name), g8):
            raise ValueError(f"--out: cannot write {img_dir / name}")
    xywh = corners_to_xywh(corners, conv)
    xywh[~present] = np.nan
    (out / ("groundtruth_rect.txt" if fmt == "otb" else "groundtruth.txt")).write_text(format_boxes(xywh))
    (out / "absence.label").write_text("".join(f"{int(not p)}\n" for p in present))
    idx = np.flatnonzero(present)
    sid = seq_id or Path(store).resolve().name
    meta = {"sequence": sid, "scenario": seq.name, "seed": seq.seed, "n_frames": len(seq),
            "format": fmt, "box_convention": (
                "x,y = top-left pixel index, 1-based (OTB); centre = (x + w/2 - 1.5, y + h/2 - 1.5) "
                "in 0-based pixel-centre coordinates" if fmt == "otb" else
                "x,y = top-left pixel index, 0-based (GOT-10k); centre = (x + w/2 - 0.5, y + h/2 - 0.5) "
                "in 0-based pixel-centre coordinates"),
            "init_frame": int(idx[0]) if idx.size else 0,
            "intensity_scale": scale, "intensity_unit": "grey = rint(255 * detections / pulses_per_frame)",
            "pulses_per_frame": seq.scenario.detector.pulses_per_frame,
            "ifov_deg": seq.ifov_deg,
            "result_file": (f"<tracker>/{sid}.txt" if fmt == "otb" else f"<tracker>/{sid}/{sid}_001.txt")}
    (out / "meta.json").write_text(json.dumps(meta, indent=1))
    return out
