"""One-pass evaluation of trackers on sequence stores, one result file per pair.

Protocol (got-10k / OTB one-pass evaluation, OPE)
-------------------------------------------------
* Each tracker runs once over each sequence, frames in order, with no re-initialisation.
* It is initialised on the *initialisation frame* ``f0``: the first frame where the
  target is present (``visible`` in the store), frame 0 when it never is. A tracker
  whose class sets ``needs_box = True`` gets the true box of ``f0`` (its four corners,
  docs/architecture.md#image-coordinates); one that does not (``improved-meanshift``) gets no box and
  must find the target itself. The oracle (below) is handed the truth of every frame.
  In a sequence with other objects in the scene (a second drone, a bird, a building:
  the store holds ``objects_center_px``) *every* tracker gets the true box of ``f0``
  (``init = "designated"``): with two drones in view, which one is the target must be
  said, as an operator designates it.
* Frames before ``f0`` are recorded as "no target" without calling the tracker. The
  initialisation frame is recorded but **not scored** (GOT-10k skips it too: a tracker
  given the true box would score it for free). Scores are over frames ``f0 + 1 .. N-1``.
* One pass per sequence (``jobs=1``): the trackers to run on it run side by side, frame by
  frame (:func:`track_sequences`), so each frame is read and decoded once for all of them.
* Timing: a tracker's FPS is its own work on a frame already in memory. Before each
  frame's ``init`` / ``update`` calls the harness reads what the trackers see (a store
  frame's TDC histogram, once, when a tracker whose ``sees`` holds ``"histogram"`` is
  running; handed to each of them read-only) and calls each tracker's ``prepare(frame)``
  if it has one (the 8-bit image of OpenCV and outside trackers); that time is the
  frame's ``io_s`` of the tracker (reported as "I/O ms" per frame, apart from FPS).
  Then ``update`` is timed per frame with ``time.perf_counter`` (``time_s``, the FPS) and
  ``time.process_time`` (``cpu_s``: the CPU of the call, every thread of the process);
  ``init`` is timed and stored but does not count towards FPS. The whole-array read of a
  store's intensity, range and truth (once per sequence, for every tracker) is in neither.
* Parallel runs (``jobs`` > 1, :func:`evaluate`): each (sequence, tracker) pair is a unit
  of work (the trackers that read the histogram together, one read for all), handed out in
  order to forked worker processes; a worker keeps the last sequence it read, so it reads
  a sequence once for the trackers it runs on it. A worker runs one tracker at a time on
  one thread (OpenCV's thread pool set to 1), so with ``jobs`` <= the cores each tracker
  has a core to itself: FPS stays the wall time of its own calls; on a machine loaded by
  other work the wall time grows and ``cpu_s`` does not (it is in the result files). The
  results (boxes, scores, ranks) are the same whatever ``jobs``; only the times differ.
* A tracker that raises (in its constructor, ``init`` or ``update``), or returns a state
  that is not a valid :class:`tracker.TrackState`, is *isolated*: its result file records
  ``status = "crashed"`` with the frame, the exception and its traceback; other trackers
  and sequences go on. Crashed results carry no scores.

Result files (``results_dir`` = ``OUT/results``)::

    results/<tracker>/<sequence>.json      per-frame record + summary (format below)
    results/<tracker>/<sequence>.txt       OTB text export: x,y,w,h per frame (importer.py)
    results/<tracker>/<sequence>_state.txt exact centre, rotated box, size per frame (importer.py)
    results/<tracker>/<sequence>_time.txt  seconds per frame (OTB/GOT-10k time file)

A JSON result holds ``format = "gmapd-track-result"``, ``format_version``, ``tracker``,
``params``, ``init`` (``"true-box"``, ``"none"``, ``"truth"`` or ``"imported"``),
``sees`` (what the tracker reads, :data:`tracker.base.SEES` keys, or ``["truth"]``),
``sequence`` (``id``, ``path``, ``scenario``, ``seed``, ``n_frames``, ``fingerprint``),
``status`` (``"ok"`` | ``"crashed"``), ``error`` (null or ``{type, message, frame,
traceback}``), ``init_frame``, ``scored_from``, ``frames`` (per-frame lists
``center_px`` [x, y] | null, ``corners_px`` 4 x [x, y] | null, ``size_m`` [W, H] | null,
``lost``, ``score``, ``time_s``, ``cpu_s``, ``io_s``; null for frames never reached),
``init_time_s``, ``summary`` (:func:`benchmarks.metrics.summarise` over the scored frames,
NaN as null; ``track_loss_frame`` indexes the full sequence), ``software``,
``created_unix`` and ``cache`` (the seal: ``key``, the ``fields`` behind it and
``record_sha256``, the hash of the rest of the record).

Files are written to a temporary name and renamed, so a killed run never leaves a
result that looks finished.

The results cache (as got10k's experiments and the VOT toolkit skip a pair whose results
exist): a pair is not run again when its result file carries the same key,
:func:`cache_key` of :func:`cache_fields` -- the store's content
(:meth:`sim.sequence.Sequence.content_sha256`, over its frame checksums: a re-simulated
store whose bytes differ misses), the tracker's name, parameters and code version
(:func:`code_version`: the source of its module and of the project modules it imports,
and the versions of numpy, scipy, OpenCV), the truth box and the designation -- and the
record hashes to its seal; a mismatch, a corrupt entry (the hash, or the JSON, fails) or
a crashed one runs the pair again; ``force`` runs every pair. The result files beside the
report are the cache, or a directory shared between outputs (``cache_dir``, entries
named by their key). Cached results are scored again for the leaderboard (the current
metrics); their times are those of the run that made them.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

import tracker
from sim.frame import Frame
from sim.progress import track
from sim.sequence import open_sequence
from sim.store import StoreError
from sim.truth_boxes import DEFAULT_TRUTH, STORE_ARRAYS as TRUTH_ARRAYS, TRUTH_BOXES, box_centers, check_truth, imaged_boxes
from sim.truth_rescore import body_boxes_from_scenario
from tracker.base import TrackState
from tracker.got10k_adapter import GOT10kAdapter, load_tracker_class, source_digest

from . import metrics
from .attributes import frame_attributes, gate_label
from .boxes import format_boxes, format_states, result_boxes_xywh

FORMAT = "gmapd-track-result"
FORMAT_VERSION = 3
"""2: per-frame ``io_s`` apart from ``time_s``, and ``sees``; results of version 1 (the
histogram read timed with the tracker) are run again. 3: per-frame ``cpu_s`` and the
``cache`` seal (:func:`cache_key`, :func:`cached_result`); results of version 2 run again."""
ORACLE = "oracle"
"""Name of the harness-internal perfect tracker (truth replayed); not in ``tracker.names()``."""

INIT_LABELS = {
    "true-box": "true first box",
    "designated": "true first box where other objects are in view, else none",
    "none": "none (starts from nothing)",
    "truth": "truth every frame (reference)",
    "imported": "outside tracker (its own)",
}


# --------------------------------------------------------------------------- trackers

class OracleTracker:
    """The perfect tracker: replays the truth of every frame (a harness-internal reference).

    It reads ``frame.truth``, which real trackers must never do, so it is not registered
    in :mod:`tracker` and ``tracker.names()`` does not list it. On a frame where the target
    is absent it reports no target (lost), as a perfect tracker should; its size estimate
    is the body size. It scores CLE 0, precision 1, average overlap 1, state accuracy 1
    and success AUC 20/21 (see :data:`benchmarks.metrics.RULES`).
    """

    name = ORACLE
    needs_box = True
    truth = DEFAULT_TRUTH  # the truth box it replays; the harness sets the sequence's
    sees = ("truth",)

    def init(self, frame, box=None):
        return self.update(frame)

    def update(self, frame):
        t = frame.truth
        if not t.visible:
            return TrackState.lost_state()
        corners = np.array(t.box(self.truth), float)
        return TrackState(box_centers(corners), corners, np.array(t.size_body_m, float), False, 1.0)


@dataclass
class TrackerSpec:
    """How the harness builds one tracker.

    Attributes
    ----------
    name : str
        Name in the result files and tables (``/`` and whitespace not allowed).
    factory : callable () -> tracker
        Builds a fresh tracker object with ``init(frame, box=None)`` and ``update(frame)``
        returning :class:`tracker.TrackState`; called once per sequence.
    params : dict
        Keyword parameters, recorded in the result (a change reruns the pair).
    """

    name: str
    factory: Callable[[], Any]
    params: dict = field(default_factory=dict)

    def __post_init__(self):
        if not self.name or any(c in self.name for c in "/\\\n\t ") or self.name.startswith("."):
            raise ValueError(f"trackers: name {self.name!r} cannot be used as a file name")


def resolve_trackers(trackers) -> list[TrackerSpec]:
    """Tracker specs from names, ``(name, factory)`` pairs or :class:`TrackerSpec`.

    ``None`` means every registered tracker (``tracker.names()``); ``"oracle"`` is the
    harness-internal :class:`OracleTracker`; ``"package.module:Class"`` is an outside
    GOT-10k tracker (:func:`outside_spec`); any other string goes to ``tracker.create``.
    A comma-separated string is split.

    Raises
    ------
    ValueError
        An unknown tracker name (listing the known ones) or a duplicate.
    """
    if trackers is None:
        trackers = list(tracker.names())
        if not trackers:
            raise ValueError("trackers: no tracker is registered (tracker.names() is empty)")
    elif isinstance(trackers, str):
        trackers = [t.strip() for t in trackers.split(",") if t.strip()]
    out: list[TrackerSpec] = []
    for t in trackers:
        if isinstance(t, TrackerSpec):
            spec = t
        elif isinstance(t, tuple) and len(t) == 2 and callable(t[1]):
            spec = TrackerSpec(str(t[0]), t[1])
        elif isinstance(t, str):
            spec = outside_spec(t) if ":" in t else _named_spec(t)
        else:
            raise ValueError(f"trackers: expected a name, (name, factory) or TrackerSpec, got {t!r}")
        if any(s.name == spec.name for s in out):
            raise ValueError(f"trackers: {spec.name!r} given twice")
        out.append(spec)
    if not out:
        raise ValueError("trackers: empty list")
    return out


def _named_spec(name: str) -> TrackerSpec:
    if name == ORACLE:
        return TrackerSpec(ORACLE, OracleTracker)
    known = list(getattr(tracker, "names", lambda: [])())
    if name not in known:
        raise ValueError(f"trackers: unknown tracker {name!r}; available: "
                         f"{', '.join(known + [ORACLE])}")
    return TrackerSpec(name, lambda: tracker.create(name))


def outside_spec(module_spec: str) -> TrackerSpec:
    """The spec of an outside GOT-10k tracker ``"package.module:Class"``, run unmodified
    through :class:`tracker.got10k_adapter.GOT10kAdapter` (a new ``Class()`` per
    sequence). Its name is the class name; its parameters record the spec and a digest of
    its source file, so a changed tracker runs again.

    Raises
    ------
    ValueError
        The module cannot be imported, or the class lacks ``init`` / ``update``.
    """
    cls = load_tracker_class(module_spec)
    return TrackerSpec(cls.__name__, lambda: GOT10kAdapter(cls()),
                       {"tracker_module": module_spec, "source_sha256": source_digest(cls)})


# ------------------------------------------------------------------------ sequences

@dataclass
class SequenceData:
    """A sequence loaded once for every tracker: frames, truth and identity.

    ``frames`` are :class:`sim.frame.Frame` objects built from whole-array reads (the
    histogram is read lazily, per frame, only if a tracker touches it).

    ``truth`` names the truth box the sequence is scored against (``body``, ``deployed``
    or ``imaged``, :mod:`sim.truth_boxes`); ``corners_px`` is that box and
    ``center_px`` its centre (the mean of its corners, the toolkits' centre), NaN on
    absent frames. ``boxes`` holds every truth box the store could give,
    ``ref_center_px`` the projection of the target's reference centre.
    """

    id: str
    path: Path
    scenario: str
    seed: int
    fingerprint: str
    frames: list
    center_px: np.ndarray          # (N, 2) centre of the scored truth box
    corners_px: np.ndarray         # (N, 4, 2) the scored truth box
    size_body_m: np.ndarray        # (N, 2)
    size_deployed_m: np.ndarray    # (N, 2)
    present: np.ndarray            # (N,) bool
    shape: tuple[int, int]
    attributes: dict = field(default_factory=dict)  # name -> (N,) labels, see leaderboard
    designated: bool = False       # other objects in the scene: every tracker gets the first box
    gate: str = "fixed"            # the range gate: "fixed", "tracker (NAME)" or "oracle" (benchmarks.leaderboard.gate_label)
    truth: str = "body"
    boxes: dict = field(default_factory=dict)  # truth box name -> (N, 4, 2)
    ref_center_px: np.ndarray | None = None    # (N, 2) projected reference centre
    content_sha256: str = ""       # the store's content fingerprint (sim.store.StoreReader.content_sha256); "" never cached

    @property
    def n_frames(self) -> int:
        return len(self.present)

    def release_images(self) -> None:
        """Drop the frames (images) and keep truth and attributes: enough to score."""
        self.frames = []

    @property
    def init_frame(self) -> int:
        """First frame with the target present (0 when it never is)."""
        idx = np.flatnonzero(self.present)
        return int(idx[0]) if idx.size else 0


def truth_boxes(seq, arr: dict, want=TRUTH_BOXES) -> dict[str, np.ndarray]:
    """The truth boxes ``want`` (names) of an open store, (N, 4, 2) [px] each.

    Stores written before the ``body`` and ``imaged`` boxes were stored are rescored:
    ``imaged`` from the stored coverage, ``body`` from the stored scenario's geometry
    (:mod:`sim.truth_rescore`; a closed-loop store from its ``servo_look_at_m``).

    Raises
    ------
    ValueError
        A box that the store neither holds nor lets be recomputed, naming the store.
    """
    names = seq.array_names
    out = {}
    for name in want:
        check_truth(name)
        key = TRUTH_ARRAYS[name]
        if key in names:
            out[name] = np.asarray(seq.array(key), float)
        elif name == "imaged":
            out[name] = imaged_boxes(arr["coverage"])
        elif name == "body":
            look = np.asarray(seq.array("servo_look_at_m"), float) if "servo_look_at_m" in names else None
            try:
                out[name] = body_boxes_from_scenario(seq.scenario, seq.seed, arr["time_s"], look)
            except (ValueError, OSError) as exc:
                raise ValueError(
                    f"{seq.path}: the store has no body truth box ({key}, stores written before "
                    f"it) and its geometry cannot be recomputed ({exc}); re-simulate it, or score "
                    f"with --truth deployed or --truth imaged") from None
        else:  # pragma: no cover - corners_px is in every store
            raise ValueError(f"{seq.path}: the store has no {key} array")
        present = arr["visible"].astype(bool)
        bad = np.flatnonzero(present & ~np.isfinite(out[name]).all(axis=(1, 2)))
        if bad.size:
            raise ValueError(f"{seq.path}: the {name} truth box is not finite on present frames "
                             f"{bad[:10].tolist()}")
    return out


def load_sequence(path, *, seq_id: str | None = None, truth: str = DEFAULT_TRUTH,
                  progress: bool = False, images: bool = True) -> SequenceData:
    """Open a store and read what the harness needs (everything but the histograms);
    ``progress``: a bar over the frames read, on stderr. ``images=False`` reads the truth
    and the per-frame attributes alone (``frames`` empty, as after
    :meth:`SequenceData.release_images`): enough to look results up and to score them;
    :func:`evaluate` reads the frames where a tracker must run.

    ``truth`` picks the truth box scored against and handed as the first box
    (:mod:`sim.truth_boxes`; see :func:`truth_boxes` for stores without it).

    Raises
    ------
    sim.store.StoreError
        ``path`` is not a complete sequence store.
    """
    seq = open_sequence(path)
    check_truth(truth)
    n = len(seq)
    if n < 2:
        raise ValueError(f"{path}: a sequence needs at least 2 frames to be scored, has {n}")
    frames = seq.frames(progress=progress) if images else []
    arr = {k: seq.array(k) for k in (
        "signal_photons", "background_pe", "coverage", "center_px", "corners_px",
        "true_range_m", "size_body_m", "size_deployed_m", "visible", "time_s")}
    # every box the store holds (or gives cheaply); the body of an old store only when scored
    stored = ("body",) if TRUTH_ARRAYS["body"] in seq.array_names else ()
    boxes = truth_boxes(seq, arr, want=tuple(dict.fromkeys((truth, "deployed", "imaged") + stored)))
    for name, k in boxes.items():  # recomputed boxes reach the frames' truth too
        if name != "deployed":
            for i, f in enumerate(frames):
                setattr(f.truth, TRUTH_ARRAYS[name], k[i])
    present = arr["visible"].astype(bool)
    corners = np.where(present[:, None, None], boxes[truth], np.nan)
    center = box_centers(corners)
    attrs = frame_attributes(
        center_px=center, corners_px=corners,
        true_range_m=arr["true_range_m"], coverage=arr["coverage"],
        signal_photons=arr["signal_photons"], background_pe=arr["background_pe"],
        present=present, time_s=arr["time_s"])
    return SequenceData(
        id=seq_id or Path(path).resolve().name, path=Path(path), scenario=seq.name,
        seed=seq.seed, fingerprint=str(seq.meta.get("fingerprint", "")), frames=frames,
        center_px=center, corners_px=corners,
        size_body_m=arr["size_body_m"].astype(float),
        size_deployed_m=arr["size_deployed_m"].astype(float),
        present=present, shape=tuple(arr["coverage"].shape[1:3]), attributes=attrs,
        designated="objects_center_px" in seq.array_names, gate=gate_label(seq.scenario), truth=truth,
        boxes=boxes, ref_center_px=arr["center_px"].astype(float), content_sha256=seq.content_sha256())


# ---------------------------------------------------------------------- running

def _params_hash(params: dict) -> str:
    return hashlib.sha256(json.dumps(params, sort_keys=True, default=str).encode()).hexdigest()[:12]


def _check_state(state, shape) -> tuple:
    """(center (2,) | None, corners (4, 2) | None, size (2,) | None, lost, score) or raise."""
    for attr in ("center_px", "corners_px", "size_m", "lost", "score"):
        if not hasattr(state, attr):
            raise TypeError(f"tracker returned {type(state).__name__} without .{attr}")

    def arr(v, shp, what):
        if v is None:
            return None
        a = np.asarray(v, dtype=float)
        if a.shape != shp:
            raise ValueError(f"tracker returned {what} of shape {a.shape}, expected {shp}")
        return a if np.isfinite(a).all() else None

    lost = bool(state.lost)
    center = arr(state.center_px, (2,), "center_px")
    corners = arr(state.corners_px, (4, 2), "corners_px")
    size = arr(state.size_m, (2,), "size_m")
    score = float(state.score) if state.score is not None else float("nan")
    if lost:
        center = corners = size = None
    return center, corners, size, lost, score


def _empty_frames(n: int) -> dict:
    return {"center_px": [None] * n, "corners_px": [None] * n, "size_m": [None] * n,
            "lost": [True] * n, "score": [0.0] * n, "time_s": [None] * n, "cpu_s": [None] * n,
            "io_s": [None] * n}


def _in_memory(frame):
    """``frame`` with its TDC histogram read into memory (a store frame reads it from the
    store on access), made read-only: one array handed to every tracker of the pass, which
    none may change; other objects unchanged."""
    import dataclasses

    if not isinstance(frame, Frame):
        return frame
    vals = {f.name: getattr(frame, f.name) for f in dataclasses.fields(Frame)}
    h = np.asarray(vals["histogram"])
    if h.flags.writeable:
        h = h.view()
        h.flags.writeable = False
    vals["histogram"] = h
    return Frame(**vals)


class _Run:
    """One tracker's pass over a sequence inside :func:`track_sequences`: the tracker,
    what it sees, and its per-frame record as it fills."""

    def __init__(self, spec: TrackerSpec, data: SequenceData):
        self.spec = spec
        self.fr = _empty_frames(data.n_frames)
        self.error = None
        self.init_kind = "none"
        self.init_time = None
        self.frame_i = -1
        self.sees = None
        self.trk = None
        self.reads_hist = False
        self.prepare = None
        self.needs_box = False
        self.active = False  # tracking: init done, not crashed

    def start(self, data: SequenceData) -> None:
        """Build the tracker and decide how it starts (never raises: a failure is recorded)."""
        try:
            self.trk = trk = self.spec.factory()
            self.sees = [str(v) for v in getattr(trk, "sees", ("intensity",))]
            self.reads_hist = "histogram" in self.sees
            self.prepare = getattr(trk, "prepare", None)
            self.needs_box = bool(getattr(trk, "needs_box", False))
            if isinstance(trk, OracleTracker):
                trk.truth = data.truth
                self.init_kind = "truth"
            elif self.needs_box:
                self.init_kind = "true-box"
            elif data.designated:
                self.init_kind, self.needs_box = "designated", True
            # a tracker needing a box on a sequence where the target is never present
            # cannot start: every frame "no target"
            self.active = not (self.needs_box and not data.present[data.init_frame])
        except Exception as exc:  # noqa: BLE001 - isolate the tracker
            self.fail(exc, data.n_frames)

    def step(self, i: int, frame, io_s: float, data: SequenceData) -> None:
        """Frame ``i``: ``init`` on the initialisation frame, ``update`` after; ``frame`` is
        already read (``io_s`` the seconds it took, for a tracker that reads what was read)."""
        self.frame_i = i
        try:
            x = frame
            if self.prepare is not None:
                t0 = time.perf_counter()
                x = self.prepare(frame)
                io_s += time.perf_counter() - t0
            if i == data.init_frame:
                box = data.corners_px[i].copy() if self.needs_box else None
                c0, t0 = time.process_time(), time.perf_counter()
                state = self.trk.init(x, box=box) if self.needs_box else self.trk.init(x)
                dt = self.init_time = time.perf_counter() - t0
            else:
                c0, t0 = time.process_time(), time.perf_counter()
                state = self.trk.update(x)
                dt = time.perf_counter() - t0
            cpu = time.process_time() - c0
            _store(self.fr, i, _check_state(state, data.shape), dt, io_s, cpu)
        except Exception as exc:  # noqa: BLE001 - isolate the tracker: record and go on
            self.fail(exc, data.n_frames)

    def fail(self, exc: BaseException, n: int) -> None:
        self.active = False
        self.error = {"type": type(exc).__name__, "message": str(exc), "frame": self.frame_i,
                      "traceback": traceback.format_exc()}  # frame -1: the constructor failed
        for i in range(max(self.frame_i, 0), n):
            for k in self.fr:
                self.fr[k][i] = None

    def record(self, data: SequenceData) -> dict:
        spec = self.spec
        rec = {
            "format": FORMAT, "format_version": FORMAT_VERSION, "tracker": spec.name,
            "params": spec.params, "params_hash": _params_hash(spec.params), "init": self.init_kind,
            "sees": self.sees,
            "sequence": {"id": data.id, "path": str(data.path), "scenario": data.scenario,
                         "seed": data.seed, "n_frames": data.n_frames, "fingerprint": data.fingerprint},
            "status": "crashed" if self.error else "ok", "error": self.error, "truth": data.truth,
            "init_frame": data.init_frame, "scored_from": data.init_frame + 1, "frames": self.fr,
            "init_time_s": self.init_time, "software": _software(), "created_unix": time.time(),
        }
        rec["summary"] = None if self.error else score(rec, data)
        return rec


def track_sequences(specs: Iterable[TrackerSpec], data: SequenceData, *, progress: bool = False,
                    label: str | None = None) -> list[dict]:
    """Run several trackers over one loaded sequence in one pass and return their result
    records, in the order of ``specs``; ``progress``: a bar over the frames on stderr
    (drawn outside the timed calls, text ``label``).

    The pass reads each frame once for all trackers: a store frame's TDC histogram is
    read and decoded once, when a tracker that sees it is still running, and the same
    read-only array is handed to each of them; the read's seconds are the frame's
    ``io_s`` of each of those trackers (a tracker's ``prepare`` adds its own). Then each
    tracker's ``init`` / ``update`` is timed on its own (``time_s``), one after the other,
    frame by frame, as in a run of that tracker alone.

    Never raises because of a tracker: its exception (or an invalid state) ends its pass,
    recorded with ``status = "crashed"``; the others go on. A frame of the store that fails
    verification (a histogram read) raises :class:`sim.store.StoreError`.
    """
    runs = [_Run(spec, data) for spec in specs]
    for r in runs:
        r.start(data)
    n, f0 = data.n_frames, data.init_frame
    text = label or (f"track {runs[0].spec.name}" if len(runs) == 1 else f"track {len(runs)} trackers")
    with track(range(f0, n), label=text, total=n, completed=f0, enabled=progress) as todo:
        for i in todo:
            live = [r for r in runs if r.active]
            if not live:
                break
            frame, read_s = data.frames[i], 0.0
            shared = frame
            if any(r.reads_hist for r in live):
                t0 = time.perf_counter()
                shared = _in_memory(frame)  # StoreError propagates: the caller isolates the sequence
                read_s = time.perf_counter() - t0
            for r in live:
                if r.reads_hist:
                    r.step(i, shared, read_s, data)
                else:
                    r.step(i, frame, 0.0, data)
    return [r.record(data) for r in runs]


def track_sequence(spec: TrackerSpec, data: SequenceData, *, progress: bool = False) -> dict:
    """Run one tracker over one loaded sequence (one pass) and return the result record
    (:func:`track_sequences` with one tracker); ``progress``: a bar over the frames on
    stderr (drawn outside the timed calls).

    Never raises because of the tracker: an exception (or an invalid state) ends the pass
    and is recorded with ``status = "crashed"``. A frame of the store that fails
    verification (a histogram read lazily) raises :class:`sim.store.StoreError`.
    """
    return track_sequences([spec], data, progress=progress)[0]


def _store(fr: dict, i: int, st: tuple, dt: float, io: float, cpu: float) -> None:
    center, corners, size, lost, sc = st
    fr["center_px"][i] = None if center is None else center.tolist()
    fr["corners_px"][i] = None if corners is None else corners.tolist()
    fr["size_m"][i] = None if size is None else size.tolist()
    fr["lost"][i] = lost
    fr["score"][i] = sc
    fr["time_s"][i] = dt
    fr["cpu_s"][i] = cpu
    fr["io_s"][i] = io


def _software() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": sys.version.split()[0]}
    for pkg in ("gmapd-bench", "numpy", "shapely"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "absent"
    return out


# ------------------------------------------------------------------------ scoring

def prediction_arrays(rec: dict) -> dict[str, np.ndarray]:
    """Per-frame prediction arrays of a result record, NaN where nothing was reported.

    Returns ``center_px`` (N, 2), ``corners_px`` (N, 4, 2), ``size_m`` (N, 2),
    ``lost`` (N,) bool, ``score`` (N,), ``time_s`` (N,), ``io_s`` (N,) (NaN throughout for
    a result without I/O times: imported, or of format version 1).
    """
    fr = rec["frames"]
    n = len(fr["lost"])

    def stack(key, shp):
        out = np.full((n, *shp), np.nan)
        for i, v in enumerate(fr[key]):
            if v is not None:
                out[i] = np.asarray(v, dtype=float)
        return out

    lost = np.array([True if v is None else bool(v) for v in fr["lost"]])
    return {"center_px": stack("center_px", (2,)), "corners_px": stack("corners_px", (4, 2)),
            "size_m": stack("size_m", (2,)), "lost": lost,
            "score": np.array([np.nan if v is None else float(v) for v in fr["score"]]),
            "time_s": np.array([np.nan if v is None else float(v) for v in fr["time_s"]]),
            "io_s": np.array([np.nan if v is None else float(v) for v in fr.get("io_s", [None] * n)])}


def comparable(rec: dict, data: SequenceData, boxes: str = "rotated") -> dict[str, np.ndarray]:
    """Prediction and truth arrays of a result as they are compared under the box
    convention ``boxes`` (:data:`benchmarks.metrics.BOX_CONVENTIONS`).

    Returns :func:`prediction_arrays` plus ``true_center_px`` (N, 2) and
    ``true_corners_px`` (N, 4, 2): the sequence's truth box and its centre. Under
    ``axis-aligned`` both boxes become their bounding rectangles and the centres those
    rectangles' centres (a prediction without a box keeps its centre).
    """
    metrics.check_box_convention(boxes)
    p = prediction_arrays(rec)
    if len(p["lost"]) != data.n_frames:
        raise ValueError(f"result for {data.id!r} has {len(p['lost'])} frames, "
                         f"the sequence {data.n_frames}")
    p["true_center_px"], p["true_corners_px"] = data.center_px, data.corners_px
    if boxes == "axis-aligned":
        p["corners_px"] = metrics.axis_aligned(p["corners_px"])
        has = np.isfinite(p["corners_px"]).all(axis=(1, 2))
        p["center_px"] = np.where(has[:, None], box_centers(p["corners_px"]), p["center_px"])
        p["true_corners_px"] = metrics.axis_aligned(data.corners_px)
        p["true_center_px"] = box_centers(p["true_corners_px"])
    return p


def score(rec: dict, data: SequenceData, *, boxes: str = "rotated") -> dict:
    """:func:`benchmarks.metrics.summarise` of a result over its scored frames.

    Scored frames are ``rec["scored_from"] .. N - 1``; ``track_loss_frame`` is returned
    as an index into the whole sequence. When no frame was timed (an imported result
    without a time file) ``fps`` is NaN. The truth is the sequence's truth box
    (``data.truth``), compared under the box convention ``boxes`` (:func:`comparable`).
    Added: ``io_ms`` (mean I/O and decoding time per scored frame [ms], outside FPS; NaN
    when not recorded) and ``lock_range_m``.
    """
    p = comparable(rec, data, boxes)
    s = slice(int(rec["scored_from"]), data.n_frames)
    times = p["time_s"][s]
    timed = np.isfinite(times).any() and np.nansum(times) > 0
    out = metrics.summarise(
        pred_center_px=p["center_px"][s], pred_corners_px=p["corners_px"][s],
        pred_size_m=p["size_m"][s], lost=p["lost"][s], true_center_px=p["true_center_px"][s],
        true_corners_px=p["true_corners_px"][s], size_body_m=data.size_body_m[s],
        size_deployed_m=data.size_deployed_m[s], present=data.present[s],
        frame_time_s=times if timed else np.ones(len(times)))
    if not timed:
        out["fps"] = float("nan")
    io = p["io_s"][s]
    out["io_ms"] = float(np.nanmean(io) * 1e3) if np.isfinite(io).any() else float("nan")
    pres = data.present[s]
    pred = np.where(p["lost"][s][:, None], np.nan, p["center_px"][s])
    rng = np.asarray(data.attributes.get("range_m", np.full(data.n_frames, np.nan)), float)[s]
    out["lock_range_m"] = metrics.lock_range_m(
        metrics.center_location_error(pred[pres], p["true_center_px"][s][pres]), rng[pres])
    if out["track_loss_frame"] is not None:
        out["track_loss_frame"] = int(out["track_loss_frame"]) + s.start
    return out


# --------------------------------------------------------------------- result files

def result_path(results_dir, tracker_name: str, seq_id: str) -> Path:
    return Path(results_dir) / tracker_name / f"{seq_id}.json"


def jsonable(obj):
    """``obj`` with NaN/inf as None and numpy scalars/arrays as Python types (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    return obj


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_result(rec: dict, results_dir) -> Path:
    """Write the JSON record, its OTB text export (``0,0,0,0`` where nothing is reported),
    its state side file (exact centre, rotated box and size, :data:`benchmarks.importer.STATE_COLUMNS`)
    and its time file; returns the JSON path."""
    path = result_path(results_dir, rec["tracker"], rec["sequence"]["id"])
    xywh = result_boxes_xywh(rec, convention="otb")
    _atomic_write(path.with_suffix(".txt"), format_boxes(xywh, none="0,0,0,0"))
    _atomic_write(path.with_name(f"{path.stem}_state.txt"), format_states(rec))
    times = [("nan" if t is None else f"{t:.9f}") for t in rec["frames"]["time_s"]]
    _atomic_write(path.with_name(f"{path.stem}_time.txt"), "\n".join(times) + "\n")
    _atomic_write(path, json.dumps(jsonable(rec), allow_nan=False) + "\n")  # last: marks done
    return path


def read_result(path) -> dict:
    """Read a JSON result file; ValueError naming the file when it is not one."""
    path = Path(path)
    try:
        rec = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a readable result file: {exc}") from None
    if not isinstance(rec, dict) or rec.get("format") != FORMAT:
        raise ValueError(f"{path}: not a {FORMAT} file")
    if rec.get("format_version", 0) > FORMAT_VERSION:
        raise ValueError(f"{path}: result format {rec['format_version']} is newer than this software")
    return rec


# ------------------------------------------------------------------------ the cache

CODE_PACKAGES = ("tracker",)
"""Packages whose source is part of every tracker's code version (:func:`code_version`),
besides the tracker's own package."""

DEPENDENCIES = ("numpy", "scipy", "opencv-contrib-python-headless", "scikit-image")
"""Installed distributions whose versions are part of every tracker's code version."""


def _module_file(name: str) -> str | None:
    import importlib.util

    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    return spec.origin if spec is not None and spec.origin and spec.origin.endswith(".py") else None


def _imports(tree, module: str, is_package: bool) -> set[str]:
    """Module names a parsed module imports (absolute; ``from X import y`` gives
    ``X.y`` when that is a module, else ``X``)."""
    import ast
    import importlib.util

    package = module if is_package else module.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            try:
                base = importlib.util.resolve_name("." * node.level + (node.module or ""), package) \
                    if node.level else (node.module or "")
            except (ImportError, ValueError):
                continue
            subs = [f"{base}.{a.name}" for a in node.names if _module_file(f"{base}.{a.name}")]
            out.update(subs or [base])
    return out


def code_version(cls) -> str | None:
    """SHA-256 (hex) of a tracker class's code: the source of its module and of every
    module of its own package and of :data:`CODE_PACKAGES` that it imports, transitively
    (files read, not run), with the versions of :data:`DEPENDENCIES` and Python's. A
    change to any of them gives another version, and the cache runs the tracker again.
    None when the class has no source file (never cached)."""
    import ast
    from importlib.metadata import PackageNotFoundError, version

    start = getattr(cls, "__module__", None)
    if not start or _module_file(start) is None:
        return None
    roots = {start.split(".")[0], *CODE_PACKAGES}
    seen: dict[str, str] = {}
    todo = [start]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        f = _module_file(name)
        if f is None:
            continue
        src = Path(f).read_bytes()
        seen[name] = hashlib.sha256(src).hexdigest()
        try:
            tree = ast.parse(src)
        except SyntaxError:
            continue
        todo.extend(m for m in _imports(tree, name, f.endswith("__init__.py"))
                    if m.split(".")[0] in roots and m not in seen)
    deps = {"python": sys.version.split()[0]}
    for d in DEPENDENCIES:
        try:
            deps[d] = version(d)
        except PackageNotFoundError:
            deps[d] = "absent"
    blob = json.dumps({"class": f"{start}.{cls.__qualname__}", "modules": seen, "deps": deps}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def _spec_facts(spec: TrackerSpec) -> tuple[str | None, bool]:
    """(:func:`code_version` of the class ``spec.factory`` builds, whether it reads the
    histogram), the tracker built once to see them; (None, False) when that fails: a
    tracker that cannot be built is never cached (its run records the failure)."""
    try:
        obj = spec.factory()
    except Exception:  # noqa: BLE001
        return None, False
    return code_version(type(obj)), "histogram" in [str(v) for v in getattr(obj, "sees", ())]


def cache_fields(spec: TrackerSpec, code: str | None, data: SequenceData) -> dict | None:
    """What a cached result must match to be reused: result format, tracker name, its
    parameters, its code version, the store's content, the frame count, the truth box
    and designation; None when something is unknown (never cached)."""
    if code is None or not data.content_sha256:
        return None
    return {"format_version": FORMAT_VERSION, "tracker": spec.name, "params": _params_hash(spec.params),
            "code": code, "store_sha256": data.content_sha256, "n_frames": data.n_frames,
            "truth": data.truth, "designated": bool(data.designated)}


def cache_key(fields: dict | None) -> str | None:
    """SHA-256 (hex) of :func:`cache_fields`, or None."""
    if fields is None:
        return None
    return hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()


def record_sha256(rec: dict) -> str:
    """SHA-256 (hex) of a result record as written (strict JSON, keys sorted), its
    ``cache`` seal left out."""
    body = {k: v for k, v in rec.items() if k != "cache"}
    return hashlib.sha256(json.dumps(jsonable(body), sort_keys=True, allow_nan=False).encode()).hexdigest()


def seal(rec: dict, fields: dict | None) -> dict:
    """Add the ``cache`` seal to a finished record: its key (:func:`cache_key`), the
    fields behind it, and the record's own hash (:func:`record_sha256`); returns ``rec``."""
    rec.pop("cache", None)
    rec["cache"] = {"key": cache_key(fields), "fields": fields, "record_sha256": record_sha256(rec)}
    return rec


def cached_result(path, key: str | None) -> tuple[dict | None, str]:
    """A result that may be reused instead of running the pair, and why (not).

    Reused only when the file reads, is ``ok``, of this format, carries ``key`` and its
    record hashes to its seal; a mismatch (store re-simulated, tracker or its parameters
    changed, another truth box) or a corrupt entry returns ``(None, why)``: run again.
    """
    if key is None:
        return None, "not cacheable"
    try:
        rec = read_result(path)
    except FileNotFoundError:
        return None, "no entry"
    except ValueError:
        return None, "corrupt entry"
    c = rec.get("cache")
    if rec.get("format_version") != FORMAT_VERSION or not isinstance(c, dict):
        return None, "entry of an older format"
    if c.get("key") != key:
        return None, "entry for another store, tracker version or truth"
    if c.get("record_sha256") != record_sha256(rec):
        return None, "corrupt entry (its hash does not match)"
    if rec.get("status") != "ok":
        return None, "crashed earlier"
    return rec, "cached"


def cache_path(cache_dir, tracker_name: str, seq_id: str, key: str) -> Path:
    """A cache entry in a cache directory shared between outputs: content addressed."""
    return Path(cache_dir) / tracker_name / f"{seq_id}-{key[:20]}.json"


@dataclass
class RunLog:
    """What :func:`evaluate` did: pairs (tracker, sequence id) run, skipped and crashed."""

    ran: list[tuple[str, str]] = field(default_factory=list)
    skipped: list[tuple[str, str]] = field(default_factory=list)
    crashed: list[tuple[str, str]] = field(default_factory=list)
    results: list[dict] = field(default_factory=list)
    unreadable: list[tuple[str, str]] = field(default_factory=list)
    """(sequence id, why): stores that failed verification, left out of the leaderboard."""
    sequences: list = field(default_factory=list)
    """The sequences scored (those not unreadable), in order, their images released."""


def usable_cores() -> int:
    """CPU cores this process may run on (its affinity), at least 1."""
    try:
        return max(len(os.sched_getaffinity(0)), 1)
    except AttributeError:  # pragma: no cover - not Linux
        return max(os.cpu_count() or 1, 1)


def check_jobs(jobs) -> int:
    """``jobs`` as a positive int (None: :func:`usable_cores`); ValueError otherwise."""
    if jobs is None:
        return usable_cores()
    if isinstance(jobs, bool) or not isinstance(jobs, (int, np.integer)) or jobs < 1:
        raise ValueError(f"jobs: must be a whole number >= 1, got {jobs!r}")
    return int(jobs)


_WORKER: dict = {}


def _worker_init(specs) -> None:
    """In a worker process (forked: ``specs`` are inherited, not pickled). The parent's
    signal handlers are not the worker's: the pool ends its workers with SIGTERM, and
    Ctrl-C is the parent's to handle (it ends the pool)."""
    import signal

    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _WORKER.clear()
    _WORKER["specs"] = specs


def _worker_run(unit):
    """One work unit in a worker: the trackers ``tis`` on one sequence, in one pass. The
    worker keeps the last sequence it read, so the trackers of one sequence that it runs
    one after the other read it once."""
    u, path, seq_id, truth, tis = unit
    key = (str(path), seq_id, truth)
    held = _WORKER.get("data")
    try:
        if held is None or held[0] != key:
            _WORKER["data"] = None
            _WORKER["data"] = held = (key, load_sequence(path, seq_id=seq_id, truth=truth))
        return u, [r for r in track_sequences([_WORKER["specs"][t] for t in tis], held[1])], None
    except StoreError as exc:
        return u, None, str(exc)


def _units(todo: dict[int, list[int]], sees, n_frames) -> list[tuple[int, list[int]]]:
    """Work units for the workers, sequence by sequence, the longest sequences first (the
    last units handed out are then short: less time with a worker idle at the end): each
    tracker alone, but the trackers that read the histogram together (one read of it for
    all of them)."""
    out = []
    for si in sorted(todo, key=lambda i: -n_frames[i]):
        tis = todo[si]
        hist = [t for t in tis if sees[t]]
        if hist:
            out.append((si, hist))
        out.extend((si, [t]) for t in tis if not sees[t])
    return out


def evaluate(sequences: Iterable[SequenceData], trackers, results_dir, *, force: bool = False,
             progress: bool = False, log: RunLog | None = None, jobs: int | None = 1,
             cache_dir=None) -> RunLog:
    """Run every tracker on every sequence, writing one result file per pair.

    Parameters
    ----------
    sequences : iterable of SequenceData (see :func:`load_sequence`; loaded without
        ``images`` they are read where a tracker must run)
    trackers : anything :func:`resolve_trackers` accepts
    results_dir : directory of the result files (``OUT/results``)
    force : run every pair, whatever the cache holds
    progress : one line per pair on stderr
    jobs : worker processes (None: :func:`usable_cores`); 1 runs in this process, one
        pass per sequence for all its trackers (:func:`track_sequences`). With more, each
        (sequence, tracker) pair is a unit of work (the trackers that read the histogram
        together), handed out in order to forked workers; a worker reads a sequence once
        for the trackers it runs on it. Results are the same whatever ``jobs`` (only the
        times differ).
    cache_dir : a cache directory shared between outputs (content-addressed entries,
        :func:`cache_path`); default None: the result files in ``results_dir`` are the cache.

    The cache: a pair is not run when a result sealed with the same :func:`cache_key`
    (tracker name, parameters, code version; store content; truth box) is found and
    hashes to its seal (:func:`cached_result`); anything else (no entry, a mismatch, a
    corrupt or crashed entry) runs the pair.

    Returns
    -------
    RunLog
        Pairs run, skipped (from the cache) and crashed, every result record, and the
        sequences whose stores failed verification (``unreadable``, their results left out).
    """
    jobs = check_jobs(jobs)
    specs = resolve_trackers(trackers)
    log = log or RunLog()
    seqs = list(sequences)
    facts = [_spec_facts(s) for s in specs]
    codes = [c for c, _ in facts]
    done: dict[tuple[int, int], dict] = {}
    keys: dict[tuple[int, int], dict | None] = {}
    todo: dict[int, list[int]] = {}
    for si, data in enumerate(seqs):
        for ti, spec in enumerate(specs):
            fields = keys[si, ti] = cache_fields(spec, codes[ti], data)
            key = cache_key(fields)
            path = (cache_path(cache_dir, spec.name, data.id, key) if cache_dir is not None and key
                    else result_path(results_dir, spec.name, data.id))
            rec, why = (None, "forced") if force else cached_result(path, key)
            if rec is None:
                todo.setdefault(si, []).append(ti)
                if progress and why not in ("no entry", "forced"):
                    print(f"bench: {spec.name} on {data.id}: {why}, run again", file=sys.stderr)
                continue
            if progress:
                print(f"bench: {spec.name} on {data.id}: cached, not run", file=sys.stderr)
            done[si, ti] = rec
            if cache_dir is not None:  # the output gets its own copy
                dest = result_path(results_dir, spec.name, data.id)
                if cached_result(dest, key)[0] is None:
                    write_result(rec, results_dir)
    bad: dict[int, str] = {}
    n_pairs, k = sum(len(v) for v in todo.values()), 0

    def finish(si: int, recs: list[dict], note: str) -> None:
        nonlocal k
        data = seqs[si]
        for rec in recs:
            ti = next(t for t, s in enumerate(specs) if s.name == rec["tracker"])
            seal(rec, keys[si, ti])
            write_result(rec, results_dir)
            if cache_dir is not None and rec["cache"]["key"] and rec["status"] == "ok":
                _atomic_write(cache_path(cache_dir, rec["tracker"], data.id, rec["cache"]["key"]),
                              json.dumps(jsonable(rec), allow_nan=False) + "\n")
            done[si, ti] = rec
            k += 1
            if progress:
                what = (f"CRASHED at frame {rec['error']['frame']}: {rec['error']['type']}: "
                        f"{rec['error']['message']}" if rec["status"] == "crashed"
                        else f"AO {rec['summary']['average_overlap']:.3f}")
                own = sum(t for t in rec["frames"]["time_s"] if t is not None)
                print(f"bench: [{k}/{n_pairs}] {rec['tracker']} on {data.id}: {what} "
                      f"({own:.2f} s its own, {note})", file=sys.stderr)

    def unreadable(si: int, msg: str) -> None:
        bad.setdefault(si, msg)
        if progress:
            print(f"bench: {seqs[si].id}: left out, the store fails verification: {msg}", file=sys.stderr)

    if jobs == 1 or n_pairs <= 1:
        for si, tis in todo.items():
            data = seqs[si]
            t0 = time.perf_counter()
            try:
                full = data if data.frames else load_sequence(data.path, seq_id=data.id, truth=data.truth)
                recs = track_sequences([specs[t] for t in tis], full)  # one pass: each frame read once
            except StoreError as exc:  # a corrupt store: isolate the sequence, rank the others
                unreadable(si, str(exc))
                continue
            finish(si, recs, f"in a {time.perf_counter() - t0:.1f} s pass of {len(tis)} tracker(s)")
            del full
    else:
        import multiprocessing

        units = _units(todo, [h for _, h in facts], [d.n_frames for d in seqs])
        work = [(u, seqs[si].path, seqs[si].id, seqs[si].truth, tis) for u, (si, tis) in enumerate(units)]
        start = time.perf_counter()
        # one thread per tracker (OpenCV's pool set to 1), so that workers side by side do
        # not share cores; set here, before the fork: a forked child that tore down the
        # pool it inherited would wait forever on threads it does not have
        cv2 = sys.modules.get("cv2")
        threads = cv2.getNumThreads() if cv2 is not None else None
        try:
            if cv2 is not None:
                cv2.setNumThreads(1)
            with multiprocessing.get_context("fork").Pool(min(jobs, len(units)), _worker_init, (specs,)) as pool:
                for u, recs, err in pool.imap_unordered(_worker_run, work):
                    si = units[u][0]
                    if err is not None:
                        unreadable(si, err)
                    elif si not in bad:
                        finish(si, recs, f"{time.perf_counter() - start:.0f} s into {jobs} workers")
        finally:
            if cv2 is not None:
                cv2.setNumThreads(threads)
    for si, data in enumerate(seqs):  # the log in the order of the sequences and trackers
        if si in bad:
            log.unreadable.append((data.id, bad[si]))
            continue
        ran = set(todo.get(si, []))
        for ti, spec in enumerate(specs):
            rec, pair = done[si, ti], (spec.name, data.id)
            log.results.append(rec)
            if ti not in ran:
                log.skipped.append(pair)
                continue
            log.ran.append(pair)
            if rec["status"] == "crashed":
                log.crashed.append(pair)
        log.sequences.append(data)
    return log

