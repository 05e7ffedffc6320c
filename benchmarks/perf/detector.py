"""Detector and reconstruction timings (sim.detector, sim.reconstruct).

One process, identical inputs: a 64 x 64 array, M = 200 pulses, K = 1000 TDC bins of
500 ps (a 75 m gate from 60 m), 0.75 background events per pixel per gate, a 10 x 10
target at 100 m with 1 photoelectron per pulse, the detector's default defects, 300 ps
jitter. Rows:

* ``histogram``: :meth:`Detector.sample_histogram`, without and with 2 % crosstalk;
* ``reference``: the naive per-pulse Bernoulli simulation (every bin of every pixel of
  every pulse; :func:`reference_histogram`), the baseline of the speed-up;
* ``events``: :meth:`Detector.sample_events` (exact crosstalk), cost per pulse;
* ``reconstruct``: :func:`sim.reconstruct.detect_returns` on the frame (every pixel);
* ``range_image``: :func:`sim.reconstruct.range_image`, the pipeline's path (the same
  ranges, from the pixels that pass the significance screen).

Run ``python -m benchmarks.perf.detector [--frames N] [--reference-pulses M]``.

Measured (2026-12-17, 2 cores under load average ~10, CPU time, the old sampler run side
by side in one process on rendered frames of the catalog scenes): ``sample_histogram``
25.4 -> 21.0 ms per elf4_hover_100m frame (4.3e5 detections, 2 % crosstalk), 142 -> 112 ms
per elf4_long_range frame (M = 1000, 2.8e6 detections; 92 -> 65 ms without crosstalk),
by drawing background-only pixels from their jittered law without a jitter draw and
without logarithms (:meth:`sim.detector.Detector._histogram`). What remains is ~25-35 ns
per detection of NumPy passes (Exp(1) draws 7, modulo 2.4, repeats 3, bincount 2, ...):
the floor of a per-detection sampler in NumPy.
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from sim import reconstruct as rc
from sim.constants import C_M_PER_S
from sim.detector import Detector
from sim.scenario import DetectorConfig

N_PIXELS = 64
N_BINS = 1000
PULSES = 200
BG_EVENTS_PER_GATE = 0.75
TARGET_PE = 1.0
TARGET_RANGE_M = 100.0


def setup(*, crosstalk: float = 0.0, mode: str = "histogram"):
    """The benchmark detector and its inputs: ``(detector, signal_photons, background_rate_hz)``."""
    from scipy.special import ndtr

    bin_m = DetectorConfig(tdc_bin_ps=500.0).bin_width_m
    cfg = DetectorConfig(gate_start_m=60.0, gate_width_m=N_BINS * bin_m, pulses_per_frame=PULSES,
                         crosstalk_probability=crosstalk, mode=mode)
    det = Detector(cfg, N_PIXELS, seed=0)
    eff = cfg.pde * cfg.fill_factor
    centre = (2 * TARGET_RANGE_M / C_M_PER_S - cfg.gate_start_s) / cfg.tdc_bin_s
    sigma = 5e-9 / 2.354820045 / cfg.tdc_bin_s
    prof = np.diff(ndtr((np.arange(N_BINS + 1) - centre) / sigma))
    s = np.zeros((N_PIXELS, N_PIXELS, N_BINS), np.float32)
    s[27:37, 27:37] = TARGET_PE / eff * prof
    b = np.full((N_PIXELS, N_PIXELS), BG_EVENTS_PER_GATE / (eff * det.gate_s), np.float32)
    return det, s, b


def reference_histogram(det, signal_photons, background_rate_hz, rng, *, pulses: int | None = None) -> np.ndarray:
    """Naive per-pulse simulation (no crosstalk): for every pulse, a Bernoulli draw in
    every bin of every pixel, the first success is the avalanche, plus a jitter offset
    (difference of two Poisson(s^2/2)); cost ~ M H W K.

    Returns the (H, W, K) histogram of ``pulses`` pulses (default: the detector's M).
    """
    m = det.pulses if pulses is None else pulses
    h, w, k = signal_photons.shape
    q = -np.expm1(-det.mean_events(signal_photons, background_rate_hz)).reshape(h * w, k)
    lam = (det.config.timing_jitter_ps / det.config.tdc_bin_ps) ** 2 / 2
    hist = np.zeros(h * w * k, np.int64)
    pix = np.arange(h * w)
    for _ in range(m):
        hit = rng.random((h * w, k)) < q
        fired = hit.any(axis=1)
        t = hit.argmax(axis=1)
        if lam > 0:
            t = t + rng.poisson(lam, t.size) - rng.poisson(lam, t.size)
        ok = fired & (t >= 0) & (t < k)
        hist += np.bincount(pix[ok] * k + t[ok], minlength=h * w * k)
    return hist.reshape(h, w, k)


def _time(fn, frames):
    out, times = None, []
    for _ in range(frames):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, times


def run(*, frames: int = 10, reference_pulses: int = PULSES) -> list[dict]:
    """Time each sampler and the reconstruction on identical inputs.

    Parameters
    ----------
    frames : int
        Timed frames per row (after one warm-up frame).
    reference_pulses : int
        Pulses actually simulated by the per-pulse reference (its frame time is scaled
        to M = 200; the per-pulse cost is constant).

    Returns
    -------
    list of dict
        ``case``, ``crosstalk``, ``frame_ms`` (median), ``min_ms``, ``per_pulse_us``,
        ``detections`` (per frame), ``speedup`` (reference frame time / this one).
    """
    rows = []
    rng = np.random.default_rng(1)
    for xt in (0.0, 0.02):
        det, s, b = setup(crosstalk=xt)
        det.sample_histogram(s, b, rng)
        hist, times = _time(lambda: det.sample_histogram(s, b, rng), frames)
        rows.append(dict(case="histogram", crosstalk=xt, frame_ms=1e3 * statistics.median(times), min_ms=1e3 * min(times),
                         per_pulse_us=1e6 * statistics.median(times) / PULSES, detections=int(hist.sum())))
    det, s, b = setup(crosstalk=0.0)
    t0 = time.perf_counter()
    ref = reference_histogram(det, s, b, rng, pulses=reference_pulses)
    t_ref = (time.perf_counter() - t0) * PULSES / reference_pulses
    rows.append(dict(case="reference", crosstalk=0.0, frame_ms=1e3 * t_ref, min_ms=1e3 * t_ref,
                     per_pulse_us=1e6 * t_ref / PULSES, detections=int(ref.sum() * PULSES / reference_pulses)))
    for xt in (0.0, 0.02):
        det, s, b = setup(crosstalk=xt, mode="events")
        det.sample_events(s, b, rng)
        ev, times = _time(lambda: det.sample_events(s, b, rng), max(1, frames // 2))
        rows.append(dict(case="events", crosstalk=xt, frame_ms=1e3 * statistics.median(times), min_ms=1e3 * min(times),
                         per_pulse_us=1e6 * statistics.median(times) / PULSES, detections=len(ev)))
    det, s, b = setup(crosstalk=0.02)
    hist = det.sample_histogram(s, b, rng)
    cfg = det.config
    kw = dict(pulses=PULSES, bin_width_s=cfg.tdc_bin_s, gate_start_s=cfg.gate_start_s,
              pulse_sigma_s=5e-9 / 2.354820045, jitter_sigma_s=cfg.timing_jitter_ps * 1e-12)
    rc.detect_returns(hist, **kw)
    _, times = _time(lambda: rc.detect_returns(hist, **kw), frames)
    rows.append(dict(case="reconstruct", crosstalk=0.02, frame_ms=1e3 * statistics.median(times), min_ms=1e3 * min(times),
                     per_pulse_us=float("nan"), detections=int(hist.sum())))
    # the pipeline's path: the significance screen, then detect_returns on the pixels that pass
    _, times = _time(lambda: rc.range_image(hist, **kw), frames)
    rows.append(dict(case="range_image", crosstalk=0.02, frame_ms=1e3 * statistics.median(times), min_ms=1e3 * min(times),
                     per_pulse_us=float("nan"), detections=int(hist.sum())))
    for r in rows:
        r["speedup"] = t_ref * 1e3 / r["frame_ms"] if r["case"] in ("histogram", "events") else float("nan")
        r["ns_per_detection"] = 1e6 * r["frame_ms"] / max(1, r["detections"])
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--reference-pulses", type=int, default=PULSES)
    args = ap.parse_args(argv)
    rows = run(frames=args.frames, reference_pulses=args.reference_pulses)
    print(f"{N_PIXELS}x{N_PIXELS} px, M={PULSES}, K={N_BINS}, {BG_EVENTS_PER_GATE} background events/gate, "
          f"10x10 target at {TARGET_PE} pe/pulse")
    print(f"{'case':<12} {'xt':>5} {'frame ms':>10} {'min ms':>9} {'us/pulse':>9} {'detections':>11} {'ns/det':>7} "
          f"{'speed-up':>9}")
    for r in rows:
        print(f"{r['case']:<12} {r['crosstalk']:>5.2f} {r['frame_ms']:>10.1f} {r['min_ms']:>9.1f} "
              f"{r['per_pulse_us']:>9.1f} {r['detections']:>11d} {r['ns_per_detection']:>7.1f} {r['speedup']:>9.0f}")


if __name__ == "__main__":
    main()
