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

Run ``python -m benchmarks.perf.trackers`` for the table.
"""
from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

import tracker
from tracker import synthetic

__all__ = ["run", "summary", "format_table", "main", "GOAL_FPS"]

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
    a = ap.parse_args(argv)
    print(f"{a.frames} frames of 64 x 64 px, best of {a.repeats}, cv2 threads: 1")
    print(format_table(run(n_frames=a.frames, repeats=a.repeats, seed=a.seed)))


if __name__ == "__main__":
    main()
