"""Every performance benchmark in one run: ``gmapd perf [--out FILE.json]``.

:func:`run_all` runs the modules of :mod:`benchmarks.perf` (detector, trackers, render,
pipeline with Dask scaling and memory, harness) and returns their rows; :func:`summary_rows` keeps
the figure that each goal of the performance issue is about, with its goal and whether
it is met here; :func:`format_table` prints those as one plain table. Every ratio is
measured side by side in one process (or one parent process), so it holds on a shared
machine; absolute times depend on the machine and its load.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

from . import detector, pipeline, render, trackers
from . import harness as harness_mod

GOALS = {  # name: (goal, "min" = at least / "max" = at most)
    "detector_speedup": (100.0, "min"),
    "pipeline_over_render": (1.3, "max"),
    "pipeline_fps": (25.0, "min"),
    "improved_meanshift_fps": (2000.0, "min"),
    "dask_2_over_1": (1.7, "min"),
    "memory_peak_ratio": (1.10, "max"),
}


def run_all(*, quick: bool = False, memory: tuple[int, int] | None = None, scale: bool = True,
            harness: bool = True, memory_overrides: dict | None = None, progress=None) -> dict[str, list[dict]]:
    """Run every benchmark module; ``{module: rows}``.

    Parameters
    ----------
    quick : bool
        Fewer frames and repeats (a smoke run, minutes less; the ratios are noisier).
    memory : (int, int), optional
        Frame counts of the recede sequence for the peak-memory rows (default (100, 400),
        (20, 80) when quick). The issue's 1,000 against 4,000 frames takes an hour here:
        pass them explicitly (with ``memory_overrides={"render.spp": 4}``, ~10 min).
    scale : bool
        Also 1 against 2 local Dask workers.
    harness : bool
        Also the benchmark harness end to end and on cached sequences (default suite;
        the smoke suite when quick).
    memory_overrides : dict, optional
        Scenario overrides of the memory rows' recede sequence.
    progress : callable, optional
        Called with a line of text before each module.
    """
    say = progress or (lambda line: None)
    out: dict[str, list[dict]] = {}
    t0 = time.perf_counter()
    say("detector: histogram mode against the per-pulse reference")
    out["detector"] = detector.run(frames=3 if quick else 10, reference_pulses=20 if quick else 50)
    say("trackers: microseconds per frame")
    out["trackers"] = trackers.run(n_frames=60 if quick else 200, repeats=2 if quick else 5)
    say("render: scene build, first frame, steady state")
    out["render"] = render.run(frames=3 if quick else 10)
    say("pipeline: whole chain against the render alone")
    out["pipeline"] = pipeline.pipeline_rows(8 if quick else 20, repeats=2 if quick else 3)
    if scale:
        say("scale: 1 against 2 Dask workers")
        out["scale"] = pipeline.scale_rows(frames=8 if quick else 24)
    counts = memory or ((20, 80) if quick else (100, 400))
    say(f"memory: recede sequence, {counts[0]} against {counts[1]} frames")
    out["memory"] = pipeline.memory_rows(tuple(counts), overrides=memory_overrides)
    if harness:
        suite = "smoke" if quick else "default"
        say(f"harness: suite {suite} end to end, then on cached sequences")
        out["harness"] = harness_mod.run(suite)
    out["meta"] = [{"cpu_count": os.cpu_count(), "load_avg_1min": _load(), "quick": quick,
                    "seconds": time.perf_counter() - t0}]
    return out


def _load() -> float | None:
    try:
        return os.getloadavg()[0]
    except OSError:  # pragma: no cover - not on every platform
        return None


def summary_rows(results: dict[str, list[dict]]) -> list[dict]:
    """One row per headline figure: ``name``, ``value``, ``unit``, ``goal``, ``met``
    (None where the issue sets no goal), ``detail``."""
    rows = []

    def add(name, value, unit, detail=""):
        goal, kind = GOALS.get(name, (None, None))
        met = None if goal is None else (value >= goal if kind == "min" else value <= goal)
        rows.append({"name": name, "value": value, "unit": unit,
                     "goal": None if goal is None else f"{'>=' if kind == 'min' else '<='} {goal:g}",
                     "met": met, "detail": detail})

    det = {(r["case"], r["crosstalk"]): r for r in results.get("detector", [])}
    if ("histogram", 0.0) in det:
        r = det[("histogram", 0.0)]
        add("detector_speedup", r["speedup"], "x", f"histogram {r['frame_ms']:.1f} ms vs per-pulse "
            f"{det[('reference', 0.0)]['frame_ms']:.0f} ms per frame (64x64, M=200, K=1000)")
    for r in results.get("pipeline", []):
        add("pipeline_over_render", r["pipeline_over_render"], "x",
            f"wall, render at {r['drjit_threads']} Dr.Jit threads; serial chain {r['serial_over_render']:.2f} x; "
            f"against the render at the pipeline's {r['pipeline_drjit_threads']} thread(s): wall "
            f"{r['pipeline_over_render_pipeline_threads']:.2f} x, CPU time {r['cpu_over_render_pipeline_threads']:.2f} x; "
            f"helper process (opt-in) {r['process_over_render']:.2f} x wall, {r['process_cpu_over_render']:.2f} x CPU")
        add("pipeline_fps", r["pipeline_fps"], "frames/s", f"render alone {r['render_alone_fps']:.1f} frames/s; "
            f"per frame: render {r['render_ms_per_frame']:.0f} ms, detector {r['detector_ms_per_frame']:.0f}, "
            f"reconstruct {r['reconstruct_ms_per_frame']:.0f}, store {r['store_ms_per_frame']:.0f} "
            f"(encode {r['encode_ms_per_frame']:.0f} + write {r['write_ms_per_frame']:.0f}; zarr setitem "
            f"{r['store_zarr_ms_per_frame']:.0f})")
    tr = {r["tracker"]: r for r in results.get("trackers", [])}
    if "improved-meanshift" in tr:
        r = tr["improved-meanshift"]
        extra = ""
        if "camshift-kalman" in tr:
            extra = f"; {r['us_per_frame'] / tr['camshift-kalman']['us_per_frame']:.2f} x the time of camshift-kalman"
        add("improved_meanshift_fps", r["frames_per_s"], "frames/s", f"{r['us_per_frame']:.0f} us/frame{extra}")
    for r in results.get("scale", []):
        add("dask_2_over_1", r["speedup_2_over_1"], "x",
            f"wall, {r['frames']} frames: {r['wall_1_worker_s']:.1f} s vs {r['wall_2_workers_s']:.1f} s; steady "
            f"{r['steady_speedup_2_over_1']:.2f} x; CPU share per worker {r['cpu_share_per_worker_1']:.2f} / "
            f"{r['cpu_share_per_worker_2']:.2f}; peak RSS per worker {r['peak_rss_mib_per_worker_2']:.0f} MiB")
        add("dask_2_over_1_cpu_bound", r["cpu_speedup_bound_2_over_1"], "x",
            f"on 2 free cores, from CPU per frame, workers {r['worker_cpu_ms_per_frame_1']:.0f} / "
            f"{r['worker_cpu_ms_per_frame_2']:.0f} ms, driver {r['driver_cpu_ms_per_frame_1']:.0f} / "
            f"{r['driver_cpu_ms_per_frame_2']:.0f} ms (1 / 2 workers)")
    for r in results.get("memory", []):
        peaks = {k: v for k, v in r.items() if k.startswith("peak_rss_mib_")}
        add("memory_peak_ratio", r["peak_ratio"], "x",
            ", ".join(f"{k[len('peak_rss_mib_'):].replace('_', ' ')}: {v:.0f} MiB" for k, v in peaks.items()))
    for r in results.get("harness", []):
        add("harness_end_to_end", r["end_to_end_s"], "s",
            f"suite {r['suite']}: {r['sequences']} sequences, {r['pairs']} (tracker, sequence) pairs; simulate "
            f"{r['simulate_s']:.0f} s, track + leaderboard {r['track_board_s']:.0f} s")
        add("harness_cached", r["leaderboard_cached_s"], "s",
            f"stores and results cached: leaderboard, plots, report; without plots/report "
            f"{r['leaderboard_only_s']:.1f} s; every tracker rerun on cached stores {r['track_cached_s']:.0f} s")
    for r in results.get("render", []):
        if r["mode"] == "crop":
            add(f"render_{r['target']}_steady", 1e3 * r["steady_frame_s"], "ms",
                f"{r['window_px']} px window at {r['spp']} spp; first frame {r['first_frame_s']:.2f} s")
    return rows


def format_table(rows: list[dict], meta: dict | None = None) -> str:
    """The summary rows as a plain text table."""
    head = f"{'benchmark':<24} {'value':>10} {'unit':<9} {'goal':<9} {'met':<4} detail"
    lines = [head, "-" * len(head)]
    for r in rows:
        met = "" if r["met"] is None else ("yes" if r["met"] else "NO")
        lines.append(f"{r['name']:<24} {r['value']:>10.4g} {r['unit']:<9} {r['goal'] or '':<9} {met:<4} {r['detail']}")
    if meta:
        lines.append(f"({meta['cpu_count']} CPU cores, 1-min load average {meta['load_avg_1min']}, "
                     f"{meta['seconds']:.0f} s)")
    return "\n".join(lines)


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="write every row as JSON to this file")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--memory", default=None, help="N1,N2 frames of the recede sequence")
    ap.add_argument("--memory-spp", type=int, default=None, help="render.spp of the memory rows (cheaper long runs)")
    ap.add_argument("--no-scale", action="store_true")
    ap.add_argument("--no-harness", action="store_true")
    a = ap.parse_args(argv)
    mem = tuple(int(x) for x in a.memory.split(",")) if a.memory else None
    res = run_all(quick=a.quick, memory=mem, scale=not a.no_scale, harness=not a.no_harness,
                  memory_overrides={"render.spp": a.memory_spp} if a.memory_spp else None, progress=print)
    rows = summary_rows(res)
    print(format_table(rows, res["meta"][0]))
    if a.out:
        write_json(a.out, res, rows)
    return 0


def write_json(path, results: dict, rows: list[dict]) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps({"summary": rows, "results": results}, indent=1, default=_jsonable))


def _jsonable(v):
    import numpy as np

    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return str(v)


if __name__ == "__main__":
    import sys

    sys.exit(main())
