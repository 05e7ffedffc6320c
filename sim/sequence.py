"""Reading a sequence store as the contract's frames: ``open_sequence(path)``.

``len(seq)``, ``seq[i]`` (a :class:`sim.frame.Frame`), iteration, ``seq.scenario``,
``seq.seed``, ``seq.meta``. Frames are read lazily, one chunk per array. A scene with
``[[objects]]`` puts their truth in ``frame.extras`` (``objects_center_px``,
``objects_range_m``, see :func:`sim.pipeline.array_specs`). :func:`frame_from_arrays`
builds a Frame from one frame's arrays (the closed loop's in-loop tracker uses it too).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .constants import C_M_PER_S
from .frame import Frame, Truth
from .scenario import Scenario, scenario_from_dict
from .store import StoreError, open_group


EXTRAS = ("objects_center_px", "objects_range_m")  # per-frame arrays that go to Frame.extras


def frame_from_arrays(scn: Scenario, index: int, data) -> Frame:
    """The :class:`sim.frame.Frame` of frame ``index`` from its store arrays (names of
    :func:`sim.pipeline.array_specs`): ``data`` maps a name to the frame's array and
    answers ``name in data`` (a dict, or a lazy view of the store). Both
    :class:`Sequence` (reading a store) and the closed loop's in-loop tracker
    (:mod:`sim.closed_loop`) build their frames here, so they see the same Frame.
    ``gate_start_m`` missing (older stores): ``scn.detector.gate_start_m``."""
    det = scn.detector
    coverage = data["coverage"]
    truth = Truth(
        center_px=data["center_px"], corners_px=data["corners_px"], range_m=float(data["true_range_m"]),
        size_body_m=data["size_body_m"], size_deployed_m=data["size_deployed_m"],
        visible=bool(data["visible"]), mask=coverage > 0, coverage=coverage, range_map_m=data["range_map_m"],
        **{k: data[k] for k in ("corners_body_px", "corners_imaged_px") if k in data},
    )
    gate_start = float(data["gate_start_m"]) if "gate_start_m" in data else det.gate_start_m
    return Frame(
        index=int(index), time_s=float(data["time_s"]), intensity=data["intensity"], range_m=data["range_m"],
        signal_photons=data["signal_photons"], background_pe=data["background_pe"], histogram=data["histogram"],
        truth=truth, ifov_deg=scn.sensor.fov_deg / scn.sensor.pixels, pulses=det.pulses_per_frame,
        gate_start_m=gate_start, bin_width_m=C_M_PER_S * det.tdc_bin_s / 2,
        extras={k: data[k] for k in EXTRAS if k in data},
    )


class _FrameView:
    """Frame ``i`` of a store group as a lazy mapping (name -> array), for :func:`frame_from_arrays`."""

    def __init__(self, group, names: set, i: int):
        self._g, self._names, self._i = group, names, i

    def __getitem__(self, name: str) -> np.ndarray:
        return np.asarray(self._g[name][self._i])

    def __contains__(self, name: str) -> bool:
        return name in self._names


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
        return frame_from_arrays(self.scenario, i, _FrameView(self._g, self._names, i))

    def __repr__(self) -> str:
        return f"Sequence({str(self.path)!r}, frames={self._n}, scenario={self.name!r}, seed={self.seed})"


def open_sequence(path, *, allow_partial: bool = False) -> Sequence:
    """Open a sequence store. Raises :class:`sim.store.StoreError` when it is not one."""
    return Sequence(path, allow_partial=allow_partial)
