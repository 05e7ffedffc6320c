"""Where the range gate is, frame by frame: fixed, a range-gate servo on the tracker's
predicted range, or the truth-centred oracle (``detector.gate_mode``).

``fixed``
    ``[gate_start_m, gate_start_m + gate_width_m]`` for every frame.
``tracker``
    A range-gate servo (:class:`RangeGateServo`), as the pointing servo (:mod:`sim.servo`)
    follows the tracker's image position: after each frame the in-loop tracker reports
    its predicted range for the next frame (``predicted_range_m()``, the optional method
    of the tracker contract, :mod:`tracker.base`; None when it has no range). The gate of
    frame k is set from the report after frame ``k - L`` (``L = gate_latency_frames`` >= 1):

    * the report is a finite range > 0 (*range lock*): the tracking gate, ``gate_width_m``
      long, centred on it, ``start = max(0, R_pred - gate_width_m / 2)``;
    * else (before the first report, a tracker without the method, or a lost range): the
      acquisition gate, ``[gate_start_m, gate_start_m + acquisition_gate_width_m]``, wide
      enough to cover the scene's range uncertainty. The servo reopens it as soon as the
      tracker stops reporting a range, and narrows again on the next report.

    Background grows with the gate: a pixel's mean background + dark events per gate are
    ``(pde fill B + DCR) K dt`` for a gate of K bins (:meth:`sim.detector.Detector.expected_background_pe`),
    and the frame's histogram has the gate's K bins (the store holds the widest gate's
    bins, :attr:`sim.scenario.DetectorConfig.store_bins`; a narrower frame fills the first
    K and records ``gate_width_m``). A wide acquisition gate also blinds the first-photon
    detector to returns late in the gate (``exp(-sum_{j<k} N_j)``): the price of not
    knowing the range.
``oracle-truth``
    Centred on the target's *true* range each frame, ``start = max(0, R_true - gate_width_m / 2)``:
    an oracle no real sensor has, kept to compare with; the leaderboard marks its sequences.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .scenario import DetectorConfig

__all__ = ["Gate", "RangeGateServo", "oracle_gate", "fixed_gate"]


@dataclass(frozen=True)
class Gate:
    """One frame's range gate: starts at ``start_m`` [m], ``n_bins`` TDC bins long
    (``width_m`` = n_bins c dt / 2 [m]); ``locked`` when a tracking gate (the servo had a
    range), False for the acquisition or a fixed gate."""

    start_m: float
    n_bins: int
    width_m: float
    locked: bool


def fixed_gate(det: DetectorConfig) -> Gate:
    """The ``gate_mode = "fixed"`` gate."""
    return Gate(float(det.gate_start_m), det.n_bins, det.n_bins * det.bin_width_m, False)


def oracle_gate(det: DetectorConfig, true_range_m: float) -> Gate:
    """The ``gate_mode = "oracle-truth"`` gate centred on the true range [m]."""
    return Gate(max(0.0, float(true_range_m) - det.gate_width_m / 2), det.n_bins, det.n_bins * det.bin_width_m, True)


class RangeGateServo:
    """The ``gate_mode = "tracker"`` range-gate servo (module docstring).

    Parameters
    ----------
    det : DetectorConfig
        ``gate_start_m``, ``acquisition_gate_width_m`` (the acquisition gate),
        ``gate_width_m`` (the tracking gate), ``gate_latency_frames``.

    Use: ``servo.gate(k)`` before simulating frame k, ``servo.report(k, r)`` after the
    tracker has seen it (frames in order).
    """

    def __init__(self, det: DetectorConfig):
        self.det = det
        self.latency = int(det.gate_latency_frames)
        bin_m = det.bin_width_m
        self.acquisition = Gate(float(det.gate_start_m), det.acquisition_bins, det.acquisition_bins * bin_m, False)
        self.track_bins = det.n_bins
        self._reports: dict[int, float | None] = {}

    def gate(self, index: int) -> Gate:
        """The gate of frame ``index``: from the report after frame ``index - latency``."""
        r = self._reports.get(int(index) - self.latency)
        if r is None:
            return self.acquisition
        det = self.det
        return Gate(max(0.0, r - det.gate_width_m / 2), self.track_bins, self.track_bins * det.bin_width_m, True)

    def report(self, index: int, predicted_range_m) -> float | None:
        """Record the tracker's predicted range [m] after frame ``index`` (None, NaN or
        <= 0: no range, the acquisition gate). Returns the range kept (or None)."""
        r = None
        if predicted_range_m is not None:
            try:
                v = float(predicted_range_m)
            except (TypeError, ValueError):
                v = math.nan
            r = v if math.isfinite(v) and v > 0 else None
        self._reports[int(index)] = r
        for k in [k for k in self._reports if k <= int(index) - self.latency]:
            del self._reports[k]  # no later frame reads it
        return r


def predicted_range(tracker) -> float | None:
    """The tracker's ``predicted_range_m()`` (the optional method of the contract,
    :mod:`tracker.base`), or None when it has none or reports none."""
    fn = getattr(tracker, "predicted_range_m", None)
    return None if fn is None else fn()
