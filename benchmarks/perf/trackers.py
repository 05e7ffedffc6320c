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

Run ``python -m benchmarks.perf.trackers [--store PATH]`` for the tables.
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

__all__ = ["run", "stored_rows", "goals", "summary", "format_table", "format_stored", "main", "GOAL_FPS"]

GOAL_FPS = 2000.0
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
        ``ms_per_frame``), ``sees_histogram``, ``lost_frames`` (of the last pass).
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
                    "repeats": repeats, "lost_frames": int(lost)})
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
            "detail": f"{r['scene']}, {r['frames']} frames in memory, best of {r['repeats']}"}
    return out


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


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--store", default=None, help="time on this store's frames (default: a short elf4_hover_100m)")
    ap.add_argument("--stored-frames", type=int, default=40)
    a = ap.parse_args(argv)
    print(f"{a.frames} drawn frames of 64 x 64 px, best of {a.repeats}, cv2 threads: 1")
    print(format_table(run(n_frames=a.frames, repeats=a.repeats, seed=a.seed)))
    print(f"\nsimulated frames in memory ({a.store or f'elf4_hover_100m, {a.stored_frames} frames'}), "
          f"best of {a.repeats}")
    print(format_stored(stored_rows(a.store, n_frames=a.stored_frames, repeats=a.repeats)))


if __name__ == "__main__":
    main()
