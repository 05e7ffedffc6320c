"""Sequence pipeline against its floor, and scaling.

Rows (no asserts; ratios measured side by side in one process):

* ``pipeline``: frames per second of the whole chain (pose, render, detector,
  reconstruction, store write) on ``elf4_hover_100m`` against Mitsuba's render alone on
  the same frames and renderer (the floor), with the per-stage split.
* ``scale``: wall time of the same frames with 1 and with 2 local Dask workers.
* ``memory``: peak RSS of a child process simulating N frames of the recede sequence,
  for two N (flat memory means the ratio stays near 1).

``python -m benchmarks.perf.pipeline [--frames N] [--scale] [--memory N1,N2]``.
"""
from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def pipeline_rows(frames: int = 40, scene: str = "elf4_hover_100m") -> list[dict]:
    """Pipeline vs render-alone on the same frames (first frame excluded: JIT warm-up)."""
    import sim
    from sim import reconstruct
    from sim.constants import C_M_PER_S
    from sim.pipeline import FrameSimulator, array_specs, frame_rng, render_seed
    from sim.flight import frame_times
    from sim.simulate import store_record
    from sim.store import SequenceWriter

    scn = sim.with_overrides(sim.catalog.load(scene), **{"run.frames": frames + 1})
    fs = FrameSimulator(scn)
    fs.frame(0)  # compile
    with tempfile.TemporaryDirectory() as tmp:
        w = SequenceWriter(Path(tmp) / "s", array_specs(scn), frames + 1, store_record(scn))
        t = {"render": 0.0, "detector": 0.0, "reconstruct": 0.0, "store": 0.0}
        t_all = time.perf_counter()
        for i in range(1, frames + 1):
            data, ev = fs.frame(i)
            t0 = time.perf_counter()
            w.write_frame(i, data, ev)
            t["store"] += time.perf_counter() - t0
        t_pipeline = time.perf_counter() - t_all
    # render alone, and the detector / reconstruction alone, on the same frames
    det = scn.detector
    times = frame_times(scn)
    renders = []
    t_render = time.perf_counter()
    for i in range(1, frames + 1):
        pose = fs.trajectory.pose(float(times[i]))
        r = fs.renderer.render(pose.matrix, t_s=float(times[i]), seed=render_seed(fs.seed, i),
                               gate_start_m=fs.gate_start_m(pose.range_m))
        renders.append(r)
    t_render = time.perf_counter() - t_render
    t0 = time.perf_counter()
    hists = [fs.detector.sample(r.signal_photons, r.background_rate_hz, frame_rng(fs.seed, i)).histogram
             for i, r in enumerate(renders, 1)]
    t["detector"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    for h in hists:
        reconstruct.range_image(h, pulses=det.pulses_per_frame, bin_width_s=det.tdc_bin_s,
                                gate_start_s=2 * det.gate_start_m / C_M_PER_S, pulse_sigma_s=scn.laser.pulse_sigma_s,
                                jitter_sigma_s=det.timing_jitter_ps * 1e-12)
    t["reconstruct"] = time.perf_counter() - t0
    t["render"] = t_render
    return [{"benchmark": "pipeline", "scene": scene, "frames": frames,
             "pipeline_fps": frames / t_pipeline, "render_alone_fps": frames / t_render,
             "pipeline_over_render": t_pipeline / t_render,
             **{f"{k}_ms_per_frame": 1e3 * v / frames for k, v in t.items()}}]


def scale_rows(frames: int = 24, scene: str = "elf4_hover_100m") -> list[dict]:
    """Wall time with 1 and 2 local Dask workers (cluster start and first-frame JIT of
    each worker included, as a user sees it)."""
    import sim

    scn = sim.catalog.load(scene)
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for n in (1, 2):
            t0 = time.perf_counter()
            sim.simulate(scn, Path(tmp) / f"w{n}", frames=frames, workers=n, chunk_size=4, progress=False)
            rows[n] = time.perf_counter() - t0
    return [{"benchmark": "scale", "scene": scene, "frames": frames, "wall_1_worker_s": rows[1],
             "wall_2_workers_s": rows[2], "speedup_2_over_1": rows[1] / rows[2]}]


_CHILD = """
import resource, sys, tempfile, sim
scn = sim.catalog.load(sys.argv[1])
with tempfile.TemporaryDirectory() as tmp:
    sim.simulate(scn, tmp + "/s", frames=int(sys.argv[2]), progress=False)
print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def memory_rows(counts=(100, 400), scene: str = "elf4_recede_100m_1500m") -> list[dict]:
    """Peak RSS [MiB] of a fresh process simulating N frames, for each N."""
    peaks = {}
    for n in counts:
        out = subprocess.run([sys.executable, "-c", _CHILD, scene, str(n)], capture_output=True, text=True, check=True)
        peaks[n] = int(out.stdout.strip().splitlines()[-1]) / 1024
    a, b = counts
    return [{"benchmark": "memory", "scene": scene, **{f"peak_rss_mib_{n}_frames": v for n, v in peaks.items()},
             "peak_ratio": peaks[b] / peaks[a]}]


def format_table(rows: list[dict]) -> str:
    lines = []
    for r in rows:
        lines.append(f"[{r['benchmark']}] " + "  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                                       for k, v in r.items() if k != "benchmark"))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--scale", action="store_true", help="also 1 vs 2 Dask workers")
    ap.add_argument("--memory", default=None, help="N1,N2: peak memory for two frame counts of the recede sequence")
    ap.add_argument("--json", default=None, help="write rows to this JSON file")
    a = ap.parse_args(argv)
    rows = pipeline_rows(a.frames)
    if a.scale:
        rows += scale_rows()
    if a.memory:
        rows += memory_rows(tuple(int(x) for x in a.memory.split(",")))
    print(format_table(rows))
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
