"""Outside trackers: export sequences in the OTB / GOT-10k layout, import their results.

Box conventions and the text files: :mod:`benchmarks.boxes`.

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
from pathlib import Path

import numpy as np

from sim.progress import track
from sim.safe_output import replacing
from sim.sequence import open_sequence
from tracker.grey8 import full_scale, to_grey8

from .boxes import (check_convention, corners_to_xywh, format_boxes, read_boxes, read_times, xywh_to_centers,
                    xywh_to_corners)
from .harness import FORMAT, FORMAT_VERSION, score

def record_from_boxes(xywh, data, *, tracker_name: str, convention: str, times=None,
                      source: str = "") -> dict:
    """A harness result record (``init = "imported"``) from toolkit boxes on ``data``.

    Raises
    ------
    ValueError
        The number of boxes (or times) differs from the sequence's frame count.
    """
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
        check_convention(convention)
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


def export_sequence(store, out, *, fmt: str = "otb", seq_id: str | None = None, force: bool = False,
                    progress: bool = False) -> Path:
    """Write a sequence store in the OTB or GOT-10k layout (see the module docstring);
    ``progress``: bars on stderr over the frames read, then the frames written.

    Returns the output directory. The export is written beside ``out`` and put in place
    when complete (:func:`sim.safe_output.replacing`, with a ``.gmapd`` marker); ``force``
    replaces an export gmapd wrote, nothing else. Raises StoreError for a bad or corrupt
    store, ValueError for a bad format, OutputError for an ``out`` it may not replace.
    """
    import cv2

    conv = "otb" if fmt == "otb" else fmt
    check_convention(conv)
    seq = open_sequence(store)
    out = Path(out)
    seq.load(("intensity", "corners_px", "visible"), progress=progress)  # verified, before any output
    inten = seq.array("intensity").astype(float)
    corners = seq.array("corners_px").astype(float)
    present = seq.array("visible").astype(bool)
    full = full_scale(seq.scenario.detector.pulses_per_frame)
    scale = 255.0 / full
    with replacing(out, "export", force=force) as tmp:  # written beside out, put in place when complete
        img_dir = tmp / "img" if fmt == "otb" else tmp
        img_dir.mkdir(parents=True, exist_ok=True)
        with track(enumerate(inten), label=f"export {Path(store).name}", total=len(inten), enabled=progress) as todo:
            for i, im in todo:
                g8 = to_grey8(im, full)
                name = f"{i + 1:04d}.png" if fmt == "otb" else f"{i + 1:08d}.png"
                if not cv2.imwrite(str(img_dir / name), g8):
                    raise ValueError(f"--out: cannot write {out / img_dir.relative_to(tmp) / name}")
        xywh = corners_to_xywh(corners, conv)
        xywh[~present] = np.nan
        (tmp / ("groundtruth_rect.txt" if fmt == "otb" else "groundtruth.txt")).write_text(format_boxes(xywh))
        (tmp / "absence.label").write_text("".join(f"{int(not p)}\n" for p in present))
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
        (tmp / "meta.json").write_text(json.dumps(meta, indent=1))
    return out
