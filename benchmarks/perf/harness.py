"""Benchmark harness, end to end against the leaderboard alone on cached sequences, and
the paper suite's bench time extrapolated from it.

:func:`run` times, in one process, on one suite (``default``: 300 frames of six
sequences, every registered tracker):

* ``end_to_end_s``: :func:`benchmarks.bench.run` from nothing: simulate the suite's
  stores, track every (tracker, sequence) pair, build and write the leaderboard, the
  plots and the HTML report (``simulate_s`` of it: the stores alone, timed first);
  skipped (None) when ``data`` holds the stores already;
* per sequence, every tracker rerun on the stored sequence as ``gmapd bench`` does it
  (:func:`benchmarks.harness.load_sequence`, then one pass of
  :func:`benchmarks.harness.evaluate` for all trackers, each frame read once), wall and
  CPU time (``time.process_time``): ``track_cached_s`` / ``track_cached_cpu_s`` in all,
  ``per_frame_ms`` by scene;
* ``leaderboard_cached_s``: the bench again, stores and results cached (loading the
  sequences' truth, the leaderboard, plots and report), and ``leaderboard_only_s``
  without plots and report;
* ``paper_estimate_s``: ``gmapd bench --suite paper`` on stored sequences, extrapolated:
  each paper entry's frames x seeds at its scene's measured time per frame, plus the
  cached leaderboard's time scaled by the number of sequences. The paper suite's stores
  take the better part of an hour to simulate here; this is the estimate a run of
  minutes can give (``extrapolated`` True says so).

``goals(rows)`` gives the issue's row ``bench_paper_s`` (:mod:`benchmarks.perf.goals`).

``python -m benchmarks.perf.harness [--suite default] [--data DIR] [--json FILE]``.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from benchmarks import bench, harness
from sim import catalog
from sim.store import StoreError

__all__ = ["run", "goals", "paper_frames", "main"]


def paper_frames(suite: str = "paper") -> dict[str, int]:
    """Frames of every sequence of ``suite`` summed by scene (frames x seeds)."""
    out: dict[str, int] = {}
    for e in catalog.load_suite(suite)["entries"]:
        n = e["frames"] if e["frames"] is not None else catalog.load(e["scene"]).run.frames
        out[e["scene"]] = out.get(e["scene"], 0) + int(n) * len(e["seeds"])
    return out


def _entry_scene(sid: str) -> str:
    return sid.rsplit("-s", 1)[0].replace("__", "/")


def run(suite: str = "default", trackers=None, *, data=None, target_suite: str = "paper") -> list[dict]:
    """Time the harness on ``suite``; one row (see the module docstring).

    ``data``: a directory holding (or to hold) the suite's stores, kept (default: a
    temporary directory, simulated here). ``target_suite``: the suite whose bench time is
    extrapolated.
    """
    row: dict = {"benchmark": "harness", "suite": suite, "target_suite": target_suite}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench"
        data_dir = Path(data) if data is not None else out / "sequences"
        had = False
        if data is not None:  # stores there already: no end-to-end figure
            try:
                bench.suite_stores(suite, data_dir, simulate=False, progress=False)
                had = True
            except StoreError:
                pass
        t0 = time.perf_counter()
        stores = bench.suite_stores(suite, data_dir, progress=False)
        row["simulate_s"] = None if had else time.perf_counter() - t0
        t1 = time.perf_counter()
        res = bench.run(suite, trackers, out, data=data_dir, progress=False)
        row["end_to_end_s"] = None if had else time.perf_counter() - t0
        row["first_bench_s"] = time.perf_counter() - t1
        row["sequences"] = len(stores)
        row["pairs"] = len(res.ran)
        # every tracker rerun on the stored sequences, sequence by sequence, as bench does
        specs = harness.resolve_trackers(trackers)  # the trackers bench.run runs
        per_scene: dict[str, list[float]] = {}
        per_scene_cpu: dict[str, list[float]] = {}
        wall = cpu = 0.0
        frames = 0
        for sid, path in stores:
            c0, t0 = time.process_time(), time.perf_counter()
            d = harness.load_sequence(path, seq_id=sid)
            harness.evaluate([d], specs, Path(tmp) / "rerun", force=True)
            w, c = time.perf_counter() - t0, time.process_time() - c0
            wall, cpu, frames = wall + w, cpu + c, frames + d.n_frames
            per_scene.setdefault(_entry_scene(sid), []).append(w / d.n_frames)
            per_scene_cpu.setdefault(_entry_scene(sid), []).append(c / d.n_frames)
        row["track_cached_s"], row["track_cached_cpu_s"], row["frames"] = wall, cpu, frames
        row["trackers"] = len(specs)
        row["per_frame_ms"] = {k: 1e3 * sum(v) / len(v) for k, v in per_scene.items()}
        row["per_frame_cpu_ms"] = {k: 1e3 * sum(v) / len(v) for k, v in per_scene_cpu.items()}
        t0 = time.perf_counter()
        res = bench.run(suite, trackers, out, data=data_dir, progress=False)
        row["leaderboard_cached_s"] = time.perf_counter() - t0
        row["pairs_rerun_when_cached"] = len(res.ran)
        t0 = time.perf_counter()
        bench.run(suite, trackers, out, data=data_dir, progress=False, plots=False, report=False)
        row["leaderboard_only_s"] = time.perf_counter() - t0
    if row["end_to_end_s"] is not None:
        row["end_to_end_over_leaderboard"] = row["end_to_end_s"] / row["leaderboard_cached_s"]
    # the target suite's bench on stored sequences, extrapolated scene by scene
    want = paper_frames(target_suite)
    mean_ms = sum(row["per_frame_ms"].values()) / len(row["per_frame_ms"])
    mean_cpu = sum(row["per_frame_cpu_ms"].values()) / len(row["per_frame_cpu_ms"])
    n_target = sum(len(e["seeds"]) for e in catalog.load_suite(target_suite)["entries"])
    board = row["leaderboard_cached_s"] * n_target / max(len(stores), 1)
    row["paper_frames"] = sum(want.values())
    row["paper_estimate_s"] = board + sum(n * row["per_frame_ms"].get(s, mean_ms) for s, n in want.items()) / 1e3
    row["paper_estimate_cpu_s"] = board + sum(n * row["per_frame_cpu_ms"].get(s, mean_cpu)
                                              for s, n in want.items()) / 1e3
    row["paper_scenes_not_measured"] = sorted(set(want) - set(row["per_frame_ms"]))
    row["extrapolated"] = True
    return [row]


def goals(rows: list[dict]) -> dict[str, dict]:
    """The issue's row ``bench_paper_s`` from :func:`run`'s row."""
    out = {}
    for r in rows:
        if "paper_estimate_s" not in r:
            continue
        scenes = ", ".join(f"{k} {v:.0f}" for k, v in sorted(r["per_frame_ms"].items()))
        out["bench_paper_s"] = {
            "after": r["paper_estimate_s"], "cpu": r["paper_estimate_cpu_s"],
            "detail": f"extrapolated from suite {r['suite']} ({r['frames']} frames, {r['trackers']} trackers, one "
                      f"pass per sequence) to the {r['paper_frames']} frames of suite {r['target_suite']}; ms per "
                      f"frame, all trackers: {scenes}; cached leaderboard {r['leaderboard_cached_s']:.1f} s"}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="default")
    ap.add_argument("--data", default=None, help="directory of the suite's stores (kept; simulated when missing)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    rows = run(a.suite, data=a.data)
    for r in rows:
        print("  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items()))
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
