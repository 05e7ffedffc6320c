"""Reading a sequence store as the contract's frames: ``open_sequence(path)``.

``len(seq)``, ``seq[i]`` (a :class:`sim.frame.Frame`), iteration, ``seq.scenario``,
``seq.seed``, ``seq.meta``. Frames are read lazily, one chunk per array. A scene with
``[[objects]]`` puts their truth in ``frame.extras`` (``objects_center_px``,
``objects_range_m``, see :func:`sim.pipeline.array_specs`). :meth:`Sequence.frames` reads
each array whole once and builds every frame (the benchmark harness uses it); each frame's
histogram is read from the store when accessed. :func:`frame_from_arrays`, the one builder of a Frame,
builds a Frame from one frame's arrays (the closed loop's in-loop tracker uses it too).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .frame import Frame, Truth
from .scenario import Scenario, scenario_from_dict
from .store import StoreError, StoreReader, array_names, open_group


EXTRAS = ("objects_center_px", "objects_range_m")  # per-frame arrays that go to Frame.extras


FRAME_ARRAYS = ("time_s", "intensity", "range_m", "signal_photons", "background_pe", "coverage",
                "range_map_m", "center_px", "corners_px", "true_range_m", "size_body_m",
                "size_deployed_m", "visible", "gate_start_m", "gate_width_m")
"""The per-frame arrays a Frame is built from, besides ``histogram`` and :data:`EXTRAS`."""


def frame_from_arrays(scn: Scenario, index: int, data) -> Frame:
    """The :class:`sim.frame.Frame` of frame ``index`` from its store arrays (names of
    :func:`sim.pipeline.array_specs`): ``data`` maps a name to the frame's array and
    answers ``name in data`` (a dict, or a lazy view of the store). The one builder of a
    Frame: :class:`Sequence` (``seq[i]``, :meth:`Sequence.frames`), the benchmark harness
    and the closed loop's in-loop tracker (:mod:`sim.closed_loop`) all build their frames
    here, so they see the same Frame. ``data["histogram"]`` is read on each access to
    ``frame.histogram``, not here, and not kept (a tracker's :class:`tracker.base.FrameView`
    keeps it for the frame it is tracking). ``gate_start_m`` missing (older stores) or not
    finite (a frame not written): ``scn.detector.gate_start_m``. A tracker-driven gate's
    frame (``gate_width_m`` stored) gives the histogram of its own gate: the first
    ``round(gate_width_m / bin)`` bins of the stored ones."""
    det = scn.detector
    coverage = data["coverage"]
    truth = Truth(
        center_px=data["center_px"], corners_px=data["corners_px"], range_m=float(data["true_range_m"]),
        size_body_m=data["size_body_m"], size_deployed_m=data["size_deployed_m"],
        visible=bool(data["visible"]), mask=coverage > 0, coverage=coverage, range_map_m=data["range_map_m"],
        **{k: data[k] for k in ("corners_body_px", "corners_imaged_px") if k in data},
    )
    gate_start = float(data["gate_start_m"]) if "gate_start_m" in data else det.gate_start_m
    if not np.isfinite(gate_start):
        gate_start = det.gate_start_m
    histogram = lambda: data["histogram"]  # noqa: E731 (read on each access)
    if "gate_width_m" in data:
        width = float(data["gate_width_m"])
        if np.isfinite(width) and round(width / det.bin_width_m) < det.store_bins:
            k = max(1, int(round(width / det.bin_width_m)))
            histogram = lambda: data["histogram"][..., :k]  # noqa: E731
    return Frame(
        index=int(index), time_s=float(data["time_s"]), intensity=data["intensity"], range_m=data["range_m"],
        signal_photons=data["signal_photons"], background_pe=data["background_pe"],
        histogram=histogram, truth=truth, ifov_deg=scn.sensor.ifov_deg,
        pulses=det.pulses_per_frame, gate_start_m=gate_start, bin_width_m=det.bin_width_m,
        extras={k: data[k] for k in EXTRAS if k in data},
    )


class _StoreFrameArrays:
    """Frame ``i`` of a :class:`Sequence` as a lazy mapping (name -> array), for
    :func:`frame_from_arrays`: arrays the sequence has read whole are indexed, the others
    read as the frame's chunk on access."""

    def __init__(self, seq: "Sequence", i: int):
        self._seq, self._i = seq, i

    def __getitem__(self, name: str) -> np.ndarray:
        return self._seq._frame_array(name, self._i)

    def __contains__(self, name: str) -> bool:
        return name in self._seq._names


class Sequence:
    """A read-only view of a sequence store (see :mod:`sim.store`).

    Every array is read through :class:`sim.store.StoreReader`: each frame's chunk is
    checked against its SHA-256 in the manifest before it is decoded, and a corrupt or
    missing one raises :class:`sim.store.StoreError` naming the store, frame and array.
    """

    written_frames: int | None = None
    """Frames the :func:`sim.simulate.simulate` call that returned this view wrote (0: the
    store was complete and intact, nothing to do); None when opened otherwise."""

    def __init__(self, path, *, allow_partial: bool = False):
        self.path = Path(path)
        self._g = open_group(self.path, allow_partial=allow_partial)
        self.meta = dict(self._g.attrs["gmapd"])
        try:
            self.scenario: Scenario = scenario_from_dict(self.meta["scenario"], source=f"{self.path} (stored scenario)",
                                                          geometry=False)
        except KeyError:
            raise StoreError(f"{self.path}: store record has no scenario") from None
        self.seed = int(self.meta["seed"])
        self._n = int(self.meta["n_frames"])
        self.ifov_deg = self.scenario.sensor.ifov_deg
        self.bin_width_m = self.scenario.detector.bin_width_m
        self._names = set(array_names(self._g))
        self._reader = StoreReader(self.path, self._g)
        self._whole: dict[str, np.ndarray] = {}  # arrays read whole, by name (see array())

    @property
    def name(self) -> str:
        return self.meta.get("name", self.path.name)

    @property
    def array_names(self) -> frozenset[str]:
        """The names of the per-frame arrays the store holds."""
        return frozenset(self._names)

    def __len__(self) -> int:
        return self._n

    def __iter__(self):
        for i in range(self._n):
            yield self[i]

    def array(self, name: str) -> np.ndarray:
        """A whole per-frame array, (N, ...) — e.g. ``seq.array("center_px")``. Read once
        and kept: later calls, and the frames of :meth:`frames`, share it."""
        if name not in self._names:
            raise KeyError(f"{name!r}: not in store (has {sorted(self._names)})")
        if name not in self._whole:
            self.load([name])  # every chunk verified against the manifest
        return self._whole[name]

    def read(self, name: str, index: int) -> np.ndarray:
        """Array ``name`` of frame ``index`` (verified), e.g. ``seq.read("histogram", 3)``."""
        return self._reader.read(name, int(index))

    def content_sha256(self) -> str:
        """The store's content fingerprint (:meth:`sim.store.StoreReader.content_sha256`)."""
        return self._reader.content_sha256()

    def load(self, names, *, progress: bool = False, label: str | None = None) -> None:
        """Read the arrays ``names`` whole, frame by frame (every chunk verified), as
        :meth:`array` keeps them; those the store lacks, or already read, are skipped.
        ``progress``: a bar over the frames on stderr (:func:`sim.progress.track`, text
        ``label``, default ``read <store>``)."""
        todo = [n for n in names if n in self._names and n not in self._whole]
        if todo:
            self._whole.update(self._reader.read_arrays(todo, progress=progress,
                                                        label=label or f"read {self.path.name}"))

    def frames(self, *, progress: bool = False) -> list[Frame]:
        """Every frame, built from one whole read of each array (:data:`FRAME_ARRAYS`,
        :data:`EXTRAS`, :meth:`load`; ``progress``: its bar); each frame's histogram is
        still read from its chunk when accessed."""
        self.load(FRAME_ARRAYS + EXTRAS, progress=progress)
        return [self[i] for i in range(self._n)]

    def _frame_array(self, name: str, i: int) -> np.ndarray:
        """Frame ``i`` of array ``name``: from the whole array when read, else its (verified) chunk."""
        if name in self._whole:
            return self._whole[name][i]
        return self._reader.read(name, i)

    def events(self, index: int) -> dict[str, np.ndarray] | None:
        """Raw per-pulse events of frame ``index`` (events mode: name -> (E,) array, each
        verified against the chunk manifest before it is decoded), else None."""
        return self._reader.events(int(index))

    def __getitem__(self, index: int) -> Frame:
        if not isinstance(index, (int, np.integer)):
            raise TypeError(f"index: must be an int, got {type(index).__name__}")
        i = int(index)
        if i < 0:
            i += self._n
        if not 0 <= i < self._n:
            raise IndexError(f"index: {index} out of range for {self._n} frames")
        return frame_from_arrays(self.scenario, i, _StoreFrameArrays(self, i))

    def __repr__(self) -> str:
        return f"Sequence({str(self.path)!r}, frames={self._n}, scenario={self.name!r}, seed={self.seed})"


def open_sequence(path, *, allow_partial: bool = False) -> Sequence:
    """Open a sequence store. Raises :class:`sim.store.StoreError` when it is not one."""
    return Sequence(path, allow_partial=allow_partial)
