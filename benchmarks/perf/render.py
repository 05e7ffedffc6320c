"""Render-time benchmark of :class:`sim.render.Renderer`.

Default sensor (64 x 64 pixels, 1.8 deg, 400 TDC bins of 500 ps), the target at 51 m.
For each target and mode (full frame / cropped window) a fresh renderer is built and
timed: scene build, first frame (includes Dr.Jit's kernel compilation unless the kernels
are in Dr.Jit's on-disk cache, ``~/.drjit``), then the steady state: the same renderer
with only the target moving (new pose and, for articulated targets, new part time)
every frame, which must compile nothing.

Run ``python -m benchmarks.perf.render [--frames N] [--targets sphere,elf4] [--cold]``;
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
from sim.render import Renderer, target_pose
from sim.scenario import scenario_from_dict

DEFAULT_TARGETS = ("sphere", "elf4")


def _scenario(target: str, spp: int | None):
    tgt = {"model": target, "position_m": [0.0, 51.0, 50.0]}
    if target in ("sphere", "plate"):
        tgt["size_m"] = 0.3
    if target == "elf4":
        tgt["orientation_deg"] = [-90.0, 0.0, 0.0]  # side view, nose east
    data = {"sensor": {}, "laser": {}, "detector": {}, "atmosphere": {}, "target": tgt}
    if spp is not None:
        data["render"] = {"spp": spp}
    return scenario_from_dict(data, source=f"perf:{target}")


def run(*, frames: int = 10, targets=DEFAULT_TARGETS, spp: int | None = None) -> list[dict]:
    """Time the renderer; one row per (target, mode).

    Returns
    -------
    list of dict
        ``target``, ``mode`` ("full" / "crop"), ``window_px`` (side of the rendered
        window), ``spp`` (signal samples per pixel used), ``build_s``, ``first_frame_s``,
        ``steady_frame_s`` (median over ``frames`` moved frames), ``steady_min_s``,
        ``frames``.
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
    return rows


def format_table(rows: list[dict]) -> str:
    head = f"{'target':<8} {'mode':<5} {'window':>6} {'spp':>5} {'build s':>8} {'first s':>8} {'steady s':>9} {'min s':>7}"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['target']:<8} {r['mode']:<5} {r['window_px']:>6} {r['spp']:>5} {r['build_s']:>8.3f} "
                     f"{r['first_frame_s']:>8.3f} {r['steady_frame_s']:>9.4f} {r['steady_min_s']:>7.4f}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--targets", default=",".join(DEFAULT_TARGETS))
    ap.add_argument("--spp", type=int, default=None)
    ap.add_argument("--cold", action="store_true", help="empty Dr.Jit kernel cache (subprocess, fresh HOME)")
    args = ap.parse_args(argv)
    if args.cold:
        with tempfile.TemporaryDirectory() as home:
            cmd = [sys.executable, "-m", "benchmarks.perf.render", "--frames", str(args.frames),
                   "--targets", args.targets] + (["--spp", str(args.spp)] if args.spp else [])
            return subprocess.call(cmd, env={**os.environ, "HOME": home})
    rows = run(frames=args.frames, targets=[t for t in args.targets.split(",") if t], spp=args.spp)
    print(f"renderer, 64 x 64 px, 400 TDC bins, target at 51 m ({os.cpu_count()} CPU cores, Dr.Jit LLVM)")
    print(format_table(rows))
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
