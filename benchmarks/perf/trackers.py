"""Tracker speed: microseconds per 64 x 64 frame, single thread.

``run()`` times every registered tracker on the same drawn sequence (a 12 x 8 px
ellipse moving ~1 px/frame with Poisson noise, :func:`tracker.synthetic.moving_target_frames`):
``init`` on the first frame, then ``update`` on each of the others, the whole sequence
``repeats`` times; a tracker's figure is the best (smallest) repeat's mean time per
``update``, which is the least disturbed by other processes. OpenCV runs on one thread
(``cv2.setNumThreads(1)``).

``summary(rows)`` adds what the paper claims (Sec. 4.3: its method "has the least
computational burden"): the improved-meanshift / camshift-kalman time ratio and whether
improved-meanshift is the fastest here. Goal: improved-meanshift >= 2000 frames/s.

``stored_rows()`` times them on frames the simulator made (a short ``elf4_hover_100m``
store, or a store given): every frame read once into memory (its TDC histogram decoded,
the harness's I/O, timed apart), then each tracker's ``update`` on those in-memory frames,
best of ``repeats`` passes, wall and CPU time (``time.process_time``). Only there does
``range-gated`` use its histogram (the drawn frames above have none: it runs its
intensity-only fallback). Each row also gives ``with_read_ms``: the tracker's time plus
the frame's read for a tracker that reads the histogram, which is what the harness timed
as a tracker's time before issue 16 (the lazy read inside the timed call). ``goals(rows)``
gives the issue's rows (:mod:`benchmarks.perf.goals`): range-gated <= 2 ms and
improved-meanshift <= 0.3 ms per frame.

The rows of the trackers that read the histogram also give what bounds range-gated's time
from below on the same frames (``one_pass_ms``, ``float64_ms``): one pass over every bin
(:func:`tracker.range_gated.gating.bin_totals`; the sum check and the background profile
need it: 1.6 M bins per 64 x 64 x 400 frame), and the histogram's float64 conversion for
comparison. :data:`SESSION5` quotes range-gated's time before and after the bit-identical
speed-ups of session 5, measured side by side (old and new code in one process,
interleaved passes); the old code is not kept in the tree, so ``goals()`` cites it rather
than measuring it.

``profile_text()`` is a pyinstrument profile of a tracker's steady-state updates (the
closing note's profile; needs the ``perf`` extra).

``side_by_side(old_tracker_package(COMMIT, dir), frames)`` times the tracker package of a
git commit against the current one on the same frames, interleaved (``--against COMMIT``):
how :data:`SESSION5` was measured.

Run ``python -m benchmarks.perf.trackers [--store PATH] [--scene NAME ...] [--profile]
[--against COMMIT]`` for the tables.
"""
from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

import sim
import tracker
from benchmarks.harness import _in_memory, load_sequence
from sim import catalog
from tracker import synthetic
from tracker.range_gated.gating import bin_totals

__all__ = ["run", "stored_rows", "profile_text", "old_tracker_package", "side_by_side", "goals", "summary", "format_table", "format_stored",
           "main", "GOAL_FPS", "SESSION5"]

GOAL_FPS = 2000.0
SESSION5 = {
    "commit": "20e5642",
    "load": 4.8,
    "range-gated": {"elf4_hover_100m": (7.12, 4.86), "elf4_long_range_oracle_gate": (19.61, 14.08)},
}
"""range-gated's own CPU ms per frame (before, after) over the bit-identical speed-ups of
session 5: the old code (``commit``) and the new in one process, interleaved passes, best
of 7, on 40-frame stores of each scene (seed 0; the long-range one searches every frame:
no lock), on the shared 2-core machine at load average ``load`` (CPU-time ratios over
runs at load 3 to 6 during the session: 1.3x to 1.6x at hover, 1.05x to 1.5x at long
range). Filled in by hand from that measurement: the
old code is not kept. improved-meanshift was not changed in session 5."""
IFOV_DEG = 1.8 / 64
"""Pixel field of view of the drawn frames [deg]: the paper's 1.8 deg over 64 pixels."""


def _sequence(n_frames: int, seed: int):
    seq = synthetic.moving_target_frames(n_frames, np.random.default_rng(seed), ifov_deg=IFOV_DEG)
    first = seq[0]
    box = synthetic.outline(first.center, first.size, first.angle_deg, kind="rectangle")
    return [m.frame for m in seq], box


def run(*, n_frames: int = 200, repeats: int = 5, seed: int = 0,
        names: list[str] | None = None) -> list[dict]:
    """Time the trackers; one row per tracker.

    Returns
    -------
    list of dict
        ``tracker``, ``us_per_frame`` (wall clock, best repeat), ``cpu_us_per_frame``
        (process CPU time of that repeat: less disturbed on a shared machine),
        ``frames_per_s``, ``n_frames``, ``repeats``, ``lost_frames`` (of the last repeat,
        a check that it tracked).
    """
    cv2.setNumThreads(1)
    frames, box = _sequence(n_frames, seed)
    out = []
    for name in names or tracker.names():
        best, best_cpu, lost = np.inf, np.inf, 0
        for _ in range(repeats):
            t = tracker.create(name)
            t.init(frames[0], box=box)
            lost = 0
            c0, t0 = time.process_time(), time.perf_counter()
            for f in frames[1:]:
                lost += t.update(f).lost
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            if wall < best:
                best, best_cpu = wall, cpu
        n = len(frames) - 1
        out.append({"tracker": name, "us_per_frame": best / n * 1e6,
                    "cpu_us_per_frame": best_cpu / n * 1e6, "frames_per_s": n / best,
                    "n_frames": n_frames, "repeats": repeats, "lost_frames": int(lost)})
    return out


def _in_memory_frames(store):
    """The store's frames with their histograms read and decoded (the harness's read, once
    per frame) and the seconds of that read per frame (wall, CPU)."""
    data = load_sequence(store)
    c0, t0 = time.process_time(), time.perf_counter()
    frames = [_in_memory(f) for f in data.frames]
    n = len(frames)
    return data, frames, (time.perf_counter() - t0) / n, (time.process_time() - c0) / n


def stored_rows(store=None, *, scene: str = "elf4_hover_100m", n_frames: int = 40, repeats: int = 3,
                names: list[str] | None = None) -> list[dict]:
    """Time the trackers on a simulated store's frames, in memory; one row per tracker.

    Parameters
    ----------
    store : path, optional
        A sequence store; default: ``scene`` simulated for ``n_frames`` frames (seed 0)
        into a temporary directory.
    repeats : int
        Passes per tracker (a fresh tracker each, ``init`` on the first frame); the figures
        are of the pass with the least wall time.
    names : trackers (default every registered one).

    Returns
    -------
    list of dict
        ``tracker``, ``scene``, ``frames`` (updates timed per pass), ``ms_per_frame``
        (wall), ``cpu_ms_per_frame``, ``read_ms_per_frame`` / ``read_cpu_ms_per_frame``
        (the frame's histogram read and decode, the harness's I/O), ``with_read_ms``
        (``ms_per_frame`` plus the read for a tracker that sees the histogram, else
        ``ms_per_frame``), ``sees_histogram``, ``lost_frames`` (of the last pass); for a
        tracker that reads the histogram also ``one_pass_ms``, ``float64_ms``, ``bins``,
        ``dtype`` (:func:`_floor`).
    """
    import tempfile
    from pathlib import Path

    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp:
        if store is None:
            store = Path(tmp) / scene
            sim.simulate(catalog.load(scene), out=store, frames=n_frames, seed=0, progress=False)
        data, frames, read_s, read_cpu_s = _in_memory_frames(store)
    f0 = data.init_frame
    floor = _floor(frames, repeats)
    out = []
    for name in names or tracker.names():
        best = (np.inf, np.inf)
        lost = 0
        sees_h = False
        for _ in range(repeats):
            t = tracker.create(name)
            sees_h = "histogram" in getattr(t, "sees", ())
            prep = getattr(t, "prepare", None)
            xs = [prep(f) for f in frames] if prep is not None else frames  # the harness prepares outside the timing
            if t.needs_box:
                t.init(xs[f0], box=data.corners_px[f0].copy())
            else:
                t.init(xs[f0])
            lost = 0
            c0, t0 = time.process_time(), time.perf_counter()
            for x in xs[f0 + 1:]:
                lost += t.update(x).lost
            best = min(best, (time.perf_counter() - t0, time.process_time() - c0))
        n = len(frames) - f0 - 1
        ms, cpu = 1e3 * best[0] / n, 1e3 * best[1] / n
        out.append({"tracker": name, "scene": data.scenario, "frames": n, "ms_per_frame": ms,
                    "cpu_ms_per_frame": cpu, "read_ms_per_frame": 1e3 * read_s,
                    "read_cpu_ms_per_frame": 1e3 * read_cpu_s,
                    "with_read_ms": ms + (1e3 * read_s if sees_h else 0.0), "sees_histogram": sees_h,
                    "repeats": repeats, "lost_frames": int(lost), **(floor if sees_h else {})})
    return out


def goals(rows: list[dict]) -> dict[str, dict]:
    """The issue's tracker rows (:data:`benchmarks.perf.goals.GOALS`) from
    :func:`stored_rows` rows: own time per frame in memory, wall with CPU beside it;
    range-gated's "before" is its time with the frame's read, as the harness timed it."""
    by = {r["tracker"]: r for r in rows if "ms_per_frame" in r}
    out = {}
    if "range-gated" in by:
        r = by["range-gated"]
        out["tracker_range_gated_ms"] = {
            "after": r["ms_per_frame"], "cpu": r["cpu_ms_per_frame"], "before": r["with_read_ms"],
            "detail": f"{r['scene']}, {r['frames']} frames in memory, best of {r['repeats']}; before = with the "
                      f"frame's histogram read ({r['read_ms_per_frame']:.1f} ms wall, "
                      f"{r['read_cpu_ms_per_frame']:.1f} ms CPU), as the harness timed it"}
    if "improved-meanshift" in by:
        r = by["improved-meanshift"]
        out["tracker_improved_meanshift_ms"] = {
            "after": r["ms_per_frame"], "cpu": r["cpu_ms_per_frame"],
            "detail": f"{r['scene']}, {r['frames']} frames in memory, best of {r['repeats']}; floor of its "
                      f"structure: ~240 numpy/OpenCV calls and ~120 Python calls per frame at ~1-2 us each"}
    if "tracker_range_gated_ms" in out:
        floor = by["range-gated"] if "one_pass_ms" in by["range-gated"] else None
        q = SESSION5["range-gated"]
        note = "; ".join(f"{k} {b:.2f} -> {a:.2f}" for k, (b, a) in q.items())
        out["tracker_range_gated_ms"]["detail"] += (f"; session 5 (quoted, CPU ms, side by side at load "
                                                    f"{SESSION5['load']}): {note}")
        if floor is not None:
            out["tracker_range_gated_ms"]["detail"] += (
                f"; floor: one pass over the {floor['bins'] / 1e6:.1f} M histogram bins {floor['one_pass_ms']:.2f} ms, "
                f"its float64 conversion {floor['float64_ms']:.2f} ms; the rest is the float64 sums of the range "
                f"search and gated maps over the aperture's (pixels, bins), kept in their order (bit-identical outputs)")
    return out


def _floor(frames, repeats: int) -> dict:
    """What one frame's histogram costs at least: CPU ms per frame of one pass over every
    bin (:func:`tracker.range_gated.gating.bin_totals`, which the range-gated tracker's
    sum check and background profile need) and of the histogram's float64 conversion
    (for comparison), best of ``repeats``; ``bins`` per frame and their ``dtype``."""
    hs = [np.asarray(f.histogram) for f in frames if f.histogram is not None]
    if not hs:
        return {}

    def best(fn):
        t = np.inf
        for _ in range(repeats):
            c0 = time.process_time()
            for h in hs:
                fn(h)
            t = min(t, (time.process_time() - c0) / len(hs))
        return 1e3 * t

    return {"one_pass_ms": best(lambda h: bin_totals(h.reshape(-1, h.shape[-1]))),
            "float64_ms": best(lambda h: h.astype(np.float64)), "bins": int(hs[0].size), "dtype": str(hs[0].dtype)}


def profile_text(store=None, name: str = "range-gated", *, scene: str = "elf4_hover_100m", n_frames: int = 40,
                 passes: int = 3, interval_s: float = 0.0005) -> str:
    """A pyinstrument profile (text) of ``passes`` runs of ``name``'s updates over a store's
    frames in memory (``init`` outside it), the histogram reads done before."""
    import tempfile
    from pathlib import Path

    from pyinstrument import Profiler

    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp:
        if store is None:
            store = Path(tmp) / scene
            sim.simulate(catalog.load(scene), out=store, frames=n_frames, seed=0, progress=False)
        data, frames, _, _ = _in_memory_frames(store)
    f0 = data.init_frame
    prof = Profiler(interval=interval_s)
    for _ in range(passes):
        t = tracker.create(name)
        t.init(frames[f0], box=data.corners_px[f0].copy()) if t.needs_box else t.init(frames[f0])
        prof.start()
        for x in frames[f0 + 1:]:
            t.update(x)
        prof.stop()
    return prof.output_text(unicode=False, color=False)


def format_stored(rows: list[dict]) -> str:
    """:func:`stored_rows` as a text table, fastest first."""
    lines = [f"{'tracker':<20} {'ms/frame':>9} {'cpu ms':>8} {'+ read ms':>9} {'lost':>5}"]
    for r in sorted(rows, key=lambda r: r["ms_per_frame"]):
        lines.append(f"{r['tracker']:<20} {r['ms_per_frame']:>9.3f} {r['cpu_ms_per_frame']:>8.3f} "
                     f"{r['with_read_ms']:>9.3f} {r['lost_frames']:>5d}")
    if rows:
        lines.append(f"histogram read and decode per frame: {rows[0]['read_ms_per_frame']:.2f} ms wall, "
                     f"{rows[0]['read_cpu_ms_per_frame']:.2f} ms CPU")
    return "\n".join(lines)


def summary(table: list[dict]) -> dict:
    """Ratio improved-meanshift / camshift-kalman (time per frame), the fastest tracker,
    whether the paper's claim (improved-meanshift the lightest) holds, and the goal."""
    by = {r["tracker"]: r for r in table}
    fastest = min(table, key=lambda r: r["us_per_frame"])["tracker"]
    out = {"fastest": fastest, "paper_claim_lightest_holds": fastest == "improved-meanshift"}
    if "improved-meanshift" in by:
        out["improved_fps"] = by["improved-meanshift"]["frames_per_s"]
        out["improved_meets_goal"] = out["improved_fps"] >= GOAL_FPS
        if "camshift-kalman" in by:
            out["improved_over_camshift_kalman"] = (by["improved-meanshift"]["us_per_frame"]
                                                    / by["camshift-kalman"]["us_per_frame"])
    return out


def format_table(table: list[dict]) -> str:
    """The rows as a text table, fastest first, with the :func:`summary` lines."""
    lines = [f"{'tracker':<20} {'us/frame':>10} {'cpu us':>8} {'frames/s':>10} {'lost':>6}"]
    for r in sorted(table, key=lambda r: r["us_per_frame"]):
        lines.append(f"{r['tracker']:<20} {r['us_per_frame']:>10.1f} {r['cpu_us_per_frame']:>8.1f} "
                     f"{r['frames_per_s']:>10.0f} {r['lost_frames']:>6d}")
    s = summary(table)
    if "improved_over_camshift_kalman" in s:
        lines.append(f"improved-meanshift / camshift-kalman time ratio: "
                     f"{s['improved_over_camshift_kalman']:.2f}")
    lines.append(f"fastest: {s['fastest']} (paper's claim that improved-meanshift is the lightest: "
                 f"{'holds' if s['paper_claim_lightest_holds'] else 'does not hold'} here)")
    if "improved_fps" in s:
        lines.append(f"improved-meanshift: {s['improved_fps']:.0f} frames/s "
                     f"(goal {GOAL_FPS:.0f}: {'met' if s['improved_meets_goal'] else 'not met'})")
    return "\n".join(lines)


def old_tracker_package(commit: str, into):
    """The ``tracker`` package of git ``commit`` of this checkout, extracted under ``into``
    (a directory) as the package ``tracker_at_<commit>`` and imported: the old code for a
    side-by-side timing (the package uses relative imports only, so it runs beside the
    current one, with its own registry). Raises ``RuntimeError`` when git cannot give it."""
    import importlib
    import io
    import subprocess
    import sys
    import tarfile
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    r = subprocess.run(["git", "-C", str(root), "archive", "--format=tar", commit, "tracker"],
                       capture_output=True)
    if r.returncode != 0:
        raise RuntimeError(f"--against: git archive {commit} tracker failed: {r.stderr.decode().strip()}")
    name = "tracker_at_" + "".join(ch if ch.isalnum() else "_" for ch in commit)
    dest = Path(into) / name
    with tarfile.open(fileobj=io.BytesIO(r.stdout)) as tf:
        tf.extractall(into, filter="data")
    (Path(into) / "tracker").rename(dest)
    sys.path.insert(0, str(into))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(into))


def side_by_side(old, frames, *, names=("range-gated",), repeats: int = 5, init_box=None, label: str = "") -> list[dict]:
    """Own time per ``update`` of each tracker in ``names``, old package ``old``
    (:func:`old_tracker_package`) against the current one, on the same in-memory
    ``frames`` in one process: passes interleaved (old, new, new, old, ...), best of
    ``repeats`` each. Rows: ``tracker``, ``frames``, ``label``, ``before_ms`` /
    ``after_ms`` (wall), ``before_cpu_ms`` / ``after_cpu_ms`` (process CPU) and
    ``cpu_ratio`` (before / after)."""
    import os

    cv2.setNumThreads(1)
    out = []
    for name in names:
        best = {"old": (np.inf, np.inf), "new": (np.inf, np.inf)}
        for r in range(repeats):
            order = (("old", old), ("new", tracker)) if r % 2 == 0 else (("new", tracker), ("old", old))
            for tag, mod in order:
                t = mod.create(name)
                t.init(frames[0], box=init_box) if t.needs_box else t.init(frames[0])
                c0, t0 = time.process_time(), time.perf_counter()
                for x in frames[1:]:
                    t.update(x)
                best[tag] = min(best[tag], (time.perf_counter() - t0, time.process_time() - c0))
        n = len(frames) - 1
        (bw, bc), (aw, ac) = best["old"], best["new"]
        out.append({"tracker": name, "frames": n, "label": label, "before_ms": 1e3 * bw / n, "after_ms": 1e3 * aw / n,
                    "before_cpu_ms": 1e3 * bc / n, "after_cpu_ms": 1e3 * ac / n, "cpu_ratio": bc / ac,
                    "load": os.getloadavg()[0], "repeats": repeats})
    return out


def _print_side_by_side(a, scene) -> None:
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        store = a.store
        if store is None:
            store = Path(tmp) / "store"
            sim.simulate(catalog.load(scene), out=store, frames=a.stored_frames, seed=0, progress=False)
        data, frames, _, _ = _in_memory_frames(store)
        old = old_tracker_package(a.against, Path(tmp))
        rows = side_by_side(old, frames[data.init_frame:], names=("range-gated", "improved-meanshift"),
                            repeats=a.repeats, init_box=data.corners_px[data.init_frame].copy(),
                            label=str(data.scenario))
    print(f"side by side with {a.against} ({rows[0]['label']}, {rows[0]['frames']} updates, best of {a.repeats}, "
          f"interleaved):")
    for r in rows:
        print(f"  {r['tracker']:<20} before {r['before_ms']:7.3f} ms wall {r['before_cpu_ms']:7.3f} CPU | after "
              f"{r['after_ms']:7.3f} wall {r['after_cpu_ms']:7.3f} CPU | CPU ratio {r['cpu_ratio']:.2f}x "
              f"(load {r['load']:.2f})")


def main(argv: list[str] | None = None) -> None:
    import os

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--store", default=None, help="time on this store's frames (default: a short simulation of --scene)")
    ap.add_argument("--scene", action="append", default=None,
                    help="scene(s) simulated for the in-memory rows (default elf4_hover_100m; "
                         "elf4_long_range_oracle_gate: range-gated's search without a lock)")
    ap.add_argument("--stored-frames", type=int, default=40)
    ap.add_argument("--profile", action="store_true", help="also a pyinstrument profile of range-gated's updates")
    ap.add_argument("--against", metavar="COMMIT", default=None,
                    help="also range-gated and improved-meanshift side by side with the tracker package of this git "
                         "commit (e.g. 20e5642, before session 5's speed-ups) on the same in-memory frames")
    a = ap.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.2f}; {a.frames} drawn frames of 64 x 64 px, best of {a.repeats}, "
          f"cv2 threads: 1")
    print(format_table(run(n_frames=a.frames, repeats=a.repeats, seed=a.seed)))
    for scene in ([None] if a.store else (a.scene or ["elf4_hover_100m"])):
        label = a.store or f"{scene}, {a.stored_frames} frames"
        print(f"\nsimulated frames in memory ({label}), best of {a.repeats}")
        rows = stored_rows(a.store, scene=scene or "elf4_hover_100m", n_frames=a.stored_frames, repeats=a.repeats)
        print(format_stored(rows))
        for r in [r for r in rows if "one_pass_ms" in r][:1]:
            print(f"floor: one pass over the {r['bins']} {r['dtype']} histogram bins {r['one_pass_ms']:.3f} ms CPU "
                  f"per frame (their float64 conversion {r['float64_ms']:.3f} ms)")
        if a.profile:
            print(profile_text(a.store, scene=scene or "elf4_hover_100m", n_frames=a.stored_frames))
        if a.against:
            _print_side_by_side(a, scene)
    print(f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
