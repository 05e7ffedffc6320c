"""Benchmark harness, end to end against the leaderboard alone on cached sequences.

:func:`run` times, in one process, on one suite (``default``: 300 frames of five
sequences, every registered tracker and the oracle):

* ``end_to_end_s``: :func:`benchmarks.bench.run` from nothing: simulate the suite's
  stores, track every (tracker, sequence) pair, build and write the leaderboard, the
  plots and the HTML report (``simulate_s`` of it: the stores alone, timed first);
* ``track_cached_s``: the same run again with ``force=True`` on the cached stores (every
  tracker reruns, no simulation);
* ``leaderboard_cached_s``: the same run again, stores and results cached (only loading
  the sequences' truth, the leaderboard, plots and report), and
  ``leaderboard_only_s`` without plots and report.

``python -m benchmarks.perf.harness [--suite default]``.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from benchmarks import bench


def run(suite: str = "default", trackers=None) -> list[dict]:
    row = {"benchmark": "harness", "suite": suite}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench"
        t0 = time.perf_counter()
        stores = bench.suite_stores(suite, out / "sequences", progress=False)
        row["simulate_s"] = time.perf_counter() - t0
        res = bench.run(suite, trackers, out, progress=False)
        row["end_to_end_s"] = time.perf_counter() - t0
        row["track_board_s"] = row["end_to_end_s"] - row["simulate_s"]
        row["sequences"] = len(stores)
        row["pairs"] = len(res.ran)
        t0 = time.perf_counter()
        bench.run(suite, trackers, out, progress=False, force=True)
        row["track_cached_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = bench.run(suite, trackers, out, progress=False)
        row["leaderboard_cached_s"] = time.perf_counter() - t0
        row["pairs_rerun_when_cached"] = len(res.ran)
        t0 = time.perf_counter()
        bench.run(suite, trackers, out, progress=False, plots=False, report=False)
        row["leaderboard_only_s"] = time.perf_counter() - t0
    row["end_to_end_over_leaderboard"] = row["end_to_end_s"] / row["leaderboard_cached_s"]
    return [row]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="default")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    rows = run(a.suite)
    for r in rows:
        print("  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items()))
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
