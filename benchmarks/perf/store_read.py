"""Cost of reading a store with verification (sim.store.StoreReader) against zarr's own
unverified read: ``python -m benchmarks.perf.store_read STORE [REPEATS]``.

Prints, for the arrays the harness loads (everything but the histogram, all frames) and
for the histogram frame by frame, the CPU time per frame of this tree's reader
(each chunk hashed against the manifest, then decoded) and of zarr's ``array[:]`` /
``array[i]`` on the same store (no verification), best of REPEATS.
"""
from __future__ import annotations

import sys
import time

import numpy as np
import zarr

from sim.store import StoreReader

HARNESS = ("intensity", "range_m", "signal_photons", "background_pe", "coverage", "range_map_m", "center_px",
           "corners_px", "true_range_m", "size_body_m", "size_deployed_m", "visible", "time_s", "gate_start_m")


def _best(fn, repeats: int) -> float:
    """Least CPU time (all threads: zarr decodes in a thread pool) of ``repeats`` calls:
    on a shared machine CPU time is what a load average does not inflate."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best


def measure(path, repeats: int = 3) -> dict[str, float]:
    """CPU ms per frame: {harness_verified, harness_zarr, histogram_verified, histogram_zarr}."""
    g = zarr.open_group(str(path), mode="r")
    r = StoreReader(path, g)
    n = r.n_frames
    names = [k for k in HARNESS if k in r.names]
    out = {
        "harness_verified": _best(lambda: [StoreReader(path, g).read_all(k) for k in names], repeats),
        "harness_zarr": _best(lambda: [np.asarray(g[k][:]) for k in names], repeats),
        "histogram_verified": _best(lambda: [r.read("histogram", i) for i in range(n)], repeats),
        "histogram_zarr": _best(lambda: [np.asarray(g["histogram"][i]) for i in range(n)], repeats),
    }
    return {k: 1e3 * v / n for k, v in out.items()}


if __name__ == "__main__":
    res = measure(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 3)
    for k, v in res.items():
        print(f"{k:20s} {v:8.3f} CPU ms/frame")
    print(f"verified / zarr: harness arrays {res['harness_verified'] / res['harness_zarr']:.2f}, "
          f"histogram {res['histogram_verified'] / res['histogram_zarr']:.2f}")
