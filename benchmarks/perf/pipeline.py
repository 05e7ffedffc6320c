"""Sequence pipeline against its floor, and scaling.

Rows (no asserts; ratios measured side by side in one process):

* ``pipeline``: frames per second of the whole chain (pose, render, detector,
  reconstruction, store write) on ``elf4_hover_100m``, as ``sim.simulate`` runs it
  in-process (the next frame renders while this one is finished), against Mitsuba's
  render alone on the same frames and renderer (the floor); also the strictly serial
  chain and the per-stage split. Goals: within 1.3 x of the render, 25 frames/s.
* ``scale``: the steady-state rate of 1 and of 2 local Dask workers once every worker
  has built its scene and compiled (the issue's ratio), their start-up beside it, the
  CPU time per frame of the workers and of the driver, and the peak memory per worker.
* ``memory``: peak RSS of a child process simulating N frames of the recede sequence,
  for two N (flat memory means the ratio stays near 1). Measured (2026-12-13,
  ``memory_rows((1000, 4000), overrides={"render.spp": 4})``, 2 busy cores): 323 MiB at
  1000 frames, 319 MiB at 4000 (ratio 0.99; goal <= 1.1), 520 s and 1019 s.

``python -m benchmarks.perf.pipeline [--frames N] [--repeats R] [--scale [--scale-frames N]] [--memory N1,N2]``.

Profile (pyinstrument, elf4_hover_100m, 64 x 64 x 400, idle machine, ms per frame):
render 37 wall / 72 CPU at 2 Dr.Jit threads, 45 at 1 (kernels in ``np.asarray`` of the
transient 16, the truth pass 8.5, ``fftconvolve`` of the transient 8, mitransient's
Python tracing 13: in sim/render.py, not changed here); detector 20 (``sample_histogram``
loop 6, crosstalk 5.5, jitter draws 3, input checks 2); reconstruction 16 (screen 7, ML
refinement 7); store 15-22 with zarr's ``array[i] = value``, now 5 encode + 2 write
(:class:`sim.store.FrameEncoder`). Mitsuba holds the GIL ~46 % of its render (a Python
loop beside it runs at 54 % speed), so a finishing thread runs at about half speed
beside it (finish 37 ms alone, 85 ms beside the render): the pipeline is near the
serial chain, ~2.4 x the render. Verdict: within 1.3 x needs the finish off this
process's GIL *and* an idle second core (render at 1 thread is already 1.22 x the
2-thread render); 25 frames/s needs the render itself under 40 ms at 1 thread, i.e.
the render hot spots above.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import sim
from sim import execution, reconstruct
from sim.constants import C_M_PER_S
from sim.pipeline import FrameSimulator, array_specs, frame_rng, preflight
from sim.simulate import store_record
from sim.store import SequenceWriter

GOAL_PIPELINE_OVER_RENDER = 1.3
GOAL_PIPELINE_FPS = 25.0


def pipeline_rows(frames: int = 40, scene: str = "elf4_hover_100m", repeats: int = 3) -> list[dict]:
    """Pipeline vs render-alone on the same frames (first frame excluded: JIT warm-up).

    Each repeat times, side by side in this process: the render alone (pose + Mitsuba),
    the in-process pipeline as ``sim.simulate`` runs it (:func:`sim.execution.pipelined`:
    the next frame renders while this one goes through the detector, the reconstruction
    and the store write), the same chain strictly one stage after the other
    (``serial``), and each later stage alone (detector, reconstruction, store write, on
    that repeat's renders). Figures are medians over the repeats; the ratios are taken
    within a repeat, so they hold on a shared machine. ``cpu_over_render`` compares the
    process CPU time (all threads) of the pipeline and of the render alone: the work
    added to the floor, which is what the wall-clock ratio tends to when other processes
    keep every core busy (the overlap then has no idle core to use). The pipeline runs
    Dr.Jit on one core fewer than the machine has; ``*_pipeline_threads`` is the render
    alone with that thread count.
    """
    import statistics

    import drjit as dr

    scn = sim.with_overrides(sim.catalog.load(scene), **{"run.frames": frames + 1})
    fs = FrameSimulator(scn)
    fs.frame(0)  # compile
    det = scn.detector
    pipe_threads = max(1, execution.usable_cores() - 1)
    idx = list(range(1, frames + 1))
    reps = []
    for rep in range(repeats):
        t = {}
        t0, c0 = time.perf_counter(), time.process_time()
        rendered = [fs.render(i) for i in idx]
        t["render"], t["render_cpu"] = time.perf_counter() - t0, time.process_time() - c0
        # the render alone at the pipeline's Dr.Jit thread count (one core left to NumPy)
        before = dr.thread_count()
        dr.set_thread_count(pipe_threads)
        t0, c0 = time.perf_counter(), time.process_time()
        for i in idx:
            fs.render(i)
        t["render_pt"], t["render_pt_cpu"] = time.perf_counter() - t0, time.process_time() - c0
        dr.set_thread_count(before)
        with tempfile.TemporaryDirectory() as tmp:
            # as sim.simulate runs it: frames finished (and encoded) in this thread
            w = SequenceWriter(Path(tmp) / "t", array_specs(scn), frames + 1, store_record(scn))
            t0, c0 = time.perf_counter(), time.process_time()
            for i, data, ev in execution.pipelined(fs, idx):
                w.write_frame(i, data, ev)
            t["pipeline"], t["pipeline_cpu"] = time.perf_counter() - t0, time.process_time() - c0
            w = SequenceWriter(Path(tmp) / "s", array_specs(scn), frames + 1, store_record(scn))
            t0 = time.perf_counter()
            for i in idx:
                w.write_frame(i, *fs.frame(i))
            t["serial"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            outs = [fs.detector.sample(r.result.signal_photons, r.result.background_rate_hz, frame_rng(fs.seed, r.index))
                    for r in rendered]
            t["detector"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            for r, o in zip(rendered, outs):
                reconstruct.range_image(o.histogram, pulses=det.pulses_per_frame, bin_width_s=det.tdc_bin_s,
                                        gate_start_s=2 * r.gate_start_m / C_M_PER_S,
                                        pulse_sigma_s=scn.laser.pulse_sigma_s,
                                        jitter_sigma_s=det.timing_jitter_ps * 1e-12)
            t["reconstruct"] = time.perf_counter() - t0
            done = [fs.finish(r.index, r) for r in rendered]
            w = SequenceWriter(Path(tmp) / "w", array_specs(scn), frames + 1, store_record(scn))
            enc = w.encoder()
            t0 = time.perf_counter()
            encoded = [enc.encode(r.index, data, ev) for r, (data, ev) in zip(rendered, done)]
            t["encode"] = time.perf_counter() - t0
            for e in encoded:
                w.write_frame(e.index, e)
            t["store"] = time.perf_counter() - t0
            t["write"] = t["store"] - t["encode"]
            del encoded
        del rendered, outs, done
        t["pipeline_over_render"] = t["pipeline"] / t["render"]
        t["serial_over_render"] = t["serial"] / t["render"]
        t["cpu_over_render"] = t["pipeline_cpu"] / t["render_cpu"]
        t["pipeline_over_render_pt"] = t["pipeline"] / t["render_pt"]
        t["cpu_over_render_pt"] = t["pipeline_cpu"] / t["render_pt_cpu"]
        reps.append(t)

    def med(key):
        return statistics.median(r[key] for r in reps)

    row = {"benchmark": "pipeline", "scene": scene, "frames": frames, "repeats": repeats,
           "pipeline_fps": frames / med("pipeline"), "render_alone_fps": frames / med("render"),
           "serial_fps": frames / med("serial"),
           "pipeline_over_render": med("pipeline_over_render"), "serial_over_render": med("serial_over_render"),
           "cpu_over_render": med("cpu_over_render"),
           "drjit_threads": dr.thread_count(), "pipeline_drjit_threads": pipe_threads,
           "render_alone_fps_pipeline_threads": frames / med("render_pt"),
           "pipeline_over_render_pipeline_threads": med("pipeline_over_render_pt"),
           "cpu_over_render_pipeline_threads": med("cpu_over_render_pt"),
           "render_cpu_ms_per_frame": 1e3 * med("render_cpu") / frames,
           "pipeline_cpu_ms_per_frame": 1e3 * med("pipeline_cpu") / frames,
           **{f"{k}_ms_per_frame": 1e3 * med(k) / frames
              for k in ("render", "detector", "reconstruct", "store", "encode", "write")},
           "goal_over_render": GOAL_PIPELINE_OVER_RENDER, "goal_fps": GOAL_PIPELINE_FPS}
    row["over_render_met"] = row["pipeline_over_render"] <= GOAL_PIPELINE_OVER_RENDER
    row["fps_met"] = row["pipeline_fps"] >= GOAL_PIPELINE_FPS
    return [row]


def scale_rows(frames: int = 96, scene: str = "elf4_hover_100m", chunk_size: int | None = None,
               encoded: bool = True) -> list[dict]:
    """Dataset generation with 1 and with 2 local Dask workers (one thread each): the
    CPU-bound comparison, on this 2-core machine 2 workers x 1 thread against 1 x 1.

    For each worker count, as ``sim.simulate`` runs it: the cluster starts
    (``cluster_start_s_*``), each worker builds its scene and compiles its kernels on a
    first frame (``warmup_s_*``: together the start-up, ``startup_s_*``), then ``frames``
    frames are timed, received and written to a store (``steady_*``: the rate of a long
    run, where the start-up is amortised). ``steady_speedup_2_over_1`` is the issue's
    measure; ``wall_*`` and ``speedup_2_over_1`` include the start-up (what a run of
    ``frames`` frames costs a user), and ``break_even_frames`` is the sequence length from
    which 2 workers finish first, start-up included.

    CPU: ``worker_cpu_ms_per_frame_*`` (all workers together) and
    ``driver_cpu_ms_per_frame_*`` (this process: scheduler, client and nannies on their
    event loop, receiving and writing the store) over the timed frames;
    ``cpu_share_per_worker_*`` the mean worker's CPU time over the timed wall time (1 = a
    core of its own; on a machine other processes keep busy, well below 1, and then 2
    workers cannot scale: Linux shares the CPU between sessions, not processes, under
    autogroup scheduling); ``cpu_speedup_bound_2_over_1`` the speed-up those CPU times
    allow on 2 free cores, ``2 max(w1, d1) / (w2 + d2)`` (1 worker and the driver side by
    side; 2 workers and the driver sharing the 2 cores). ``load_avg_1min`` the load
    average before each count.

    ``chunk_size``: frames per Dask task, default ``sim.simulate``'s 8, fewer when
    ``frames`` is short (at least 4 tasks per worker, so that the last ones do not leave a
    worker idle). ``encoded`` (default, as ``sim.simulate``): workers return frames
    compressed and hashed (:class:`sim.store.EncodedFrame`).

    Measured (2026-12-17, 96 frames, chunks of 8, 2-core machine shared with other
    sessions; two runs, each with this session's changes undone in the same process
    first): driver 26 / 29 and 23 / 22 ms of CPU per frame (1 / 2 workers) before, 11 / 10.5
    and 9.7 / 9.8 after (:mod:`sim.execution`: Dask's background work, results relayed by
    the scheduler, zarr's I/O loop); workers 128 / 152 and 110 / 123 ms before, 121 / 107
    and 97 / 88 after (the background work of an idle Dask worker, 50 ms a second, lands
    on each frame of a worker that gets a fraction of a core); the CPU bound 1.41 and 1.51
    before, 2.06 and 1.99 after (about 1.83 with the 1-worker CPU per frame on both
    sides: ``2 w1 / (w1 + d2)``). Wall, steady: 1.06 and 1.53 x before, 1.84 and 1.43 x
    after at load average 4-8, where each worker got 0.25-0.5 of a core: on this shared
    machine the wall ratio follows the CPU share the other sessions leave, not the code.
    A third run (load 4-6, 0.27-0.30 of a core per worker with 2): driver 18 / 26 ms before,
    12 / 15 after, workers 102 / 132 and 123 / 137 ms, the CPU bound 1.30 and 1.62, wall
    0.88 and 1.11 x. Start-up 6-12 s with 1 worker, 11-29 s with 2 (both import, build the
    scene and compile at once on the 2 cores).
    """
    import os

    from distributed import wait

    scn = sim.with_overrides(sim.catalog.load(scene), **{"run.frames": frames})
    preflight(scn)
    scenario_json = json.dumps(scn.model_dump(mode="json"))
    if chunk_size is None:
        chunk_size = max(1, min(8, frames // 8))
    idx = list(range(frames))
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for n in (1, 2):
            load = os.getloadavg()[0]
            t0 = time.perf_counter()
            with execution.dask_client(workers=n) as client:
                t_up = time.perf_counter()
                # each worker builds its scene and compiles on a first frame; then the timed run
                wait([client.submit(execution.simulate_chunk, scenario_json, scn.run.seed, [0], client.gmapd_threads,
                                    pure=False, workers=[addr]) for addr in client.scheduler_info()["workers"]])
                t_warm = time.perf_counter()
                w = SequenceWriter(Path(tmp) / f"w{n}", array_specs(scn), frames, store_record(scn))
                cpu0, t1, d0 = client.run(time.process_time), time.perf_counter(), time.process_time()
                for i, data, ev in execution.run(scenario_json, scn.run.seed, idx, client=client,
                                                 chunk_size=chunk_size, encoder=w.encoder() if encoded else None):
                    w.write_frame(i, data, ev)
                cpu1, t2, d1 = client.run(time.process_time), time.perf_counter(), time.process_time()
                w.finish()
                rss = client.run(peak_rss_kib)
            cpu = sum(cpu1[k] - cpu0[k] for k in cpu1)  # all workers' CPU time over the frames
            out[n] = {"cluster_start_s": t_up - t0, "warmup_s": t_warm - t_up, "startup_s": t_warm - t0,
                      "steady_fps": frames / (t2 - t1), "wall_s": (t_warm - t0) + (t2 - t1),
                      "peak_rss_mib_per_worker": max(rss.values()) / 1024,
                      "cpu_share_per_worker": cpu / len(cpu1) / (t2 - t1),
                      "worker_cpu_ms_per_frame": 1e3 * cpu / frames, "driver_cpu_ms_per_frame": 1e3 * (d1 - d0) / frames,
                      "load_avg_1min": load}
    row = {"benchmark": "scale", "scene": scene, "frames": frames, "chunk_size": chunk_size,
           "encoded_on_workers": encoded,
           "steady_fps_1_worker": out[1].pop("steady_fps"), "steady_fps_2_workers": out[2].pop("steady_fps"),
           "wall_1_worker_s": out[1].pop("wall_s"), "wall_2_workers_s": out[2].pop("wall_s")}
    row.update({f"{k}_{n}": v for n in (1, 2) for k, v in out[n].items()})
    row["steady_speedup_2_over_1"] = row["steady_fps_2_workers"] / row["steady_fps_1_worker"]
    row["speedup_2_over_1"] = row["wall_1_worker_s"] / row["wall_2_workers_s"]
    per1, per2 = 1 / row["steady_fps_1_worker"], 1 / row["steady_fps_2_workers"]
    row["break_even_frames"] = (max(0.0, row["startup_s_2"] - row["startup_s_1"]) / (per1 - per2)
                                if per1 > per2 else float("inf"))
    w1, w2, d1, d2 = (row[f"{k}_cpu_ms_per_frame_{n}"] for k, n in (("worker", 1), ("worker", 2), ("driver", 1),
                                                                      ("driver", 2)))
    row["cpu_speedup_bound_2_over_1"] = 2 * max(w1, d1) / (w2 + d2)
    return [row]


def peak_rss_kib() -> int:
    """This process's peak resident set [KiB]: ``VmHWM`` (of this process image alone;
    ``ru_maxrss`` keeps the parent's high-water mark across fork and exec on Linux)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:  # pragma: no cover - no procfs
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


_CHILD = """
import json, resource, sys, tempfile, time, sim
scn = sim.catalog.load(sys.argv[1])
over = json.loads(sys.argv[3])
if over:
    scn = sim.with_overrides(scn, **over)
t0 = time.perf_counter()
with tempfile.TemporaryDirectory() as tmp:
    sim.simulate(scn, tmp + "/s", frames=int(sys.argv[2]), progress=False)
wall = time.perf_counter() - t0
try:  # VmHWM: ru_maxrss would keep the parent's high-water mark across fork and exec
    peak = next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM:"))
except (OSError, StopIteration):
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"peak_kib": peak, "wall_s": wall}))
"""


def memory_rows(counts=(100, 400), scene: str = "elf4_recede_100m_1500m_oracle_gate", overrides: dict | None = None) -> list[dict]:
    """Peak RSS [MiB] of a fresh process simulating N frames (the open-loop, oracle-gated twin
    of the recede flight: ``sim.simulate`` runs open loop only), for each N, as ``sim.simulate``
    runs it in-process. ``overrides``: scenario overrides (e.g. ``{"render.spp": 4}`` for a
    cheaper render of a long sequence; the arrays per frame are the same)."""
    peaks, walls = {}, {}
    for n in counts:
        out = subprocess.run([sys.executable, "-c", _CHILD, scene, str(n), json.dumps(overrides or {})],
                             capture_output=True, text=True, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        peaks[n], walls[n] = r["peak_kib"] / 1024, r["wall_s"]
    a, b = counts
    return [{"benchmark": "memory", "scene": scene, "overrides": json.dumps(overrides or {}),
             **{f"peak_rss_mib_{n}_frames": v for n, v in peaks.items()},
             **{f"wall_s_{n}_frames": v for n, v in walls.items()},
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
    ap.add_argument("--scene", default="elf4_hover_100m",
                    help="catalog scene (an open-loop one: e.g. elf4_long_range_oracle_gate for 1000 pulses)")
    ap.add_argument("--repeats", type=int, default=3, help="side-by-side repeats (medians reported)")
    ap.add_argument("--scale", action="store_true", help="also 1 vs 2 Dask workers")
    ap.add_argument("--scale-frames", type=int, default=96, help="timed frames of the 1 vs 2 workers rows")
    ap.add_argument("--memory", default=None, help="N1,N2: peak memory for two frame counts of the recede sequence")
    ap.add_argument("--json", default=None, help="write rows to this JSON file")
    a = ap.parse_args(argv)
    rows = pipeline_rows(a.frames, scene=a.scene, repeats=a.repeats)
    if a.scale:
        rows += scale_rows(a.scale_frames)
    if a.memory:
        rows += memory_rows(tuple(int(x) for x in a.memory.split(",")))
    print(format_table(rows))
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
