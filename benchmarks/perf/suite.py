"""Every performance benchmark in one run, and the issue's goals as one table:
``gmapd perf [--json FILE.json]``.

:func:`run_all` runs the modules of :mod:`benchmarks.perf` (detector, trackers on drawn
and on simulated frames, render, pipeline with Dask scaling and memory, harness) and
returns their rows, ``{result key: rows}``. :func:`goal_table` turns them into the rows
of :data:`benchmarks.perf.goals.GOALS` (measure, goal, before, after, met): a module
that defines ``goals(rows)`` fills its own rows (:mod:`benchmarks.perf.goals`), and
:func:`fallback_goals` reads the rows of those that do not. :func:`print_table` prints
that one table (rich) with a numbered note per row saying how it was measured;
:func:`write_json` writes the goals and every row. Every ratio is measured side by side
in one process (or one parent process), so it holds on a shared machine; absolute times
depend on the machine and its load, so the CPU time (``time.process_time``) is given
beside wall times, and the load average with the table.
"""
from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

from . import detector, goals, pipeline, render, trackers
from . import harness as harness_mod

__all__ = ["MODULES", "run_all", "goal_table", "fallback_goals", "print_table", "format_table", "write_json",
           "main"]

LONG_RANGE_SCENE = "elf4_long_range_oracle_gate"
"""The open-loop twin of the paper suite's ``elf4_long_range`` (the same photons, 1000
pulses per frame; its gate centred on the true range instead of the range-gate servo's,
which needs the closed loop) that the long-range pipeline row runs."""

MODULES = {"detector": detector, "trackers": trackers, "trackers_stored": trackers, "render": render,
           "pipeline": pipeline, "pipeline_long_range": pipeline, "scale": pipeline, "memory": pipeline, "harness": harness_mod}
"""Which module of :mod:`benchmarks.perf` made the rows under each result key."""


def run_all(*, quick: bool = False, memory: tuple[int, int] | None = None, scale: bool = True,
            harness: bool = True, memory_overrides: dict | None = None, progress=None,
            harness_data=None) -> dict[str, list[dict]]:
    """Run every benchmark module; ``{result key: rows}``.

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
        Also the benchmark harness end to end, on cached sequences, and the paper suite's
        bench extrapolated (default suite; the smoke suite when quick).
    memory_overrides : dict, optional
        Scenario overrides of the memory rows' recede sequence.
    progress : callable, optional
        Called with a line of text before each module.
    harness_data : path, optional
        Directory of the harness suite's stores, kept between runs (simulated when missing).
    """
    say = progress or (lambda line: None)
    out: dict[str, list[dict]] = {}
    t0, c0 = time.perf_counter(), time.process_time()
    load0 = _load()
    def step(key: str, label: str, fn) -> None:
        """Run one module; a failure is kept as that module's row (the others go on)."""
        say(label)
        try:
            out[key] = fn()
        except Exception as exc:  # noqa: BLE001 - one failing module must not lose the run
            msg = f"{type(exc).__name__}: {exc}"
            if isinstance(exc, subprocess.CalledProcessError):  # the child's last words, not its script
                tail = (exc.stderr or "").strip().splitlines()
                msg = f"child process exit {exc.returncode}" + (f": {tail[-1]}" if tail else "")
            out[key] = [{"benchmark": key, "error": msg[:300]}]
            say(f"{key}: FAILED: {msg[:300]}")

    step("detector", "detector: histogram mode against the per-pulse reference",
         lambda: detector.run(frames=3 if quick else 10, reference_pulses=20 if quick else 50))
    step("trackers", "trackers: microseconds per drawn frame",
         lambda: trackers.run(n_frames=60 if quick else 200, repeats=2 if quick else 5))
    step("trackers_stored", "trackers: simulated frames in memory (elf4_hover_100m)",
         lambda: trackers.stored_rows(n_frames=12 if quick else 40, repeats=2 if quick else 3))
    step("render", "render: scene build, first frame, steady state", lambda: render.run(frames=3 if quick else 10))
    step("pipeline", "pipeline: whole chain against the render alone",
         lambda: pipeline.pipeline_rows(8 if quick else 20, repeats=2 if quick else 3))
    step("pipeline_long_range", f"pipeline: {LONG_RANGE_SCENE} (1000 pulses), whole chain against the render alone",
         lambda: pipeline.pipeline_rows(4 if quick else 10, scene=LONG_RANGE_SCENE, repeats=1 if quick else 2))
    if scale:
        step("scale", "scale: 1 against 2 Dask workers", lambda: pipeline.scale_rows(frames=32 if quick else 96))
    counts = memory or ((20, 80) if quick else (100, 400))
    step("memory", f"memory: recede sequence, {counts[0]} against {counts[1]} frames",
         lambda: pipeline.memory_rows(tuple(counts), overrides=memory_overrides))
    if harness:
        suite = "smoke" if quick else "default"
        step("harness", f"harness: suite {suite} end to end, on cached sequences, paper suite extrapolated",
             lambda: harness_mod.run(suite, data=harness_data))
    out["meta"] = [{"cpu_count": os.cpu_count(), "load_avg_1min_start": load0, "load_avg_1min": _load(),
                    "quick": quick, "seconds": time.perf_counter() - t0,
                    "cpu_seconds": time.process_time() - c0}]
    return out


def _load() -> float | None:
    try:
        return os.getloadavg()[0]
    except OSError:  # pragma: no cover - not on every platform
        return None


def fallback_goals(key: str, rows: list[dict]) -> dict[str, dict]:
    """The goals rows read from the rows of result ``key`` whose module defines no
    ``goals()`` (the row formats of render, pipeline, scale and memory as they are)."""
    out: dict[str, dict] = {}
    if key in ("pipeline", "pipeline_long_range"):
        for r in rows:
            scene = r.get("scene", "elf4_hover_100m")
            if scene == "elf4_hover_100m":
                out["pipeline_over_render"] = {
                    "after": r["pipeline_over_render"],
                    "detail": f"wall, render at {r['drjit_threads']} Dr.Jit threads; serial chain "
                              f"{r['serial_over_render']:.2f} x; CPU time {r['cpu_over_render']:.2f} x"}
            fps_key = {"elf4_hover_100m": "pipeline_fps_hover", "elf4_long_range": "pipeline_fps_long_range",
                       LONG_RANGE_SCENE: "pipeline_fps_long_range"}.get(scene)
            if fps_key:
                stages = ", ".join(f"{k} {r[f'{k}_ms_per_frame']:.0f} ms" for k in
                                   ("render", "detector", "reconstruct", "store") if f"{k}_ms_per_frame" in r)
                out[fps_key] = {
                    "after": r["pipeline_fps"],
                    "detail": f"{scene}, {r['frames']} frames; render alone {r['render_alone_fps']:.1f} frames/s"
                              + (f"; per frame: {stages}" if stages else "")
                              + (f"; CPU {r['pipeline_cpu_ms_per_frame']:.0f} ms per frame"
                                 if "pipeline_cpu_ms_per_frame" in r else "")}
    elif key == "scale":  # the steady state (benchmarks.perf.pipeline.scale_rows), the start-up beside it
        for r in rows:
            out["dask_2_over_1"] = {
                "after": r["steady_speedup_2_over_1"], "cpu": r["cpu_speedup_bound_2_over_1"],
                "detail": f"steady state, {r['frames']} frames in chunks of {r['chunk_size']} after each worker's "
                          f"scene build and first frame: {r['steady_fps_1_worker']:.2f} against "
                          f"{r['steady_fps_2_workers']:.2f} frames/s; CPU = the bound on 2 free cores from CPU per "
                          f"frame (workers {r['worker_cpu_ms_per_frame_1']:.0f} / {r['worker_cpu_ms_per_frame_2']:.0f} "
                          f"ms, driver {r['driver_cpu_ms_per_frame_1']:.1f} / {r['driver_cpu_ms_per_frame_2']:.1f} ms); "
                          f"CPU share per worker {r['cpu_share_per_worker_1']:.2f} / {r['cpu_share_per_worker_2']:.2f} "
                          f"at load {r['load_avg_1min_1']:.1f} / {r['load_avg_1min_2']:.1f}; start-up (cluster, scene, "
                          f"compile) {r['startup_s_1']:.1f} / {r['startup_s_2']:.1f} s: with it "
                          f"{r['speedup_2_over_1']:.2f} x at {r['frames']} frames, 2 workers first from "
                          f"{r['break_even_frames']:.0f} frames"}
    elif key == "memory":
        for r in rows:
            peaks = {k[len("peak_rss_mib_"):].replace("_", " "): v for k, v in r.items() if k.startswith("peak_rss_mib_")}
            out["memory_peak_ratio"] = {
                "after": r["peak_ratio"],
                "detail": f"{r.get('scene', 'recede')}, peak RSS " + ", ".join(f"{k}: {v:.0f} MiB" for k, v in peaks.items())}
    return out


def _simulate_estimate(pipe: dict[str, dict]) -> dict | None:
    """The paper suite's ``gmapd simulate`` wall time estimated from the pipeline's
    frames/s: long-range frames at the long-range rate (the hover rate when that was not
    measured: a lower bound), the others at the hover rate."""
    hover = pipe.get("pipeline_fps_hover", {}).get("after")
    if not hover:
        return None
    lr = pipe.get("pipeline_fps_long_range", {}).get("after")
    frames = harness_mod.paper_frames("paper")
    n_lr = sum(n for s, n in frames.items() if "long_range" in s)
    n_other = sum(frames.values()) - n_lr
    est = n_other / hover + n_lr / (lr or hover)
    how = "" if lr else "; long-range frames at the hover rate (not measured): a lower bound"
    how += ("; the suite's long-range frames run in the closed loop, whose range-gated tracker adds its own time "
            "per frame (not included)")
    return {"after": est, "detail": f"estimated: {n_other} frames at {hover:.1f} frames/s + {n_lr} long-range "
                                    f"frames at {(lr or hover):.1f} frames/s, one process{how}"}


def goal_table(results: dict[str, list[dict]]) -> list[goals.GoalRow]:
    """The issue's goals table from :func:`run_all`'s results (see the module docstring)."""
    measured: dict[str, tuple[str, dict]] = {}
    by_module: dict[object, list[str]] = {}
    for key in results:
        if key in MODULES:
            by_module.setdefault(MODULES[key], []).append(key)
    failed = {k: rows[0]["error"] for k, rows in results.items()
              if k in MODULES and rows and isinstance(rows[0], dict) and "error" in rows[0]}
    for mod, keys in by_module.items():
        name = mod.__name__.rsplit(".", 1)[-1]
        keys = [k for k in keys if k not in failed]
        if hasattr(mod, "goals"):
            rows = [r for k in keys for r in results[k]]
            for gk, v in mod.goals(rows).items():
                measured[gk] = (name, v)
        for k in keys:  # what the module's goals() leaves (all of it, without one)
            for gk, v in fallback_goals(k, results[k]).items():
                measured.setdefault(gk, (name, v))
    if "simulate_paper_s" not in measured:  # from the pipeline rows, whichever module gave them
        est = _simulate_estimate({k: v for k, (_, v) in measured.items()})
        if est is not None:
            measured["simulate_paper_s"] = ("suite", est)
    rows = goals.goal_rows(measured)
    for r in rows:  # a row of a module that failed says so
        for k in FAILED_ROWS.get(r.key, ()):
            if r.after is None and k in failed:
                r.detail = f"{k} failed: {failed[k]}"
    return rows


FAILED_ROWS = {"render_steady_ms": ("render",), "pipeline_over_render": ("pipeline",),
               "pipeline_fps_hover": ("pipeline",), "pipeline_fps_long_range": ("pipeline_long_range",),
               "simulate_paper_s": ("pipeline", "pipeline_long_range"), "tracker_range_gated_ms": ("trackers_stored",),
               "tracker_improved_meanshift_ms": ("trackers_stored",), "bench_paper_s": ("harness",),
               "dask_2_over_1": ("scale",), "memory_peak_ratio": ("memory",)}
"""The result keys whose failure leaves each goals row unmeasured."""


def print_table(rows: list[goals.GoalRow], meta: dict | None = None, console=None) -> None:
    """The goals table (rich), a note per measured row and the machine's load."""
    from rich.console import Console
    from rich.table import Table

    con = console or Console()
    if console is None and not con.is_terminal:
        con = Console(width=160)  # a pipe or a log file: the table's width, not 80 columns
    t = Table(title="Performance goals (issue 16)", show_lines=False)
    for col, kw in (("#", {"justify": "right"}), ("measure", {}), ("goal", {}), ("before", {}), ("after", {}),
                    ("met?", {})):
        t.add_column(col, **kw)
    for i, r in enumerate(rows, 1):
        met = {"yes": "[green]yes[/green]", "NO": "[red]NO[/red]"}.get(r.met_text, r.met_text)
        t.add_row(str(i), r.measure, r.goal, r.before_text, r.after_text, met)
    con.print(t)
    for i, r in enumerate(rows, 1):
        if r.detail:
            con.print(f"{i}. {r.detail}", highlight=False, soft_wrap=True, markup=False)
    if meta:
        con.print(_meta_line(meta), highlight=False)


def format_table(rows: list[goals.GoalRow], meta: dict | None = None) -> str:
    """:func:`print_table` as plain text (no colours)."""
    import io

    from rich.console import Console

    buf = io.StringIO()
    print_table(rows, meta, console=Console(file=buf, width=160, color_system=None, force_terminal=False))
    return buf.getvalue()


def _meta_line(meta: dict) -> str:
    def load(v):
        return "?" if v is None else f"{v:.1f}"

    return (f"({meta['cpu_count']} CPU cores; 1-min load average {load(meta.get('load_avg_1min_start'))} at the "
            f"start, {load(meta.get('load_avg_1min'))} at the end; {meta['seconds']:.0f} s wall, {meta.get('cpu_seconds', 0):.0f} s "
            f"CPU of this process. 'quoted': the issue's figure, the old path not being measurable here; "
            f"'CPU' beside a wall time: time.process_time)")


def write_json(path, results: dict, rows: list[goals.GoalRow]) -> None:
    """``{"goals": [row, ...], "results": {key: rows}}`` as JSON (machine-readable)."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps({"goals": [r.as_dict() for r in rows], "results": results}, indent=1,
                                     default=_jsonable))


def _jsonable(v):
    import numpy as np

    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return str(v)


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None, help="write the goals and every row as JSON to this file")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--memory", default=None, help="N1,N2 frames of the recede sequence")
    ap.add_argument("--memory-spp", type=int, default=None, help="render.spp of the memory rows (cheaper long runs)")
    ap.add_argument("--no-scale", action="store_true")
    ap.add_argument("--no-harness", action="store_true")
    a = ap.parse_args(argv)
    mem = tuple(int(x) for x in a.memory.split(",")) if a.memory else None
    res = run_all(quick=a.quick, memory=mem, scale=not a.no_scale, harness=not a.no_harness,
                  memory_overrides={"render.spp": a.memory_spp} if a.memory_spp else None, progress=print)
    rows = goal_table(res)
    print_table(rows, res["meta"][0])
    if a.json:
        write_json(a.json, res, rows)
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
