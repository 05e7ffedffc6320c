"""How much a simulation asks of this machine, estimated before any output: the command
line says how long a run would take and asks for ``--yes`` above :data:`ASK_ABOVE_S`, and
refuses a frame whose histogram alone would not fit in memory.

Time model (one worker)::

    t = frames x (T0_S + pixels^2 x (C_PIXEL_S x (n_bins + pulses) / 600 + C_SAMPLE_S x spp))

Its constants were fitted to ``gmapd simulate`` of the Elf 4 at 51 m on the project's
2-core machine (itself loaded by other jobs) at (pixels, spp) = (32, 16), (64, 64),
(64, 256) and (128, 64), full frames, 400 bins, 200 pulses: 0.43, 0.77, 0.93 and 2.9 s a
frame. The detector's per-pixel work (bins and pulses) dominates the renderer's per-sample
work. It is an order of magnitude, meant to tell minutes from days, not a benchmark
(those live in ``benchmarks/perf``); a cropped render is faster.
"""
from __future__ import annotations

import os

from .detector import histogram_dtype

T0_S = 0.26
"""Fixed cost of a frame [s] (scene update, reconstruction, store)."""
C_PIXEL_S = 1.6e-4
"""Detector and reconstruction cost of one pixel at 400 bins + 200 pulses [s]."""
C_SAMPLE_S = 2.0e-7
"""Renderer cost of one pixel sample [s]."""
ASK_ABOVE_S = 3600.0
"""Runs estimated longer than this [s] need ``--yes`` at the command line."""


def frame_seconds(scn) -> float:
    """Estimated wall time of one frame of ``scn`` on one worker [s]."""
    px = scn.sensor.pixels ** 2
    det = scn.detector
    return T0_S + px * (C_PIXEL_S * (det.n_bins + det.pulses_per_frame) / 600 + C_SAMPLE_S * scn.render.spp)


def frame_bytes(scn) -> int:
    """Bytes of one frame's histogram (pixels x pixels x bins counts) [B]."""
    return scn.sensor.pixels ** 2 * scn.detector.n_bins * histogram_dtype(scn.detector.pulses_per_frame).itemsize


def memory_bytes() -> int | None:
    """Physical memory of this machine [B], or None where it cannot be read."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def human_seconds(s: float) -> str:
    """``s`` [s] as a rounded duration: '40 s', '12 min', '3.5 h', '11 days', '4 years'."""
    for unit, size in (("years", 365.25 * 86400), ("days", 86400), ("h", 3600), ("min", 60)):
        if s >= 2 * size if unit in ("years", "days") else s >= size:
            v = s / size
            return f"{v:.2g} {unit}" if v < 10 else f"{v:.0f} {unit}"
    return f"{s:.0f} s"


def check(scenarios, *, workers: int | None = None, yes: bool = False) -> float:
    """Estimate the run of ``scenarios`` (each simulated for its ``run.frames``) and refuse
    what this machine cannot do in a reasonable time.

    Parameters
    ----------
    scenarios : iterable of Scenario
    workers : Dask workers sharing the frames (None: one)
    yes : run a long job anyway (``--yes``)

    Returns
    -------
    float
        The estimated wall time [s].

    Raises
    ------
    ValueError
        A frame whose histogram exceeds half of this machine's memory (always), or an
        estimate above :data:`ASK_ABOVE_S` without ``yes``; the message gives the estimate.
    """
    scenarios = list(scenarios)
    mem = memory_bytes()
    for scn in scenarios:
        b = frame_bytes(scn)
        if mem is not None and b > mem / 2:
            raise ValueError(
                f"scenario {scn.name}: one frame's histogram ({scn.sensor.pixels} x {scn.sensor.pixels} pixels x "
                f"{scn.detector.n_bins} bins) needs {b / 2**30:.3g} GiB, more than half of this machine's "
                f"{mem / 2**30:.3g} GiB; lower sensor.pixels or detector.gate_width_m")
    total = sum(scn.run.frames * frame_seconds(scn) for scn in scenarios) / max(1, workers or 1)
    if total > ASK_ABOVE_S and not yes:
        what = (f"{scenarios[0].run.frames} frames of {scenarios[0].sensor.pixels} x {scenarios[0].sensor.pixels} "
                f"pixels at {scenarios[0].render.spp} spp" if len(scenarios) == 1
                else f"{len(scenarios)} sequences, {sum(s.run.frames for s in scenarios)} frames in all,")
        on = f" on {workers} workers" if workers and workers > 1 else ""
        raise ValueError(f"{what} would take about {human_seconds(total)} here{on} "
                         f"(estimate; {human_seconds(ASK_ABOVE_S)} needs confirming): pass --yes to run it, "
                         f"or fewer frames (--frames)")
    return total
