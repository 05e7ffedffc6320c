"""``gmapd bench`` on stored sequences, cold and warm, in one process and in workers, and
the paper suite's bench time extrapolated from it.

:func:`run` times, on one suite's stores (``default``: 300 frames of six sequences, or
``paper`` cut with ``frames``), every registered tracker, each figure in the same call:

* ``simulate_s``: the stores, when ``data`` does not hold them yet (None otherwise);
* ``read_truth_s`` / ``read_frames_s``: what a bench reads of every store, the truth and
  attributes alone (:func:`benchmarks.harness.load_sequence` ``images=False``) and the
  frames the trackers see (``images=True``, the histograms still per frame);
* ``cold_s[N]`` / ``cold_cpu_s[N]``: :func:`benchmarks.bench.run` with ``jobs=N``
  (1 and the usable cores), no cache (a fresh output), plots and report included; CPU
  of this process and its workers (``time.process_time`` + ``RUSAGE_CHILDREN``);
* ``warm_s``: the same bench again, every pair from the cache (truth read, leaderboard,
  plots, report), and ``warm_board_only_s`` without plots and report;
* ``per_tracker``: each tracker's own time over the suite, from its result files of the
  one-process cold run: ``track_s`` (wall of its ``init`` / ``update`` calls, the FPS
  column), ``cpu_s`` (their CPU time) and ``io_s`` (the histogram read and its
  ``prepare``, the I/O ms column);
* ``stages_s``: the one-process cold run split: read frames, I/O, track, and the rest
  (scoring, writing results, leaderboard, figures, report: cold minus the others);
* ``paper_cold_s[N]``: the target suite's cold bench extrapolated: its frames at the
  measured cold cost per frame (cold minus warm over the frames run) plus the warm run
  scaled by its number of sequences; ``paper_warm_s`` the warm run so scaled;
  ``extrapolated`` says whether it was (False when ``suite`` is the target at full length);
* ``floor_s``: the CPU time of the two costliest trackers' own calls (MIL and CSRT here)
  per frame, over the target suite's frames, divided by the usable cores: no schedule of
  those trackers on this machine beats it.

``goals(rows)`` gives the issue's row ``bench_paper_s`` (:mod:`benchmarks.perf.goals`):
the cold figure with the default jobs, the honest one; warm, floor and per-tracker costs
in its detail.

``python -m benchmarks.perf.harness [--suite default] [--frames N] [--data DIR] [--json FILE]``.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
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


def _cpu() -> float:
    """CPU seconds of this process and of its waited-for children (the bench's workers)."""
    ch = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + ch.ru_utime + ch.ru_stime


def _timed(fn):
    c0, t0 = _cpu(), time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0, _cpu() - c0


def run(suite: str = "default", trackers=None, *, data=None, target_suite: str = "paper",
        frames: int | None = None, jobs: int | None = None) -> list[dict]:
    """Time ``gmapd bench`` on ``suite`` (``frames``: its frame counts cut); one row (see
    the module docstring).

    ``data``: a directory holding (or to hold) the suite's stores, kept (default: a
    temporary directory, simulated here). ``target_suite``: the suite whose bench time is
    extrapolated. ``jobs``: the parallel run's workers (default the usable cores).
    """
    cores = harness.usable_cores()
    jobs = harness.check_jobs(jobs)
    row: dict = {"benchmark": "harness", "suite": suite, "frames_cut": frames, "target_suite": target_suite,
                 "cores": cores, "jobs": jobs, "load_avg_1min_start": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory() as tmp:
        data_dir = Path(data) if data is not None else Path(tmp) / "sequences"
        try:
            stores = bench.suite_stores(suite, data_dir, frames=frames, simulate=False, progress=False)
            row["simulate_s"] = None
        except StoreError:
            stores, row["simulate_s"], _ = _timed(lambda: bench.suite_stores(suite, data_dir, frames=frames,
                                                                             progress=False))
        kw = dict(suite=suite, trackers=trackers, data=data_dir, frames=frames, progress=False)
        _, row["read_truth_s"], _ = _timed(lambda: [harness.load_sequence(p, seq_id=s, images=False)
                                                    for s, p in stores])
        loaded, row["read_frames_s"], _ = _timed(lambda: [harness.load_sequence(p, seq_id=s) for s, p in stores])
        n_frames = {s: d.n_frames for s, d in zip((s for s, _ in stores), loaded)}
        del loaded
        row["sequences"], row["frames"] = len(stores), sum(n_frames.values())
        row["cold_s"], row["cold_cpu_s"] = {}, {}
        for j in dict.fromkeys((1, jobs)):
            out = Path(tmp) / f"cold-j{j}"
            res, row["cold_s"][str(j)], row["cold_cpu_s"][str(j)] = _timed(lambda: bench.run(out=out, jobs=j, **kw))
            row["pairs"] = len(res.ran)
        cached = Path(tmp) / f"cold-j{jobs}"
        res, row["warm_s"], row["warm_cpu_s"] = _timed(lambda: bench.run(out=cached, jobs=jobs, **kw))
        row["pairs_rerun_when_cached"] = len(res.ran)
        _, row["warm_board_only_s"], _ = _timed(lambda: bench.run(out=cached, jobs=jobs, plots=False,
                                                                  report=False, **kw))
        per: dict[str, dict] = {}
        for rec_path in sorted((Path(tmp) / "cold-j1" / "results").glob("*/*.json")):
            rec = harness.read_result(rec_path)
            f = rec["frames"]
            t = per.setdefault(rec["tracker"], {"track_s": 0.0, "cpu_s": 0.0, "io_s": 0.0, "frames": 0})
            t["track_s"] += sum(v for v in f["time_s"] if v is not None)
            t["cpu_s"] += sum(v for v in f["cpu_s"] if v is not None)
            t["io_s"] += sum(v for v in f["io_s"] if v is not None)
            t["frames"] += sum(v is not None for v in f["time_s"])
        row["per_tracker"] = per
    track = sum(t["track_s"] for t in per.values())
    io = sum(t["io_s"] for t in per.values())
    row["stages_s"] = {"read_frames": row["read_frames_s"], "io": io, "track": track,
                       "score_write_board_figures": row["cold_s"]["1"] - row["read_frames_s"] - io - track}
    # the target suite, extrapolated: frames at the cold cost per frame, plus the warm part
    want = paper_frames(target_suite)
    n_target = sum(len(e["seeds"]) for e in catalog.load_suite(target_suite)["entries"])
    row["paper_frames"] = target_frames = sum(want.values())
    scale_seq = n_target / max(len(stores), 1)
    row["paper_warm_s"] = row["warm_s"] * scale_seq
    row["paper_cold_s"] = {j: row["paper_warm_s"] + (row["cold_s"][j] - row["warm_s"]) * target_frames / row["frames"]
                           for j in row["cold_s"]}
    row["paper_cold_cpu_s"] = {j: row["warm_cpu_s"] * scale_seq
                               + (row["cold_cpu_s"][j] - row["warm_cpu_s"]) * target_frames / row["frames"]
                               for j in row["cold_cpu_s"]}
    row["extrapolated"] = not (suite == target_suite and frames is None)
    costly = sorted(per, key=lambda k: per[k]["cpu_s"], reverse=True)[:2]
    row["floor_trackers"] = costly
    row["floor_s"] = sum(per[k]["cpu_s"] / max(per[k]["frames"], 1) for k in costly) * target_frames / cores
    row["load_avg_1min"] = os.getloadavg()[0]
    return [row]


def goals(rows: list[dict]) -> dict[str, dict]:
    """The issue's row ``bench_paper_s`` from :func:`run`'s row: the cold bench with the
    default jobs (the honest figure), warm, floor and per-tracker costs in the detail."""
    out = {}
    for r in rows:
        if "paper_cold_s" not in r:
            continue
        j = str(r["jobs"])
        ms = ", ".join(f"{k} {1e3 * v['track_s'] / max(v['frames'], 1):.1f}/{1e3 * v['cpu_s'] / max(v['frames'], 1):.1f}"
                       for k, v in sorted(r["per_tracker"].items(), key=lambda kv: -kv[1]["cpu_s"]))
        cut = f" cut to {r['frames_cut']} frames" if r["frames_cut"] else ""
        how = (f"extrapolated from suite {r['suite']}{cut} ({r['frames']} frames, {r['sequences']} sequences, "
               f"{len(r['per_tracker'])} trackers) to the {r['paper_frames']} frames of suite {r['target_suite']}"
               if r["extrapolated"] else f"suite {r['target_suite']} measured")
        out["bench_paper_s"] = {
            "after": r["paper_cold_s"][j], "cpu": r["paper_cold_cpu_s"][j],
            "detail": f"cold (no cache), --jobs {j} on {r['cores']} cores; {how}; --jobs 1 "
                      f"{r['paper_cold_s']['1']:.0f} s; warm (every pair cached) {r['paper_warm_s']:.0f} s; floor "
                      f"{r['floor_s']:.0f} s ({' + '.join(r['floor_trackers'])} own CPU / {r['cores']} cores); all CPU / cores "
                      f"{r['paper_cold_cpu_s'][j] / r['cores']:.0f} s (the wall of an idle machine, perfect scaling); "
                      f"ms per frame own wall/CPU: {ms}; load {r['load_avg_1min_start']:.1f}-{r['load_avg_1min']:.1f}"}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="default")
    ap.add_argument("--frames", type=int, default=None, help="cut the suite's sequences to N frames")
    ap.add_argument("--jobs", type=int, default=None, help="workers of the parallel run (default: the usable cores)")
    ap.add_argument("--data", default=None, help="directory of the suite's stores (kept; simulated when missing)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    rows = run(a.suite, data=a.data, frames=a.frames, jobs=a.jobs)
    for r in rows:
        print(json.dumps(r, indent=1, default=str))
    for k, g in goals(rows).items():
        print(f"{k}: {g['after']:.1f} s (CPU {g['cpu']:.1f} s): {g['detail']}")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
