"""Sequence pipeline against its floor, and scaling.

Rows (no asserts; ratios measured side by side in one process):

* ``pipeline``: frames per second of the whole chain (pose, render, detector,
  reconstruction, store write) as ``sim.simulate`` runs it in-process (the next frames
  render here while finishing processes finish the previous ones), against Mitsuba's
  render alone on the same frames and renderer (the floor), beside the previous thread
  pipeline, the strictly serial chain and the per-stage split; ``goals()`` gives the
  issue's rows. Goals: within 1.3 x of the render; 30 frames/s on ``elf4_hover_100m``,
  20 at long range (``--scene elf4_long_range_oracle_gate``, 1000 pulses).
* ``scale``: wall time of the same frames with 1 and with 2 local Dask workers, the
  steady-state rate once every worker runs, and the peak memory per worker.
* ``memory``: peak RSS of a child process simulating N frames of the recede sequence,
  for two N (flat memory means the ratio stays near 1). Measured (2026-12-13,
  ``memory_rows((1000, 4000), overrides={"render.spp": 4})``, 2 busy cores): 323 MiB at
  1000 frames, 319 MiB at 4000 (ratio 0.99; goal <= 1.1), 520 s and 1019 s.

``python -m benchmarks.perf.pipeline [--frames N] [--repeats R] [--scene S] [--scale] [--memory N1,N2]``;
``--profile``: pyinstrument profiles of steady-state frames before and after (:func:`profile_frames`).

Before (thread pipeline; pyinstrument, elf4_hover_100m, 64 x 64 x 400, idle machine, ms
per frame): render 37 wall / 72 CPU at 2 Dr.Jit threads, 45 at 1; detector 20,
reconstruction 16, encode 5 + write 2. Mitsuba holds the GIL ~46 % of its render, so a
finishing thread ran at about half speed beside it: the pipeline was near the serial
chain, ~2.4 x the render.

Now (2026-12-17, load average 4-6 on the 2 cores from other work, ``--frames 20``, 3
repeats; a second run at load 2.4-5.4 gave hover 6.0 against 5.0 frames/s, long range a
paired process/thread wall ratio of 0.79, CPU per frame within 5 % of these): the finish
runs in finishing processes (:mod:`sim.finish_process`), with a GIL of their own. Hover:
11.9 frames/s against 11.1 for the thread pipeline in the same run (render alone 19.8);
CPU per frame 49 ms here (render at 1 thread 44, write 5) + 45 ms in the finishing
processes, so on 2 free cores the work allows 21 frames/s, and 1.3 x of the 2-thread
render (61 ms CPU) would need the render's CPU itself lower. Long range (1000 pulses):
5.7 frames/s against 3.1 (1.8 x); CPU per frame 43 ms here + 121 ms finishing (the
detector draws ~2.8 M first detections a frame: 2.8 M exponentials are 36 ms of NumPy's
generator alone), 12 frames/s allowed on 2 free cores: the detector is the floor.
"""
from __future__ import annotations

import argparse
import json
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import sim
from sim import execution, reconstruct
from sim.constants import C_M_PER_S
from sim.finish import frame_rng
from sim.finish_process import pack, unpack
from sim.pipeline import FrameSimulator, array_specs, preflight
from sim.simulate import store_record
from sim.store import SequenceWriter

GOAL_PIPELINE_OVER_RENDER = 1.3
GOAL_PIPELINE_FPS = 30.0
GOAL_PIPELINE_FPS_LONG_RANGE = 20.0


def thread_pipelined(sim, indices):
    """The previous in-process pipeline, kept here as the "before" path of
    :func:`pipeline_rows`: the next frame renders in a background thread of this process
    while this one is finished (detector, reconstruction) in the calling thread; yields
    (index, arrays, events). Dr.Jit at one fewer thread than the usable cores."""
    import queue
    import threading

    import drjit as dr

    before = dr.thread_count()
    dr.set_thread_count(max(1, execution.usable_cores() - 1))
    q: queue.Queue = queue.Queue(maxsize=1)
    stop = threading.Event()
    done = object()

    def put(item) -> bool:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        try:
            for i in indices:
                if stop.is_set() or not put(sim.render(i)):
                    return
        except BaseException as exc:  # handed to the consumer, raised there
            put(exc)
            return
        put(done)

    worker = threading.Thread(target=produce, name="gmapd-render", daemon=True)
    worker.start()
    try:
        while True:
            item = q.get()
            if item is done:
                return
            if isinstance(item, BaseException):
                raise item
            yield (item.index, *sim.finish(item.index, item))
    finally:
        stop.set()
        worker.join()
        dr.set_thread_count(before)


def _cpu_s(proc) -> float:
    t = proc.cpu_times()
    return t.user + t.system


def _timed_run(frames_in, writer, n_frames: int, *, child: bool) -> dict:
    """Write the frames of ``frames_in`` with ``writer``; the steady state is timed from the
    second frame handed over to the last (start-up, and the finishing process's start,
    excluded): wall, this process's CPU (all threads) and, ``child``, the finishing
    processes' CPU over the same span."""
    import psutil

    me = psutil.Process()
    marks = []
    procs = []
    for n, (i, data, ev) in enumerate(frames_in):
        writer.write_frame(i, data, ev)
        if n == 1 and child:
            procs = [k for k in me.children() if "sim.finish_process" in " ".join(k.cmdline())]
        if n in (1, n_frames - 1):  # before the frame source ends (and its processes with it)
            marks.append((time.perf_counter(), time.process_time(), sum(_cpu_s(p) for p in procs)))
    (t0, c0, k0), (t1, c1, k1) = marks[0], marks[-1]
    return {"wall": t1 - t0, "cpu": c1 - c0, "child_cpu": k1 - k0}


def pipeline_rows(frames: int = 40, scene: str = "elf4_hover_100m", repeats: int = 3) -> list[dict]:
    """Pipeline vs render-alone on the same frames (first frame excluded: JIT warm-up).

    Each repeat times, side by side in this process, interleaved: the render alone (pose +
    Mitsuba) at the default Dr.Jit thread count and at the pipeline's (one core fewer);
    the in-process pipeline as ``sim.simulate`` runs it (:func:`sim.execution.pipelined`:
    the next frames render here while finishing processes, one per usable core, run the
    detector, the reconstruction and the store's encoding; this process writes the bytes),
    the previous
    pipeline (:func:`thread_pipelined`: the finish in this process's thread, the render in
    another, sharing the GIL), the same chain strictly one stage after the other
    (``serial``), and each later stage alone (detector, reconstruction, encode, write, on
    that repeat's renders). The two pipelines are timed in steady state, from their third
    frame to the last (``frames - 2`` frames; the finishing processes' start-up, ~1-3 s of
    imports while the first frames render, is reported apart as ``startup_s``); the
    render alone on the same frames. Figures are medians over the repeats; ratios are
    taken within a repeat. CPU: ``*_cpu_ms_per_frame`` is this process's CPU time (all
    threads) and, for the process pipeline, ``child_cpu_ms_per_frame`` the finishing
    processes'; ``cpu_over_render`` (all processes) over the render's CPU is what the
    wall-clock ratio tends to on cores that other processes keep busy, and
    ``cpu_bound_fps`` = cores / (parent + child CPU per frame) the rate the work allows
    on the usable cores when nothing else runs. ``load_avg_1min`` the load at the end.
    """
    import os
    import statistics

    import drjit as dr

    if frames < 3:
        raise ValueError(f"frames: the pipelines' steady state needs >= 3 frames, got {frames}")
    scn = sim.with_overrides(sim.catalog.load(scene), **{"run.frames": frames + 1})
    fs = FrameSimulator(scn)
    fs.frame(0)  # compile
    det = scn.detector
    pipe_threads = max(1, execution.usable_cores() - 1)
    idx = list(range(1, frames + 1))
    steady = frames - 2  # frames timed in the pipelines' steady state: the third to the last
    load0 = os.getloadavg()[0]
    reps = []
    for rep in range(repeats):
        t = {}
        t0, c0 = time.perf_counter(), time.process_time()
        rendered = [fs.render(i) for i in idx]
        t["render"], t["render_cpu"] = time.perf_counter() - t0, time.process_time() - c0
        # the render alone at the pipeline's Dr.Jit thread count (one core left to the finish)
        before = dr.thread_count()
        dr.set_thread_count(pipe_threads)
        t0, c0 = time.perf_counter(), time.process_time()
        for i in idx:
            fs.render(i)
        t["render_pt"], t["render_pt_cpu"] = time.perf_counter() - t0, time.process_time() - c0
        dr.set_thread_count(before)
        with tempfile.TemporaryDirectory() as tmp:
            # as sim.simulate runs it: finished and encoded in the finishing process
            w = SequenceWriter(Path(tmp) / "p", array_specs(scn), frames + 1, store_record(scn))
            t0 = time.perf_counter()
            r = _timed_run(execution.pipelined(fs, idx, encoder=w.encoder()), w, len(idx), child=True)
            t["pipeline_total"] = time.perf_counter() - t0
            t["pipeline"], t["pipeline_cpu"], t["child_cpu"] = r["wall"], r["cpu"], r["child_cpu"]
            # the previous in-process pipeline: the finish in a thread of this process
            w = SequenceWriter(Path(tmp) / "t", array_specs(scn), frames + 1, store_record(scn))
            enc = w.encoder()
            r = _timed_run(((i, enc.encode(i, d, e), None) for i, d, e in thread_pipelined(fs, idx)), w, len(idx), child=False)
            t["thread"], t["thread_cpu"] = r["wall"], r["cpu"]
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
        per = frames / steady  # render alone: all frames; pipelines: the steady ones
        t["startup"] = t["pipeline_total"] - t["pipeline"] * frames / steady
        t["pipeline_over_render"] = t["pipeline"] * per / t["render"]
        t["thread_over_render"] = t["thread"] * per / t["render"]
        t["serial_over_render"] = t["serial"] / t["render"]
        t["cpu_over_render"] = (t["pipeline_cpu"] + t["child_cpu"]) * per / t["render_cpu"]
        t["thread_cpu_over_render"] = t["thread_cpu"] * per / t["render_cpu"]
        t["pipeline_over_render_pt"] = t["pipeline"] * per / t["render_pt"]
        t["process_over_thread"] = t["pipeline"] / t["thread"]
        reps.append(t)

    def med(key):
        return statistics.median(r[key] for r in reps)

    cores = execution.usable_cores()
    row = {"benchmark": "pipeline", "scene": scene, "frames": frames, "repeats": repeats,
           "pipeline": "process", "pipeline_fps": steady / med("pipeline"), "render_alone_fps": frames / med("render"),
           "thread_pipeline_fps": steady / med("thread"), "serial_fps": frames / med("serial"),
           "pipeline_over_render": med("pipeline_over_render"), "thread_over_render": med("thread_over_render"),
           "process_over_thread": med("process_over_thread"), "serial_over_render": med("serial_over_render"),
           "cpu_over_render": med("cpu_over_render"), "thread_cpu_over_render": med("thread_cpu_over_render"),
           "drjit_threads": dr.thread_count(), "pipeline_drjit_threads": pipe_threads,
           "render_alone_fps_pipeline_threads": frames / med("render_pt"),
           "pipeline_over_render_pipeline_threads": med("pipeline_over_render_pt"),
           "render_cpu_ms_per_frame": 1e3 * med("render_cpu") / frames,
           "render_pt_cpu_ms_per_frame": 1e3 * med("render_pt_cpu") / frames,
           "pipeline_cpu_ms_per_frame": 1e3 * med("pipeline_cpu") / steady,
           "child_cpu_ms_per_frame": 1e3 * med("child_cpu") / steady,
           "thread_cpu_ms_per_frame": 1e3 * med("thread_cpu") / steady,
           "startup_s": med("startup"),
           **{f"{k}_ms_per_frame": 1e3 * med(k) / frames
              for k in ("render", "render_pt", "detector", "reconstruct", "store", "encode", "write")},
           "cores": cores, "load_avg_1min_start": load0, "load_avg_1min": os.getloadavg()[0],
           "goal_over_render": GOAL_PIPELINE_OVER_RENDER, "goal_fps": goal_fps(scene)}
    row["cpu_bound_fps"] = cores * 1e3 / (row["pipeline_cpu_ms_per_frame"] + row["child_cpu_ms_per_frame"])
    row["over_render_met"] = row["pipeline_over_render"] <= GOAL_PIPELINE_OVER_RENDER
    row["fps_met"] = row["pipeline_fps"] >= row["goal_fps"]
    return [row]


def goal_fps(scene: str) -> float:
    """The issue's frames/s goal of the pipeline on ``scene``: 20 at long range (1000
    pulses), 30 otherwise (``elf4_hover_100m``, 200 pulses)."""
    return GOAL_PIPELINE_FPS_LONG_RANGE if "long_range" in scene else GOAL_PIPELINE_FPS


def goals(rows: list[dict]) -> dict[str, dict]:
    """The issue's rows ``pipeline_over_render``, ``pipeline_fps_hover`` and
    ``pipeline_fps_long_range`` from :func:`pipeline_rows`' rows (the process pipeline;
    before = the thread pipeline in the same run). Rows of other benchmarks of this module
    are left to :func:`benchmarks.perf.suite.fallback_goals`."""
    out = {}
    for r in rows:
        if r.get("benchmark") != "pipeline" or "thread_over_render" not in r:
            continue
        scene = r["scene"]
        load = f"load average {r['load_avg_1min_start']:.1f}-{r['load_avg_1min']:.1f} on {r['cores']} cores"
        cpu = (f"CPU per frame: this process (render, write) {r['pipeline_cpu_ms_per_frame']:.0f} ms + finishing processes "
               f"{r['child_cpu_ms_per_frame']:.0f} ms (render alone {r['render_cpu_ms_per_frame']:.0f} ms at "
               f"{r['drjit_threads']} threads, {r['render_pt_cpu_ms_per_frame']:.0f} at {r['pipeline_drjit_threads']}); "
               f"the CPU allows {r['cpu_bound_fps']:.1f} frames/s on {r['cores']} free cores")
        if scene == "elf4_hover_100m":
            out["pipeline_over_render"] = {
                "after": r["pipeline_over_render"], "cpu": r["cpu_over_render"], "before": r["thread_over_render"],
                "detail": f"{scene}, wall, steady state of {r['frames'] - 2} frames; before = the thread pipeline in "
                          f"the same run (CPU {r['thread_cpu_over_render']:.2f} x); serial chain "
                          f"{r['serial_over_render']:.2f} x; {cpu}; {load}"}
        key = "pipeline_fps_long_range" if "long_range" in scene else "pipeline_fps_hover" \
            if scene == "elf4_hover_100m" else None
        if key:
            out[key] = {
                "after": r["pipeline_fps"], "before": r["thread_pipeline_fps"],
                "detail": f"{scene}, steady state of {r['frames'] - 2} frames; before = the thread pipeline in the "
                          f"same run (wall of the process pipeline over the thread pipeline's, paired within "
                          f"each repeat: {r['process_over_thread']:.2f} x); render alone {r['render_alone_fps']:.1f} frames/s; per frame: detector "
                          f"{r['detector_ms_per_frame']:.0f} ms, reconstruction {r['reconstruct_ms_per_frame']:.0f} "
                          f"ms, encode {r['encode_ms_per_frame']:.0f} ms; {cpu}; finishing processes' start-up "
                          f"{r['startup_s']:.1f} s; {load}"}
    return out


def profile_frames(frames: int = 12, scene: str = "elf4_hover_100m") -> str:
    """pyinstrument profiles of steady-state whole frames: before (the serial chain, which
    the thread pipeline costs: render, finish, encode, write in one thread), after (the
    process pipeline: this process's main thread; and the finishing process's work per
    frame, unpickle, unpack, finish, encode, pickle, profiled here). Each: wall and CPU
    per frame, the stages' inclusive shares and the top functions by own time."""
    from pyinstrument import Profiler  # the optional "perf" dependency

    n = int(frames)
    scn = sim.with_overrides(sim.catalog.load(scene), **{"run.frames": 3 * n + 3})
    fs = FrameSimulator(scn)
    fs.frame(0)  # compile
    stages = ("FrameSimulator.render", "Detector.sample", "range_image", "FrameEncoder.encode",
              "SequenceWriter.write_frame", "FinishProcess.receive", "FinishProcess.submit", "unpack")
    out = []

    def show(title, prof, count):
        root = prof.last_session.root_frame()
        total = root.time
        own, incl = {}, {}

        def walk(f, stack, parent):
            short = (f"{f.class_name}." if getattr(f, "class_name", None) else "") + f.function
            if f.function == "[self]":
                own[parent] = own.get(parent, 0) + f.time
                return
            name = f"{short} ({f.file_path_short}:{f.line_no})"
            own[name] = own.get(name, 0) + f.time - sum(c.time for c in f.children)
            if short in stages and short not in stack:
                incl[short] = incl.get(short, 0) + f.time
            for c in f.children:
                walk(c, stack | {short}, name)

        walk(root, frozenset(), "root")
        out.append(f"== {title}: {1e3 * total / count:.1f} ms wall, {1e3 * prof.last_session.cpu_time / count:.1f} ms "
                   f"CPU (this thread) per frame, {count} frames")
        out.append("   stages: " + ", ".join(f"{k} {100 * v / total:.0f} %" for k, v in
                                            sorted(incl.items(), key=lambda x: -x[1])))
        out.extend(f"   {100 * v / total:5.1f} %  {k}" for k, v in sorted(own.items(), key=lambda x: -x[1])[:12])

    with tempfile.TemporaryDirectory() as tmp:
        w = SequenceWriter(Path(tmp) / "a", array_specs(scn), 3 * n + 3, store_record(scn))
        enc = w.encoder()
        p = Profiler(interval=0.0005)
        p.start()
        for i in range(1, n + 1):
            w.write_frame(i, enc.encode(i, *fs.frame(i)))
        p.stop()
        show("before: serial whole frame (render, finish, encode, write; one thread)", p, n)
        w = SequenceWriter(Path(tmp) / "b", array_specs(scn), 3 * n + 3, store_record(scn))
        frames_in = execution.pipelined(fs, range(n + 1, 2 * n + 5), encoder=w.encoder())
        for _ in range(2):  # the finishing processes started and warm
            w.write_frame(*next(frames_in))
        p = Profiler(interval=0.0005)
        p.start()
        for _ in range(n):
            w.write_frame(*next(frames_in))
        p.stop()
        show("after: process pipeline, this process (render, submit, receive, write)", p, n)
        for item in frames_in:
            w.write_frame(*item)
        msgs = [pickle.dumps(("frame", pack(fs.render(i), signal_in_window=not fs.renderer.blur_on)), protocol=5)
                for i in range(2 * n + 5, 3 * n + 3)]
        p = Profiler(interval=0.0005)
        p.start()
        for m in msgs:
            r = unpack(pickle.loads(m)[1])
            data, ev = fs.finish(r.index, r)
            pickle.dumps(("frame", (r.index, enc.encode(r.index, data, ev), None)), protocol=5)
        p.stop()
        show("after: a finishing process's work per frame (profiled in this process)", p, len(msgs))
    return "\n".join(out)


def scale_rows(frames: int = 24, scene: str = "elf4_hover_100m", chunk_size: int = 2, encoded: bool = True) -> list[dict]:
    """Dataset generation with 1 and 2 local Dask workers.

    ``wall_*`` is what a user sees (cluster start and each worker's scene build and
    first-frame JIT included); ``steady_*`` the frames per second once every worker has
    built its scene and compiled (the rate of a long run, where start-up is amortised);
    ``peak_rss_mib_per_worker`` the largest worker's peak RSS; ``cpu_share_per_worker``
    the mean worker's CPU time over the wall time of its frames (1 = a core of its own;
    well below 1 on a machine that other processes keep busy, where 2 workers cannot
    scale: Linux shares the CPU between sessions, not processes, under autogroup
    scheduling); ``worker_cpu_ms_per_frame`` / ``driver_cpu_ms_per_frame`` the CPU time per
    frame of the workers (all together) and of the driver (receiving, writing the store,
    as ``sim.simulate`` does), and ``cpu_speedup_bound_2_over_1`` the speed-up they allow
    on 2 free cores, ``2 max(w1, d1) / (w2 + d2)``. ``encoded`` (default, as
    ``sim.simulate``): workers return frames compressed and hashed
    (:class:`sim.store.EncodedFrame`), so the driver only writes bytes: driver CPU 17 ms
    per frame under load average 9 (28-39 ms before, arrays received and written), the
    CPU bound 1.61 x; the wall ratio is set by the CPU share the machine leaves.
    """
    scn = sim.with_overrides(sim.catalog.load(scene), **{"run.frames": frames})
    preflight(scn)
    scenario_json = json.dumps(scn.model_dump(mode="json"))
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for n in (1, 2):
            t0 = time.perf_counter()
            with execution.dask_client(workers=n) as client:
                # each worker builds its scene and compiles on a first frame; then the timed run
                from distributed import wait

                wait([client.submit(execution.simulate_chunk, scenario_json, scn.run.seed, [0], client.gmapd_threads,
                                    pure=False, workers=[addr]) for addr in client.scheduler_info()["workers"]])
                w = SequenceWriter(Path(tmp) / f"w{n}", array_specs(scn), frames, store_record(scn))
                arrivals = []
                cpu0, t1, d0 = client.run(time.process_time), time.perf_counter(), time.process_time()
                for i, data, ev in execution.run(scenario_json, scn.run.seed, list(range(frames)), client=client,
                                                 chunk_size=chunk_size, encoder=w.encoder() if encoded else None):
                    w.write_frame(i, data, ev)
                    arrivals.append(time.perf_counter())
                cpu1, t2, d1 = client.run(time.process_time), time.perf_counter(), time.process_time()
                w.finish()
                rss = client.run(peak_rss_kib)
            wall = time.perf_counter() - t0
            steady = frames / (t2 - t1)
            cpu = sum(cpu1[k] - cpu0[k] for k in cpu1)  # all workers' CPU time over the frames
            out[n] = (wall, steady, max(rss.values()) / 1024, cpu / len(cpu1) / (t2 - t1), cpu / frames,
                      (d1 - d0) / frames)
    return [{"benchmark": "scale", "scene": scene, "frames": frames, "chunk_size": chunk_size, "encoded_on_workers": encoded,
             "wall_1_worker_s": out[1][0], "wall_2_workers_s": out[2][0], "speedup_2_over_1": out[1][0] / out[2][0],
             "steady_fps_1_worker": out[1][1], "steady_fps_2_workers": out[2][1],
             "steady_speedup_2_over_1": out[2][1] / out[1][1],
             "peak_rss_mib_per_worker_1": out[1][2], "peak_rss_mib_per_worker_2": out[2][2],
             "cpu_share_per_worker_1": out[1][3], "cpu_share_per_worker_2": out[2][3],
             "worker_cpu_ms_per_frame_1": 1e3 * out[1][4], "worker_cpu_ms_per_frame_2": 1e3 * out[2][4],
             "driver_cpu_ms_per_frame_1": 1e3 * out[1][5], "driver_cpu_ms_per_frame_2": 1e3 * out[2][5],
             # on 2 free cores: 1 worker and the driver run side by side; 2 workers and the
             # driver share the 2 cores
             "cpu_speedup_bound_2_over_1": 2 * max(out[1][4], out[1][5]) / (out[2][4] + out[2][5])}]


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
    ap.add_argument("--memory", default=None, help="N1,N2: peak memory for two frame counts of the recede sequence")
    ap.add_argument("--json", default=None, help="write rows to this JSON file")
    ap.add_argument("--profile", action="store_true", help="print pyinstrument profiles of steady-state frames instead")
    a = ap.parse_args(argv)
    if a.profile:
        print(profile_frames(12, scene=a.scene))
        return 0
    rows = pipeline_rows(a.frames, scene=a.scene, repeats=a.repeats)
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
