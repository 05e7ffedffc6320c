"""Outside trackers: export sequences in the OTB / GOT-10k layout, import their results.

Box conventions and the text files: :mod:`benchmarks.boxes`.

Export (:func:`export_dataset`)
-------------------------------
A store, or a folder of stores, becomes one dataset root the toolkits read unmodified
(``got10k.datasets.GOT10k(root, subset="val")``, ``got10k.datasets.OTB(root)``):

* ``got10k``: ``ROOT/val/list.txt``, ``ROOT/val/<seq>/00000001.jpg ...`` (+ ``.png``),
  ``groundtruth.txt`` (0-based), ``absence.label``, ``cover.label``, ``cut_by_image.label``,
  ``meta_info.ini`` (with ``resolution``);
* ``otb``: ``ROOT/<seq>/img/0001.jpg ...`` (+ ``.png``), ``groundtruth_rect.txt`` (1-based),
  the same labels, ``ROOT/list.txt``. The OTB toolkit loads only its 100 sequence names:
  ``otb_names`` (``gmapd export --otb-names``) names the folders by OTB-2015 sequences and
  ``ROOT/sequence_names.tsv`` maps them back to the sequence ids.

Each sequence starts at its first present frame (the harness's initialisation frame: the
toolkits give the tracker frame 1's box), so no first box is NaN; ``meta.json`` records
that ``first_frame``. The truth written is the leaderboard's truth box (``truth``, default
``body``) as its axis-aligned rectangle, the rotated box in ``rotated_groundtruth.txt``.
Frames are 8-bit grey JPEG (and lossless PNG) of the intensity:
``grey = rint(255 * detections / pulses)`` (:mod:`tracker.grey8`, the image OpenCV's
trackers and ``--tracker-module`` trackers see in the harness), one factor per sequence
recorded in ``meta.json`` (``intensity_scale``), so brightness is comparable across
frames and sequences. The root is written beside ``--out`` and put in place when
complete (:func:`sim.safe_output.replacing`).

Import (``import_results``): ``DIR`` holds one folder per tracker (or is one):

* OTB layout:     ``DIR/<tracker>/<seq>.txt`` [+ ``<seq>_time.txt`` or the OTB toolkit's
  ``times/<seq>_time.txt``] [+ ``<seq>_state.txt``], 1-based boxes;
* GOT-10k layout: ``DIR/<tracker>/<seq>/<seq>_001.txt`` [+ ``<seq>_time.txt``], 0-based.

``<seq>`` is the sequence id (the store's directory name) or a folder name of the
export's ``sequence_names.tsv`` (found in ``DIR`` or a folder above it). A file of one
line per frame of the store, or per exported frame (from the first present frame), is
read. Time files hold seconds per frame, one per line; without one, FPS is not reported.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from sim.progress import track
from sim.safe_output import replacing
from sim.sequence import open_sequence
from sim.store import StoreError, read_meta
from sim.truth_boxes import STORE_ARRAYS, check_truth
from tracker.grey8 import full_scale, to_grey8

from .boxes import (OFFSET_PX, check_convention, corners_to_xywh, format_boxes, read_boxes, read_states,
                    read_times, xywh_to_centers, xywh_to_corners)
from .harness import FORMAT, FORMAT_VERSION, load_sequence, score


def _pad_to_sequence(a: np.ndarray, data, source: str, what: str) -> np.ndarray:
    """Rows of a per-frame file as a whole sequence: a file of ``N - init_frame`` rows
    (a result on an exported sequence, which starts at the initialisation frame,
    docs/metrics.md#exports) gets ``init_frame`` NaN rows in front."""
    n, f0 = data.n_frames, data.init_frame
    if len(a) == n:
        return a
    if f0 and len(a) == n - f0:
        return np.concatenate([np.full((f0, *a.shape[1:]), np.nan), a])
    raise ValueError(f"{source}: has {len(a)} {what}, sequence {data.id!r} has {n} frames "
                     f"(one line per frame{f'; or {n - f0} from its first present frame {f0}' if f0 else ''})")


def record_from_boxes(xywh, data, *, tracker_name: str, convention: str, times=None,
                      source: str = "", states=None) -> dict:
    """A harness result record (``init = "imported"``) from toolkit boxes on ``data``.

    ``states`` (N, 12) (a state side file, :data:`STATE_COLUMNS`) gives the exact centre,
    rotated box and size where the text box has only the axis-aligned rectangle: a
    built-in result exported and imported then scores as the built-in run.

    Raises
    ------
    ValueError
        The number of boxes (or times, states) differs from the sequence's frame count.
    """
    b = _pad_to_sequence(np.asarray(xywh, dtype=float).reshape(-1, 4), data, source or tracker_name, "boxes")
    n = data.n_frames
    if times is not None:
        times = _pad_to_sequence(np.asarray(times, float), data, f"{source} (time file)", "times")
    centers = xywh_to_centers(b, convention)
    corners = xywh_to_corners(b, convention)
    sizes = np.full((n, 2), np.nan)
    if states is not None:
        st = _pad_to_sequence(np.asarray(states, float), data, f"{source} (state file)", "states")
        has = np.isfinite(st[:, :2]).all(axis=1)
        centers = np.where(has[:, None], st[:, :2], np.nan)
        k = st[:, 2:10].reshape(n, 4, 2)
        corners = np.where((has & np.isfinite(k).all(axis=(1, 2)))[:, None, None], k, np.nan)
        sizes = st[:, 10:]
    reported = np.isfinite(centers).all(axis=1)
    fr = {"center_px": [c.tolist() if r else None for c, r in zip(centers, reported)],
          "corners_px": [k.tolist() if np.isfinite(k).all() else None for k in corners],
          "size_m": [z.tolist() if np.isfinite(z).all() and r else None for z, r in zip(sizes, reported)],
          "lost": [bool(not r) for r in reported],
          "score": [1.0 if r else 0.0 for r in reported],
          "time_s": [None if times is None or not np.isfinite(t) else float(t)
                     for t in (times if times is not None else [None] * n)]}
    f0 = data.init_frame
    rec = {"format": FORMAT, "format_version": FORMAT_VERSION, "tracker": tracker_name,
           "params": {"source": source, "convention": convention}, "params_hash": "",
           "init": "imported", "truth": data.truth,
           "sees": ["intensity-8bit"],  # the exported 8-bit frames
           "sequence": {"id": data.id, "path": str(data.path), "scenario": data.scenario,
                        "seed": data.seed, "n_frames": n, "fingerprint": data.fingerprint},
           "status": "ok", "error": None, "init_frame": f0, "scored_from": f0 + 1,
           "frames": fr, "init_time_s": None}
    rec["summary"] = score(rec, data)
    return rec


NAMES_FILE = "sequence_names.tsv"
"""Written at an export root: ``<folder name>\t<sequence id>`` per line (an OTB name
mapping); the importer reads it from the results folder or any folder above it, or from
``names=``."""


def read_names(path) -> dict[str, str]:
    """``folder name -> sequence id`` of a :data:`NAMES_FILE`."""
    out = {}
    for k, line in enumerate(Path(path).read_text().splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        parts = line.split("\t")
        if len(parts) != 2:
            raise ValueError(f"{path}:{k}: expected '<folder name><TAB><sequence id>'")
        out[parts[0].strip()] = parts[1].strip()
    return out


def _find_names(root: Path) -> dict[str, str]:
    for d in (root, *root.resolve().parents[:3]):
        if (d / NAMES_FILE).is_file():
            return read_names(d / NAMES_FILE)
    return {}


def _files_of(tdir: Path, name: str) -> tuple[Path, str, Path | None] | None:
    """(box file, layout, time file or None) of sequence folder name ``name`` in a tracker folder."""
    otb, got = tdir / f"{name}.txt", tdir / name / f"{name}_001.txt"
    if otb.is_file():
        times = [tdir / f"{name}_time.txt", tdir / "times" / f"{name}_time.txt"]
        return otb, "otb", next((t for t in times if t.is_file()), None)
    if got.is_file():
        t = tdir / name / f"{name}_time.txt"
        return got, "got10k", t if t.is_file() else None
    return None


def _tracker_dirs(root: Path, names: set[str]) -> list[Path]:
    def holds(d: Path) -> bool:
        return any(_files_of(d, s) is not None for s in names)

    if holds(root):
        return [root]
    return sorted(d for d in root.iterdir() if d.is_dir() and holds(d))


def check_import_dir(directory, ids=None, *, names: dict[str, str] | None = None) -> None:
    """Check an ``--import`` folder before anything runs: it exists and, given the
    sequence ids ``ids``, holds a result file for one of them (by id or by a folder name
    of the name mapping).

    Raises
    ------
    FileNotFoundError, ValueError
    """
    root = Path(directory)
    if not root.is_dir():
        raise FileNotFoundError(f"--import: {root}: no such directory")
    if ids is None:
        return
    alias = {**{i: i for i in ids}, **{k: v for k, v in (names or _find_names(root)).items() if v in set(ids)}}
    if not _tracker_dirs(root, set(alias)):
        raise ValueError(f"--import: {root}: no result file for any of the sequences "
                         f"{sorted(ids)} (expected <tracker>/<seq>.txt or "
                         f"<tracker>/<seq>/<seq>_001.txt)")


def import_results(directory, sequences, *, taken=(), convention: str | None = None,
                   names: dict[str, str] | None = None) -> list[dict]:
    """Result records of outside trackers in ``directory`` (layouts in the module docstring).

    Parameters
    ----------
    directory : folder of tracker folders, or one tracker folder
    sequences : the :class:`benchmarks.harness.SequenceData` to score on; files for other
        sequence ids are ignored
    taken : names already used (built-in trackers); an imported tracker of the same name
        becomes ``<name>-imported``
    convention : force ``"otb"`` or ``"got10k"`` boxes instead of inferring it from the layout
    names : ``folder name -> sequence id`` for results named by the folders of an export
        under a name mapping (default: the :data:`NAMES_FILE` found in ``directory`` or
        above it); results named by the sequence id are read too

    Raises
    ------
    FileNotFoundError
        ``directory`` does not exist.
    ValueError
        No result file for any of the sequences, or a malformed file (named).
    """
    root = Path(directory)
    check_import_dir(root)
    if convention is not None:
        check_convention(convention)
    by_id = {d.id: d for d in sequences}
    alias = {**{i: i for i in by_id},
             **{k: v for k, v in (names or _find_names(root)).items() if v in by_id}}
    out = []
    for tdir in _tracker_dirs(root, set(alias)):
        name = tdir.name
        if name in taken:
            name = f"{name}-imported"
        done = set()
        for fname, sid in alias.items():
            found = _files_of(tdir, fname)
            if found is None or sid in done:
                continue
            done.add(sid)
            path, layout, tfile = found
            state = path.with_name(f"{fname}_state.txt")
            out.append(record_from_boxes(
                read_boxes(path), by_id[sid], tracker_name=name, convention=convention or layout,
                times=read_times(tfile) if tfile else None, source=str(path),
                states=read_states(state) if state.is_file() else None))
    if not out:
        raise ValueError(f"--import: {root}: no result file for any of the sequences "
                         f"{sorted(by_id)} (expected <tracker>/<seq>.txt or "
                         f"<tracker>/<seq>/<seq>_001.txt)")
    return out


# ------------------------------------------------------------------------- export

OTB100_NAMES = (
    "Basketball Biker Bird1 Bird2 BlurBody BlurCar1 BlurCar2 BlurCar3 BlurCar4 BlurFace BlurOwl "
    "Board Bolt Bolt2 Box Boy Car1 Car2 Car24 Car4 CarDark CarScale ClifBar Coke Couple Coupon "
    "Crossing Crowds Dancer Dancer2 David David2 David3 Deer Diving Dog Dog1 Doll DragonBaby Dudek "
    "FaceOcc1 FaceOcc2 Fish FleetFace Football Football1 Freeman1 Freeman3 Freeman4 Girl Girl2 Gym "
    "Human2 Human3 Human4 Human5 Human6 Human7 Human8 Human9 Ironman Jogging Jump Jumping KiteSurf "
    "Lemming Liquor Man Matrix Mhyang MotorRolling MountainBike Panda RedTeam Rubik Shaking Singer1 "
    "Singer2 Skater Skater2 Skating1 Skating2 Skiing Soccer Subway Surfer Suv Sylvester Tiger1 "
    "Tiger2 Toy Trans Trellis Twinnings Vase Walking Walking2 Woman").split()
"""The OTB-2015 sequence names, the only folder names the OTB toolkit loads. Names whose
toolkit entry is cut (David, Football1, Freeman3, Freeman4, Diving: the toolkit keeps
only part of their frames) and the two-target ones (Jogging, Skating2) are never used."""
_OTB_USABLE = [n for n in OTB100_NAMES if n not in
               {"David", "Football1", "Freeman3", "Freeman4", "Diving", "Jogging", "Skating2", "Human4"}]
JPEG_QUALITY = 95


def _store_dirs(path: Path) -> list[Path]:
    """The store folders at ``path``: ``path`` itself if it is a store, else its children that are."""
    try:
        read_meta(path)
        return [path]
    except StoreError:
        pass
    out = []
    for d in sorted(p for p in path.iterdir() if p.is_dir()) if path.is_dir() else []:
        try:
            read_meta(d)
            out.append(d)
        except StoreError:
            continue
    if not out:
        raise ValueError(f"{path}: neither a sequence store nor a folder of stores")
    return out


def export_dataset(source, out, *, fmt: str = "got10k", truth: str = "body",
                   otb_names: bool = False, png: bool = True, force: bool = False,
                   progress: bool = False) -> Path:
    """Write a store, or a folder of stores, as one dataset root the toolkits read unmodified.

    Layout (docs/metrics.md#exports):

    * ``got10k``: ``OUT/val/list.txt`` and per sequence ``OUT/val/<seq>/00000001.jpg ...``,
      ``groundtruth.txt`` (0-based ``x,y,w,h``), ``absence.label``, ``cover.label``,
      ``cut_by_image.label``, ``meta_info.ini`` (with ``resolution``);
    * ``otb``: ``OUT/<seq>/img/0001.jpg ...``, ``groundtruth_rect.txt`` (1-based), the same
      labels; ``OUT/list.txt``. With ``otb_names`` the folders take OTB-2015 names (the
      OTB toolkit loads no other) and ``OUT/sequence_names.tsv`` maps them back.

    Every sequence starts at its *first present frame* (the harness's initialisation
    frame, where the toolkit gives the tracker its first box), so no first box is NaN;
    a sequence whose target is never present is left out (named in ``OUT/skipped.txt``).
    The truth written is ``truth`` (:mod:`sim.truth_boxes`) as its axis-aligned bounding
    rectangle; ``rotated_groundtruth.txt`` (a name the OTB loader's ``groundtruth*.txt`` glob
    does not take) holds the rotated box (8 corner coordinates in
    the file's convention), ``meta.json`` the rest. Frames are 8-bit JPEG (quality
    :data:`JPEG_QUALITY`), with a lossless PNG alongside (``png``), of
    ``grey = rint(255 * detections / pulses_per_frame)`` (:mod:`tracker.grey8`: the image
    OpenCV's and ``--tracker-module`` trackers see; ``intensity_scale`` in ``meta.json``).

    The root is written beside ``out`` and put in place when complete
    (:func:`sim.safe_output.replacing`, with a ``.gmapd`` marker): ``out`` is at every
    moment nothing, the old export or the whole new one; ``force`` replaces an export
    gmapd wrote, nothing else.

    Returns the root. Raises ValueError (bad format, truth, too many sequences for the
    OTB names, no sequence with the target present), StoreError (a bad or corrupt store)
    or OutputError (an ``out`` it may not replace). ``progress``: a bar on stderr over the
    frames written, per sequence.
    """
    if fmt not in ("otb", "got10k", "vot"):
        raise ValueError(f"format: must be 'otb', 'got10k' or 'vot', got {fmt!r}")
    check_truth(truth)
    out = Path(out)
    stores = _store_dirs(Path(source))
    if otb_names and fmt == "otb" and len(stores) > len(_OTB_USABLE):
        raise ValueError(f"--otb-names: {len(stores)} sequences, the OTB names cover {len(_OTB_USABLE)}")
    with replacing(out, "export", force=force) as tmp:  # written beside out, put in place when complete
        base = tmp / "val" if fmt == "got10k" else tmp
        base.mkdir(parents=True, exist_ok=True)
        listed, skipped, names = [], [], []
        for store in stores:
            sid = store.resolve().name
            data = load_sequence(store, truth=truth)
            if not data.present.any():
                skipped.append(f"{sid}\ttarget never present")
                continue
            folder = _OTB_USABLE[len(listed)] if (otb_names and fmt == "otb") else sid
            _export_sequence(store, data, base / folder, fmt=fmt, truth=truth, png=png, progress=progress)
            listed.append(folder)
            names.append(f"{folder}\t{sid}\n")
        if not listed:
            raise ValueError(f"{source}: no sequence with the target present to export")
        (base / "list.txt").write_text("".join(f"{n}\n" for n in listed))
        (tmp / NAMES_FILE).write_text("".join(names))
        if skipped:
            (tmp / "skipped.txt").write_text("".join(f"{s}\n" for s in skipped))
    return out


def _export_sequence(store: Path, data, d: Path, *, fmt: str, truth: str, png: bool,
                     progress: bool = False) -> None:
    """Write one sequence (``data``, loaded from ``store``) into folder ``d`` of an
    :func:`export_dataset` root, from its first present frame."""
    import cv2  # third-party, slow to import: only where frames are written

    conv = "got10k" if fmt == "vot" else fmt  # VOT: 0-based, image corner at 0 (as GOT-10k)
    sid, folder, f0 = store.resolve().name, d.name, data.init_frame
    img_dir = {"otb": d / "img", "vot": d / "color"}.get(fmt, d)
    img_dir.mkdir(parents=True, exist_ok=True)
    seq = open_sequence(store)
    inten = np.asarray(seq.array("intensity")[f0:], dtype=float)
    full = full_scale(seq.scenario.detector.pulses_per_frame)
    scale = 255.0 / full
    with track(enumerate(inten), label=f"export {sid}", total=len(inten), enabled=progress) as todo:
        for i, im in todo:
            g8 = to_grey8(im, full)
            stem = f"{i + 1:04d}" if fmt == "otb" else f"{i + 1:08d}"
            ok = cv2.imwrite(str(img_dir / f"{stem}.jpg"), g8, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
            if png:
                ok = ok and cv2.imwrite(str(img_dir / f"{stem}.png"), g8)
            if not ok:
                raise ValueError(f"--out: cannot write {img_dir.relative_to(d.parent) / stem}")
    present = data.present[f0:]
    corners = data.corners_px[f0:]
    xywh = corners_to_xywh(corners, conv)
    xywh[~present] = np.nan
    rot = corners.reshape(-1, 8) + OFFSET_PX[conv]  # corner points, in the box file's frame
    if fmt == "vot":  # VOT reads the rotated box itself: a polygon; "0" = no region
        (d / "groundtruth.txt").write_text("".join(
            ",".join(f"{v:.12f}" for v in r) + "\n" if p else "0\n" for r, p in zip(rot, present)))
    else:
        gt = "groundtruth_rect.txt" if fmt == "otb" else "groundtruth.txt"
        (d / gt).write_text(format_boxes(xywh))
        (d / "rotated_groundtruth.txt").write_text(
            "".join(("NaN," * 8)[:-1] + "\n" if not np.isfinite(r).all() else ",".join(f"{v:.12f}" for v in r) + "\n"
                    for r in rot))
    h, w = data.shape
    lo, hi = corners.min(axis=1), corners.max(axis=1)
    inside = np.clip(np.minimum(hi, [w - 0.5, h - 0.5]) - np.maximum(lo, [-0.5, -0.5]), 0, None).prod(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(present, inside / np.prod(hi - lo, axis=1), 0.0)
    cover = np.where(present, np.clip(np.ceil(8 * np.nan_to_num(frac) - 1e-9), 1, 8), 0).astype(int)
    cut = (present & (np.nan_to_num(frac) < 1 - 1e-9)).astype(int)
    if fmt == "vot":  # VOT's per-frame tags and its sequence properties
        (d / "absence.tag").write_text("".join(f"{int(not p)}\n" for p in present))
        (d / "cut_by_image.tag").write_text("".join(f"{c}\n" for c in cut))
        (d / "sequence").write_text(
            f"channels.color=color/%08d.jpg\nchannel.default=color\nfps={max(1, round(1.0 / seq.scenario.frame_time_s))}\n"
            f"format=default\nwidth={w}\nheight={h}\nlength={len(inten)}\nname={folder}\n")
    else:
        (d / "absence.label").write_text("".join(f"{int(not p)}\n" for p in present))
        (d / "cover.label").write_text("".join(f"{c}\n" for c in cover))
        (d / "cut_by_image.label").write_text("".join(f"{c}\n" for c in cut))
    if fmt != "vot":
        (d / "meta_info.ini").write_text(
            "[METAINFO]\n" f"url: gmapd-bench simulated sequence {sid}\n"
            f"object_class: {seq.scenario.target.model or 'mesh'}\nmotion_class: flight\n"
            f"major_class: unmanned aerial vehicle\nroot_class: object\n"
            f"motion_adverb: {seq.scenario.name}\nresolution: ({w}, {h})\n"
            f"anno_fps: {max(1, round(1.0 / seq.scenario.frame_time_s))} Hz\n")  # vot-toolkit reads [:-3]
    meta = {"sequence": sid, "folder": folder, "scenario": seq.name, "seed": seq.seed,
            "n_frames": len(inten), "store_frames": data.n_frames, "first_frame": f0,
            "first_frame_rule": ("the sequence starts at the store's first present frame "
                                 "(frame 1 here = store frame first_frame); a result of "
                                 "n_frames lines is imported as frames first_frame.."),
            "format": fmt, "truth": truth, "truth_array": STORE_ARRAYS[truth],
            "box_convention": (
                "x,y = top-left pixel index, 1-based (OTB); centre = (x + w/2 - 1.5, y + h/2 - 1.5) "
                "in 0-based pixel-centre coordinates" if fmt == "otb" else
                "x,y = top-left pixel index, 0-based (GOT-10k); centre = (x + w/2 - 0.5, y + h/2 - 0.5) "
                "in 0-based pixel-centre coordinates"),
            "rotated_groundtruth": "x0,y0,...,x3,y3 corners of the rotated truth box in the frame "
                                   "of groundtruth's x,y (its axis-aligned bounding rectangle is "
                                   f"the groundtruth line): 0-based pixel-centre coordinate + {OFFSET_PX[conv]:g}",
            "intensity_scale": scale, "intensity_unit": "grey = rint(255 * detections / pulses_per_frame)",
            "pulses_per_frame": seq.scenario.detector.pulses_per_frame, "ifov_deg": seq.ifov_deg,
            "result_file": (f"<tracker>/{folder}.txt" if fmt == "otb"
                            else f"<tracker>/{folder}/{folder}_001.txt" if fmt == "got10k"
                            else "run with the VOT toolkit (its own result layout; not imported)")}
    (d / "meta.json").write_text(json.dumps(meta, indent=1))
