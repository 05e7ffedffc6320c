"""The finish of a frame: Gm-APD detector -> reconstruction -> truth arrays (NumPy only).

:class:`FrameFinisher` turns a rendered frame (:class:`RenderedFrame`: the renderer's
photons per pulse) into the arrays a store holds (:func:`sim.pipeline.array_specs`). It is
built from the scenario and the seed alone, without a renderer and without importing
Mitsuba or Dr.Jit, so that a separate process can finish frames beside the render
(:mod:`sim.finish_process`).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from . import reconstruct
from .constants import C_M_PER_S
from .detector import Detector
from .scenario import Scenario

FRAME_STREAM = 0x46524D45  # "FRME": spawn key of the per-frame detector streams

EVENT_ARRAYS = ("pulse", "row", "col", "tdc_bin")
"""The raw event arrays of an events-mode frame (:class:`sim.detector.Events`), stored as
``events/<frame>/<name>`` and covered by the chunk manifest (:mod:`sim.store`)."""


def frame_rng(seed: int, index: int) -> np.random.Generator:
    """The detector's random stream of frame ``index``: from (seed, index) alone."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(FRAME_STREAM, int(index))))


@dataclass(frozen=True)
class RenderedFrame:
    """What :meth:`sim.pipeline.FrameSimulator.render` hands to :meth:`FrameFinisher.finish`:
    frame ``index``, its mid-time ``time_s`` [s], its range gate (:class:`sim.range_gate.Gate`)
    and the renderer's :class:`sim.render.RenderResult` (rendered over the store's
    ``store_bins``; the gate's first ``gate.n_bins`` go to the detector)."""

    index: int
    time_s: float
    gate: object
    result: object

    @property
    def gate_start_m(self) -> float:
        return self.gate.start_m


class FrameFinisher:
    """The detector, reconstruction and truth stage of one scenario's frames
    (:meth:`finish`), from (scenario, seed) alone: the detector's defect map and each
    frame's random stream (:func:`frame_rng`) derive from the seed, so a finisher built
    anywhere gives the same bytes."""

    def __init__(self, scn: Scenario, *, seed: int | None = None):
        self.scn = scn
        self.seed = scn.run.seed if seed is None else int(seed)
        self.detector = Detector(scn.detector, scn.sensor.pixels, seed=self.seed)
        self._detectors = {self.detector.n_bins: self.detector}

    def detector_for(self, n_bins: int):
        """The detector with a gate of ``n_bins`` TDC bins (the same defect map: it is
        drawn from the seed alone); its background per gate is ``n_bins`` bins' worth."""
        d = self._detectors.get(int(n_bins))
        if d is None:
            cfg = self.scn.detector.model_copy(update={"gate_width_m": int(n_bins) * self.scn.detector.bin_width_m})
            d = self._detectors[int(n_bins)] = Detector(cfg, self.scn.sensor.pixels, seed=self.seed)
        return d

    def finish(self, index: int, rendered: RenderedFrame) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray] | None]:
        """Arrays of frame ``index`` (names as :func:`sim.pipeline.array_specs`) and its raw events
        (events mode) or None, from its :class:`RenderedFrame` (``rendered.result``: a
        :class:`sim.render.RenderResult`, or an object with its attributes)."""
        if rendered.index != int(index):
            raise ValueError(f"rendered: holds frame {rendered.index}, not frame {index}")
        scn, det = self.scn, self.scn.detector
        t, gate, res = rendered.time_s, rendered.gate_start_m, rendered.result
        k_gate, k_store = rendered.gate.n_bins, det.store_bins
        detector = self.detector_for(k_gate)
        signal = res.signal_photons[..., :k_gate]  # the frame's gate: its first k_gate bins of the rendered ones
        bs = getattr(res, "backscatter", None)
        bs_dense = None if bs is None else bs.dense()[..., :k_gate]
        flux = signal if bs is None else signal + bs_dense
        states = res.states
        if states is not None and states.signal_photons.shape[-1] != k_gate:  # the frame's gate only
            states = dataclasses.replace(states, signal_photons=states.signal_photons[..., :k_gate])
        out = detector.sample(flux, res.background_rate_hz, frame_rng(self.seed, index), states=states)
        hist = out.histogram
        gate_start_s = 2 * gate / C_M_PER_S
        rng_img = reconstruct.range_image(hist, pulses=det.pulses_per_frame, bin_width_s=det.tdc_bin_s,
                                          gate_start_s=gate_start_s, pulse_sigma_s=scn.laser.pulse_sigma_s,
                                          jitter_sigma_s=det.timing_jitter_ps * 1e-12)
        tr = res.truth
        data = {
            "intensity": reconstruct.intensity(hist),
            "range_m": rng_img.astype(np.float32),
            "signal_photons": detector.expected_signal_pe(signal),
            "background_pe": detector.expected_background_pe(res.background_rate_hz),
            "histogram": hist if k_gate == k_store else np.pad(hist, ((0, 0), (0, 0), (0, k_store - k_gate))),
            "coverage": tr.coverage.astype(np.float32),
            "range_map_m": tr.range_map_m.astype(np.float32),
            "center_px": np.asarray(tr.center_px, float),
            "corners_px": np.asarray(tr.corners_px, float),
            "corners_body_px": np.asarray(tr.corners_body_px, float),
            "corners_imaged_px": np.asarray(tr.corners_imaged_px, float),
            "true_range_m": np.asarray(tr.range_m, float),
            "size_body_m": np.asarray(tr.size_body_m, float),
            "size_deployed_m": np.asarray(tr.size_deployed_m, float),
            "visible": np.asarray(tr.visible, np.uint8),
            "time_s": np.asarray(t, float),
            "gate_start_m": np.asarray(gate, float),
        }
        if bs is not None:
            data["backscatter_pe"] = detector.expected_signal_pe(bs_dense)
        if det.gate_mode == "tracker":
            data["gate_width_m"] = np.asarray(rendered.gate.width_m, float)
        if res.objects_center_px is not None:
            data["objects_center_px"] = np.asarray(res.objects_center_px, float)
            data["objects_range_m"] = np.asarray(res.objects_range_m, float)
        events = None
        if out.events is not None:
            ev = out.events
            events = {k: getattr(ev, k) for k in EVENT_ARRAYS}
        return data, events
