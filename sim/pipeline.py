"""The per-frame physics chain: pose -> render -> Gm-APD detector -> reconstruction -> truth.

:func:`array_specs` says what one frame stores; :class:`FrameSimulator` computes it.
"""
from __future__ import annotations

import numpy as np

from .scenario import Scenario
from .store import ArraySpec

NAN = float("nan")


def histogram_dtype(pulses_per_frame: int) -> str:
    return "u2" if pulses_per_frame < 2**16 else "u4"


def array_specs(scn: Scenario) -> list[ArraySpec]:
    """The per-frame arrays of a store (shapes exclude the frame axis).

    ``intensity`` detections per pixel; ``range_m`` reconstructed range (NaN: no return);
    ``signal_photons`` expected signal photoelectrons per pulse (truth); ``background_pe``
    expected background + dark primary events per gate (truth); ``histogram`` TDC counts
    (H, W, K); ``coverage`` pixel fraction covered by the target; ``range_map_m`` true
    range per pixel; ``center_px``, ``corners_px`` projected centre and rotated box;
    ``true_range_m``; ``size_body_m``, ``size_deployed_m`` (W, H) [m]; ``visible``;
    ``time_s`` frame mid-time; ``gate_start_m`` the gate used for the frame.
    """
    n = scn.sensor.pixels
    k = scn.detector.n_bins
    return [
        ArraySpec("intensity", (n, n), "f4", 0),
        ArraySpec("range_m", (n, n), "f4", NAN),
        ArraySpec("signal_photons", (n, n), "f4", 0),
        ArraySpec("background_pe", (n, n), "f4", 0),
        ArraySpec("histogram", (n, n, k), histogram_dtype(scn.detector.pulses_per_frame), 0),
        ArraySpec("coverage", (n, n), "f4", 0),
        ArraySpec("range_map_m", (n, n), "f4", NAN),
        ArraySpec("center_px", (2,), "f8", NAN),
        ArraySpec("corners_px", (4, 2), "f8", NAN),
        ArraySpec("true_range_m", (), "f8", NAN),
        ArraySpec("size_body_m", (2,), "f8", NAN),
        ArraySpec("size_deployed_m", (2,), "f8", NAN),
        ArraySpec("visible", (), "u1", 0),
        ArraySpec("time_s", (), "f8", NAN),
        ArraySpec("gate_start_m", (), "f8", NAN),
    ]
