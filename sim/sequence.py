"""Reading a sequence store as the contract's frames: ``open_sequence(path)``.

``len(seq)``, ``seq[i]`` (a :class:`sim.frame.Frame`), iteration, ``seq.scenario``,
``seq.seed``, ``seq.meta``. Frames are read lazily, one chunk per array. A scene with
``[[objects]]`` puts their truth in ``frame.extras`` (``objects_center_px``,
``objects_range_m``, see :func:`sim.pipeline.array_specs`).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .constants import C_M_PER_S
from .frame import Frame, Truth
from .scenario import Scenario, scenario_from_dict
from .store import StoreError, open_group


class Sequence:
    """A read-only view of a sequence store (see :mod:`sim.store`)."""

    def __init__(self, path, *, allow_partial: bool = False):
        self.path = Path(path)
        self._g = open_group(self.path, allow_partial=allow_partial)
        self.meta = dict(self._g.attrs["gmapd"])
        try:
            self.scenario: Scenario = scenario_from_dict(self.meta["scenario"], source=f"{self.path} (stored scenario)")
        except KeyError:
            raise StoreError(f"{self.path}: store record has no scenario") from None
        self.seed = int(self.meta["seed"])
        self._n = int(self.meta["n_frames"])
        det = self.scenario.detector
        self.ifov_deg = self.scenario.sensor.fov_deg / self.scenario.sensor.pixels
        self.bin_width_m = C_M_PER_S * det.tdc_bin_s / 2
        self._names = set(self._g.array_keys())

    @property
    def name(self) -> str:
        return self.meta.get("name", self.path.name)

    def __len__(self) -> int:
        return self._n

    def __iter__(self):
        for i in range(self._n):
            yield self[i]

    def array(self, name: str) -> np.ndarray:
        """A whole per-frame array, (N, ...) — e.g. ``seq.array("center_px")``."""
        if name not in self._names:
            raise KeyError(f"{name!r}: not in store (has {sorted(self._names)})")
        return np.asarray(self._g[name][:])

    def events(self, index: int) -> dict[str, np.ndarray] | None:
        """Raw per-pulse events of frame ``index`` (events mode), else None."""
        if "events" not in self._g or str(index) not in self._g["events"]:
            return None
        eg = self._g["events"][str(index)]
        return {k: np.asarray(eg[k][...]) for k in eg.array_keys()}

    def __getitem__(self, index: int) -> Frame:
        if not isinstance(index, (int, np.integer)):
            raise TypeError(f"index: must be an int, got {type(index).__name__}")
        i = int(index)
        if i < 0:
            i += self._n
        if not 0 <= i < self._n:
            raise IndexError(f"index: {index} out of range for {self._n} frames")
        g = self._g
        rd = lambda k: np.asarray(g[k][i])  # noqa: E731
        coverage = rd("coverage")
        truth = Truth(
            center_px=rd("center_px"), corners_px=rd("corners_px"), range_m=float(rd("true_range_m")),
            size_body_m=rd("size_body_m"), size_deployed_m=rd("size_deployed_m"),
            visible=bool(rd("visible")), mask=coverage > 0, coverage=coverage, range_map_m=rd("range_map_m"),
        )
        gate_start = float(rd("gate_start_m")) if "gate_start_m" in self._names else self.scenario.detector.gate_start_m
        return Frame(
            index=i, time_s=float(rd("time_s")), intensity=rd("intensity"), range_m=rd("range_m"),
            signal_photons=rd("signal_photons"), background_pe=rd("background_pe"), histogram=rd("histogram"),
            truth=truth, ifov_deg=self.ifov_deg, pulses=self.scenario.detector.pulses_per_frame,
            gate_start_m=gate_start, bin_width_m=self.bin_width_m,
            extras={k: rd(k) for k in ("objects_center_px", "objects_range_m") if k in self._names},
        )

    def __repr__(self) -> str:
        return f"Sequence({str(self.path)!r}, frames={self._n}, scenario={self.name!r}, seed={self.seed})"


def open_sequence(path, *, allow_partial: bool = False) -> Sequence:
    """Open a sequence store. Raises :class:`sim.store.StoreError` when it is not one."""
    return Sequence(path, allow_partial=allow_partial)
