"""Render-time benchmark of :class:`sim.render.Renderer`.

Default sensor (64 x 64 pixels, 1.8 deg, 400 TDC bins of 500 ps), the target at 51 m.
For each target and mode (full frame / cropped window) a fresh renderer is built and
timed: scene build, first frame (includes Dr.Jit's kernel compilation unless the kernels
are in Dr.Jit's on-disk cache, ``~/.drjit``), then the steady state: the same renderer
with only the target moving (new pose and, for articulated targets, new part time)
every frame, which must compile nothing.

Then the steady state of a scene's frames (default ``scenes/elf4_hover_100m.toml``, the
frames of :class:`sim.pipeline.FrameSimulator`) with the renderer of before issue 16
(:class:`LegacyRenderer`: mitransient's ``integrator.render`` into its two-channel
``transient_hdr_film`` with the steady image and the develop pass, a float64 copy, a
SciPy ``fftconvolve`` of the pulse, the truth pass traced every frame) side by side with
today's default (own fine-grid film, the single-bounce kernel, the pulse as a banded
matrix over the fine bins that hold photons, the transient and truth rays in one launch,
replayed by ``dr.freeze``) and today's traced every frame (``GMAPD_DR_FREEZE=0``): the
same frames, alternated, wall and CPU time (``time.process_time``, all threads) per
frame, their ratios, and the largest difference of the expected histograms (float
rounding only: the film holds the same samples). :func:`floor_rows` then times the
kernels alone (signal pass, truth pass, both as the renderer launches them) and counts
their rays: the floor under the render's wall time on this machine. :func:`goals` gives
``gmapd perf`` its ``render_steady_ms`` row (after: the default, frozen path).

Run ``python -m benchmarks.perf.render [--frames N] [--targets sphere,elf4] [--scene PATH] [--cold]``;
``--cold`` runs in a subprocess with an empty Dr.Jit cache (a fresh ``HOME``), so the
first frame shows the true compile time.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from sim import targets as target_registry
from sim.pipeline import FrameSimulator
from sim.render import Renderer, target_pose
from sim.scenario import load_scenario, scenario_from_dict

DEFAULT_TARGETS = ("sphere", "elf4")
DEFAULT_SCENE = "scenes/elf4_hover_100m.toml"


class LegacyRenderer(Renderer):
    """The render path of before issue 16, kept here only to be timed against today's.

    mitransient's ``integrator.render`` into its ``transient_hdr_film`` (light and weight
    channels, the steady image, the develop gather), the transient copied to float64,
    the pulse by ``scipy.signal.fftconvolve`` over every fine bin with its round-off
    cut, and the truth pass traced every frame (no ``dr.freeze``)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._freeze = False

    def _frame_inputs(self, sid, seed):
        return {**super()._frame_inputs(sid, seed), "seed_int": int(seed)}

    def _window_kernels(self, w, traced=False):
        sid, dr = self._sensor_ids[w], self._dr

        def window(scene, inputs):
            with dr.suspend_grad():
                _, transient = self.integrator.render(scene, self._sensors[sid], seed=inputs["seed_int"],
                                                      spp=self.spp_for_window(w))
            per_ray = self._truth_pass(sid, w, inputs)
            dr.eval(*per_ray)
            n_s = self.grid_for_window(w) ** 2
            sums = [dr.block_sum(v, n_s) for v in per_ray]
            dr.eval(*sums)
            return transient, sums

        return window

    def _window_photons(self, film, w):
        from scipy.signal import fftconvolve

        x = np.asarray(film, dtype=np.float64)[..., 0].reshape(w * w, self._fine_bins)
        out = np.zeros((w * w, self.n_bins), np.float64)
        rows = np.flatnonzero(x.any(axis=1))
        if len(rows):
            y = fftconvolve(x[rows] * self._t2_fine[None, :], self._kernel[None, :], mode="same", axes=-1)
            y[y < 1e-12 * y.max(axis=1, keepdims=True)] = 0.0  # FFT round-off
            y = y.reshape(len(y), -1, self.time_oversample).sum(axis=-1)
            out[rows] = y[:, self._margin_bins:self._margin_bins + self.n_bins]
        out *= self.photons_per_exposure
        return out.reshape(w, w, self.n_bins).astype(np.float32)


def scene_rows(scene: str = DEFAULT_SCENE, *, frames: int = 20, warmup: int = 3) -> list[dict]:
    """Steady-state render of a scene's frames, before issue 16 against today, side by side.

    Three renderers render the frames ``warmup .. warmup + frames - 1`` of
    :class:`sim.pipeline.FrameSimulator` (pose, gate, seed) in turn, after ``warmup``
    frames each (kernel compilation, the frozen kernels' recordings): before issue 16
    (:class:`LegacyRenderer`), today's traced every frame (``GMAPD_DR_FREEZE=0``), today's
    default (frozen).

    Returns
    -------
    list of dict
        One row: ``mode`` "scene", ``scene``, ``window_px`` (last window), ``frames``,
        ``old_wall_ms`` / ``new_wall_ms`` and ``old_cpu_ms`` / ``new_cpu_ms`` (median
        wall and mean process CPU time per frame [ms]), ``speedup_wall`` /
        ``speedup_cpu`` (old / new), ``traced_wall_ms`` / ``traced_cpu_ms`` and
        ``freeze_gain_cpu`` (today's path without ``dr.freeze``: traced / new), ``max_rel_diff`` (largest |new - old| of the
        expected signal photons over the frames, relative to their largest value) and
        ``recordings`` (of the frozen window kernels, per window size).
    """
    scn = load_scenario(scene)
    sims = {"old": FrameSimulator(scn), "traced": FrameSimulator(scn), "new": FrameSimulator(scn)}
    sims["old"].renderer = LegacyRenderer(scn, sims["old"].target)
    sims["traced"].renderer._freeze = False  # what GMAPD_DR_FREEZE=0 gives
    if not sims["new"].renderer._freeze:
        raise RuntimeError("the default renderer does not freeze its kernels (GMAPD_DR_FREEZE=0 set?)")
    for i in range(warmup):
        for fs in sims.values():
            fs.render(i)
    wall = {k: [] for k in sims}
    cpu = dict.fromkeys(sims, 0.0)
    diff = peak = 0.0
    order = list(sims)
    for i in range(warmup, warmup + frames):
        res = {}
        for name in order[i % 3:] + order[:i % 3]:  # rotate who goes first
            w0, c0 = time.perf_counter(), time.process_time()
            res[name] = sims[name].render(i).result
            wall[name].append(time.perf_counter() - w0)
            cpu[name] += time.process_time() - c0
        a, b = res["old"].signal_photons, res["new"].signal_photons
        diff = max(diff, float(np.abs(a.astype(np.float64) - b).max()))
        peak = max(peak, float(np.abs(a).max()))
    ms_wall = {k: 1e3 * statistics.median(v) for k, v in wall.items()}
    ms_cpu = {k: 1e3 * v / frames for k, v in cpu.items()}
    return [{"target": scn.target.model, "mode": "scene", "scene": scene, "window_px": res["new"].window_px[2],
             "frames": frames, "old_wall_ms": ms_wall["old"], "new_wall_ms": ms_wall["new"],
             "old_cpu_ms": ms_cpu["old"], "new_cpu_ms": ms_cpu["new"],
             "traced_wall_ms": ms_wall["traced"], "traced_cpu_ms": ms_cpu["traced"],
             "speedup_wall": ms_wall["old"] / ms_wall["new"], "speedup_cpu": ms_cpu["old"] / ms_cpu["new"],
             "freeze_gain_cpu": ms_cpu["traced"] / ms_cpu["new"], "max_rel_diff": diff / peak if peak else 0.0,
             "recordings": {w: f.n_recordings for w, f in sims["new"].renderer._kernels.items()}}]


def _timed(fn, n: int) -> tuple[float, float]:
    """Median wall and mean process CPU time [ms] of ``n`` calls ``fn(i)``."""
    wall, c0 = [], time.process_time()
    for i in range(n):
        w0 = time.perf_counter()
        fn(i)
        wall.append(time.perf_counter() - w0)
    return 1e3 * statistics.median(wall), 1e3 * (time.process_time() - c0) / n


def floor_rows(scene: str = DEFAULT_SCENE, *, frames: int = 20) -> list[dict]:
    """The kernels' share of a steady frame of ``scene``, and their rays.

    The frames ``0 .. frames - 1`` of :class:`sim.pipeline.FrameSimulator` are rendered
    once (every window size they use is recorded) and then again, timed: per frame the
    whole frame and, inside it, the window kernels as the renderer launches them
    (:meth:`sim.render.Renderer._run_window_kernels`, waited for with
    ``dr.sync_thread``). On the window size most of them use, the signal pass alone
    (:meth:`sim.render.Renderer._transient`) and the truth pass alone (its per-pixel
    sums), each a ``dr.freeze`` function of its own, are timed ``frames`` times with new
    seeds: the truth pass's share is what sharing the camera rays between the two
    passes could save at most.

    Returns
    -------
    list of dict
        One row, ``mode`` "floor": ``window_px`` (the most used), ``spp``, ``truth_grid``;
        mean rays per frame ``signal_rays`` (camera samples, w^2 spp), ``shadow_rays``
        (one laser shadow ray per camera sample, masked where the camera ray missed),
        ``truth_rays`` (w^2 g^2) and ``sun_rays`` (truth shadow rays towards the sun: as
        many as truth rays under a clear sky, else 0); ``{frame,kernels}_{wall,cpu}_ms``
        (median wall, mean process CPU per frame [ms]), ``{signal,truth,both}_{wall,cpu}_ms``
        (the passes alone and both as launched, per call, on ``window_px``);
        ``shared_rays_saving_cpu_ms`` (both - signal: at most what a truth pass on the
        signal's camera rays would save); ``outside_{wall,cpu}_ms`` (frame - kernels),
        ``cpu_ms_per_mray`` (the kernels' CPU per million rays of all kinds) and
        ``goal_kernel_speedup`` (how much faster the kernels' wall time must get for a
        12 ms frame with the time outside them as it is; inf: that alone exceeds 12 ms).
    """
    import collections

    import drjit as dr

    fs = FrameSimulator(load_scenario(scene))
    r = fs.renderer
    for i in range(frames):
        fs.render(i)
    launch = r._run_window_kernels
    k_wall, k_cpu, used = [], [0.0], []

    def timed_kernels(w, inputs):
        w0, c0 = time.perf_counter(), time.process_time()
        out = launch(w, inputs)
        dr.eval(out)
        dr.sync_thread()
        k_wall.append(time.perf_counter() - w0)
        k_cpu[0] += time.process_time() - c0
        used.append(w)
        return out

    r._run_window_kernels = timed_kernels
    try:
        frame = _timed(fs.render, frames)
    finally:
        del r._run_window_kernels
    w = collections.Counter(used).most_common(1)[0][0]
    sid, g = r._sensor_ids[w], r.grid_for_window(w)
    n_s = g * g

    def run(fn):
        def call(i):
            dr.eval(fn(r.scene, r._frame_inputs(sid, 1000 + i)))
            dr.sync_thread()
        return call

    times = {"frame": frame, "kernels": (1e3 * statistics.median(k_wall), 1e3 * k_cpu[0] / frames)}
    def truth(scene, inputs):
        per_ray = r._truth_pass(sid, w, inputs)
        dr.eval(*per_ray)  # the rays once (as the renderer does), then the sums
        return [dr.block_sum(v, n_s) for v in per_ray]

    recordings = {}
    for name, fn in (("both", None), ("signal", dr.freeze(lambda scene, inputs: r._transient(sid, w, inputs))),
                     ("truth", dr.freeze(truth))):
        if fn is None:  # the renderer's own launch of both, on the same window
            call = lambda i: (dr.eval(r._run_window_kernels(w, r._frame_inputs(sid, 1000 + i))), dr.sync_thread())
        else:
            call = run(fn)
            call(0), call(1)  # recorded, replayed once
            recordings[name] = fn.n_recordings
        times[name] = _timed(call, frames)
    signal_rays = statistics.mean(v * v * r.spp_for_window(v) for v in used)
    truth_rays = statistics.mean(v * v * r.grid_for_window(v) ** 2 for v in used)
    sun_rays = truth_rays if r.sky.sun_irradiance > 0 else 0
    rays = 2 * signal_rays + truth_rays + sun_rays
    row = {"target": r.scenario.target.model, "mode": "floor", "scene": scene, "frames": frames, "window_px": w,
           "windows": dict(collections.Counter(used)), "spp": r.spp_for_window(w), "truth_grid": g,
           "signal_rays": signal_rays, "shadow_rays": signal_rays, "truth_rays": truth_rays, "sun_rays": sun_rays,
           "recordings": recordings}
    for name, (wall, cpu) in times.items():
        row[f"{name}_wall_ms"], row[f"{name}_cpu_ms"] = wall, cpu
    row["shared_rays_saving_cpu_ms"] = row["both_cpu_ms"] - row["signal_cpu_ms"]
    row["outside_cpu_ms"] = row["frame_cpu_ms"] - row["kernels_cpu_ms"]
    row["outside_wall_ms"] = row["frame_wall_ms"] - row["kernels_wall_ms"]
    row["cpu_ms_per_mray"] = row["kernels_cpu_ms"] / (rays / 1e6)
    room = 12.0 - row["outside_wall_ms"]
    row["goal_kernel_speedup"] = row["kernels_wall_ms"] / room if room > 0 else float("inf")
    return [row]


def goals(rows: list[dict]) -> dict[str, dict]:
    """``gmapd perf``'s ``render_steady_ms`` row from :func:`scene_rows` (after: the default,
    frozen path; before: the path of before issue 16, in the same run) and :func:`floor_rows`."""
    out = {}
    floor = next((r for r in rows if r.get("mode") == "floor"), None)
    for r in rows:
        if r.get("mode") != "scene":
            continue
        detail = (f"{r['scene']}, {r['frames']} frames: before = the old path (mitransient film + fftconvolve) "
                  f"in the same run, {r['old_cpu_ms']:.1f} ms CPU; traced every frame (GMAPD_DR_FREEZE=0) "
                  f"{r['traced_wall_ms']:.1f} ms wall, {r['traced_cpu_ms']:.1f} ms CPU")
        if floor:
            detail += (f"; floor: kernels {floor['kernels_wall_ms']:.1f} ms wall / {floor['kernels_cpu_ms']:.1f} ms CPU "
                       f"for {(2 * floor['signal_rays'] + floor['truth_rays'] + floor['sun_rays']) / 1e6:.2f} Mrays "
                       f"({floor['cpu_ms_per_mray']:.0f} ms CPU per Mray), outside them "
                       f"{floor['outside_cpu_ms']:.1f} ms CPU")
        out["render_steady_ms"] = {"after": r["new_wall_ms"], "cpu": r["new_cpu_ms"], "before": r["old_wall_ms"],
                                   "detail": detail}
    if not out:  # no scene rows (a run without the scene): the elf4 per-target row
        for r in rows:
            if r.get("mode") == "crop" and r.get("target") == "elf4":
                out["render_steady_ms"] = {
                    "after": 1e3 * r["steady_frame_s"],
                    "detail": f"elf4 at 51 m, {r['window_px']} px window at {r['spp']} spp, median of "
                              f"{r['frames']} moved frames (min {1e3 * r['steady_min_s']:.1f} ms); first frame "
                              f"{r['first_frame_s']:.2f} s"}
    return out


def _scenario(target: str, spp: int | None):
    """A static scene of built-in ``target`` at 51 m (elf4 side-on; sphere and plate
    0.3 m), with ``render.spp`` = ``spp`` when given."""
    tgt = {"model": target, "position_m": [0.0, 51.0, 50.0]}
    if target in ("sphere", "plate"):
        tgt["size_m"] = 0.3
    if target == "elf4":
        tgt["orientation_deg"] = [-90.0, 0.0, 0.0]  # side view, nose east
    data = {"sensor": {}, "laser": {}, "detector": {}, "atmosphere": {}, "target": tgt}
    if spp is not None:
        data["render"] = {"spp": spp}
    return scenario_from_dict(data, source=f"perf:{target}")


def run(*, frames: int = 10, targets=DEFAULT_TARGETS, spp: int | None = None,
        scene: str | None = DEFAULT_SCENE) -> list[dict]:
    """Time the renderer; one row per (target, mode), then :func:`scene_rows` of ``scene``
    (over ``2 * frames`` frames; None: none).

    Returns
    -------
    list of dict
        ``target``, ``mode`` ("full" / "crop"), ``window_px`` (side of the rendered
        window), ``spp`` (signal samples per pixel used), ``build_s``, ``first_frame_s``,
        ``steady_frame_s`` (median over ``frames`` moved frames), ``steady_min_s``,
        ``frames``; then the rows of :func:`scene_rows` (``mode`` "scene") and
        :func:`floor_rows` (``mode`` "floor").
    """
    rows = []
    for name in targets:
        if name not in target_registry.names():
            continue
        scn = _scenario(name, spp)
        for mode in ("full", "crop"):
            crop = mode == "crop"
            t0 = time.perf_counter()
            r = Renderer(scn)
            build = time.perf_counter() - t0
            pose = target_pose(scn)
            t0 = time.perf_counter()
            res = r.render(pose, seed=0, crop=crop)
            first = time.perf_counter() - t0
            times = []
            for i in range(1, frames + 1):
                p = pose.copy()
                p[:3, 3] += [0.01 * i, 0.0, -0.007 * i]  # ~0.2 px per frame
                t0 = time.perf_counter()
                res = r.render(p, t_s=i * 1e-3, seed=i, crop=crop)
                times.append(time.perf_counter() - t0)
            w = res.window_px[2]
            rows.append({"target": name, "mode": mode, "window_px": w, "spp": r.spp_for_window(w),
                         "build_s": build, "first_frame_s": first,
                         "steady_frame_s": statistics.median(times), "steady_min_s": min(times),
                         "frames": frames})
    if scene:
        rows += scene_rows(scene, frames=2 * frames)
        rows += floor_rows(scene, frames=2 * frames)
    return rows


def format_table(rows: list[dict]) -> str:
    head = f"{'target':<8} {'mode':<5} {'window':>6} {'spp':>5} {'build s':>8} {'first s':>8} {'steady s':>9} {'min s':>7}"
    lines = [head, "-" * len(head)]
    for r in rows:
        if r["mode"] in ("scene", "floor"):
            continue
        lines.append(f"{r['target']:<8} {r['mode']:<5} {r['window_px']:>6} {r['spp']:>5} {r['build_s']:>8.3f} "
                     f"{r['first_frame_s']:>8.3f} {r['steady_frame_s']:>9.4f} {r['steady_min_s']:>7.4f}")
    for r in rows:
        if r["mode"] == "scene":
            lines.append(f"\n{r['scene']}, {r['frames']} frames ({r['window_px']} px window), per frame: "
                         f"before issue 16 {r['old_wall_ms']:.1f} ms wall / {r['old_cpu_ms']:.1f} ms CPU, "
                         f"now {r['new_wall_ms']:.1f} ms wall / {r['new_cpu_ms']:.1f} ms CPU: "
                         f"{r['speedup_wall']:.2f} x wall, {r['speedup_cpu']:.2f} x CPU; without dr.freeze "
                         f"{r['traced_wall_ms']:.1f} ms wall / {r['traced_cpu_ms']:.1f} ms CPU "
                         f"(freeze gives {r['freeze_gain_cpu']:.2f} x CPU); "
                         f"expected histograms within {r['max_rel_diff']:.1e} of the largest bin; "
                         f"frozen kernel recordings {r['recordings']}")
        if r["mode"] == "floor":
            lines.append(
                f"\nfloor, {r['frames']} frames (windows {r['windows']}), rays per frame: signal {r['signal_rays']:.0f} "
                f"camera + {r['shadow_rays']:.0f} shadow, truth {r['truth_rays']:.0f} + {r['sun_rays']:.0f} sun; "
                f"alone on the {r['window_px']} px window: "
                f"signal pass {r['signal_wall_ms']:.1f} ms wall / {r['signal_cpu_ms']:.1f} ms CPU, truth pass "
                f"{r['truth_wall_ms']:.1f} / {r['truth_cpu_ms']:.1f}, both {r['both_wall_ms']:.1f} / {r['both_cpu_ms']:.1f} "
                f"(sharing the camera rays would save at most {r['shared_rays_saving_cpu_ms']:.1f} ms CPU); in the frames, the kernels {r['kernels_wall_ms']:.1f} / "
                f"{r['kernels_cpu_ms']:.1f} ({r['cpu_ms_per_mray']:.1f} ms CPU per Mray), the whole frame "
                f"{r['frame_wall_ms']:.1f} / {r['frame_cpu_ms']:.1f}, outside the kernels "
                f"{r['outside_wall_ms']:.1f} ms wall / {r['outside_cpu_ms']:.1f} ms CPU; a 12 ms frame needs the "
                f"kernels {r['goal_kernel_speedup']:.1f} x faster")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--targets", default=",".join(DEFAULT_TARGETS))
    ap.add_argument("--spp", type=int, default=None)
    ap.add_argument("--scene", default=DEFAULT_SCENE, help="scene of the before/after steady-state rows ('' for none)")
    ap.add_argument("--cold", action="store_true", help="empty Dr.Jit kernel cache (subprocess, fresh HOME)")
    args = ap.parse_args(argv)
    if args.cold:
        with tempfile.TemporaryDirectory() as home:
            cmd = [sys.executable, "-m", "benchmarks.perf.render", "--frames", str(args.frames),
                   "--targets", args.targets, "--scene", args.scene] + (["--spp", str(args.spp)] if args.spp else [])
            return subprocess.call(cmd, env={**os.environ, "HOME": home})
    rows = run(frames=args.frames, targets=[t for t in args.targets.split(",") if t], spp=args.spp,
               scene=args.scene or None)
    print(f"renderer, 64 x 64 px, 400 TDC bins, target at 51 m ({os.cpu_count()} CPU cores, Dr.Jit LLVM)")
    print(format_table(rows))
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
