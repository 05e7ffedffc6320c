"""The frame and ground-truth types of the public contract (docs/architecture.md#frames-and-truth).

Image arrays are indexed ``[row, col]`` = ``[y, x]``; image coordinates follow OpenCV
(x = column, y = row, origin top-left, pixel centres at integer coordinates).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


class _ReadOnAccess:
    """A dataclass field given as an array or as a zero-argument callable that returns it:
    the callable is called on each read of the attribute, and its array is not kept. A
    store frame's histogram is a (64, 64, 400) chunk, 3.3 MB: read only by the trackers
    that use it, and a sequence's frames held for several trackers (the benchmark
    harness) do not grow by 4 GB over 1250 frames. No default: reading the attribute on
    the class raises AttributeError, which is how :mod:`dataclasses` sees a descriptor
    field without one."""

    def __set_name__(self, owner, name: str) -> None:
        self._slot = "_" + name

    def __get__(self, obj, owner=None):
        if obj is None:
            raise AttributeError(self._slot[1:])
        value = obj.__dict__[self._slot]
        return value() if callable(value) else value

    def __set__(self, obj, value) -> None:
        obj.__dict__[self._slot] = value


@dataclass
class Truth:
    """Ground truth of one frame.

    Attributes
    ----------
    center_px : (2,) float64
        Projection (x, y) of the target's reference centre [px].
    corners_px : (4, 2) float64
        The ``deployed`` truth box: rotated box around the target's image
        (minimum-area rectangle of the projected silhouette, propeller discs included)
        [px], in cv2.boxPoints order.
    range_m : float
        True range from the sensor to the target centre [m].
    size_body_m, size_deployed_m : (2,) float64
        (W, H) extent in the image plane [m] of the body alone and of the body with
        propellers deployed (equal for targets without propellers).
    visible : bool
        The target covers some pixel and returns at least one expected signal photon
        per frame.
    mask : (H, W) bool
        Pixels the target covers (coverage > 0).
    corners_body_px, corners_imaged_px : (4, 2) float64
        The ``body`` (body parts only, the paper's reference) and ``imaged`` (pixels
        returning at least half a full pixel's signal) truth boxes [px]
        (:mod:`sim.truth_boxes`); NaN where unknown.
    coverage : (H, W) float32
        Fraction of each pixel's solid angle the target covers, 0..1.
    range_map_m : (H, W) float32
        Coverage-weighted true range per pixel [m], NaN where uncovered.
    """

    center_px: np.ndarray
    corners_px: np.ndarray
    range_m: float
    size_body_m: np.ndarray
    size_deployed_m: np.ndarray
    visible: bool
    mask: np.ndarray
    coverage: np.ndarray
    range_map_m: np.ndarray
    corners_body_px: np.ndarray = field(default_factory=lambda: np.full((4, 2), np.nan))
    corners_imaged_px: np.ndarray = field(default_factory=lambda: np.full((4, 2), np.nan))

    def box(self, name: str) -> np.ndarray:
        """The truth box ``name`` (``body``, ``deployed`` or ``imaged``), (4, 2) [px]."""
        return {"body": self.corners_body_px, "deployed": self.corners_px,
                "imaged": self.corners_imaged_px}[name]


@dataclass
class Frame:
    """One reconstructed Gm-APD frame with its truth; a :class:`tracker.base.SensorFrame`
    (the attributes a tracker reads: ``intensity``, ``range_m``, ``ifov_deg``, ``pulses``,
    ``histogram``, ``gate_start_m``, ``bin_width_m``).

    Attributes
    ----------
    index : int
        Frame number in the sequence.
    time_s : float
        Mid-time of the frame [s].
    intensity : (H, W) float32
        Detections in the frame per pixel (0..M).
    range_m : (H, W) float32
        Reconstructed range [m], NaN where no significant return.
    signal_photons : (H, W) float32
        Expected signal photoelectrons per pulse, before detection (truth).
    background_pe : (H, W) float32
        Expected background + dark primary events per gate per pixel (truth).
    histogram : (H, W, K) uint8, uint16 or uint32 (the narrowest that holds M: :func:`sim.detector.histogram_dtype`)
        TDC histogram of the frame (first detections per bin, summed over M pulses). May be
        given as a zero-argument callable returning it: it is then read on each access,
        not kept (:func:`sim.sequence.frame_from_arrays` does so).
    truth : Truth
    ifov_deg : float
        Instantaneous field of view of one pixel [deg].
    pulses : int
        M, pulses accumulated in the frame.
    gate_start_m, bin_width_m : float
        Range at the start of the gate and range width of one TDC bin [m].
    extras : dict
        Optional per-frame arrays; scenes with more objects (``[[objects]]``) give
        ``objects_center_px`` (n_objects, 2) [px] and ``objects_range_m`` (n_objects,) [m],
        the truth of the distractors and clutter (``truth`` is the primary target's).
    """

    index: int
    time_s: float
    intensity: np.ndarray
    range_m: np.ndarray
    signal_photons: np.ndarray
    background_pe: np.ndarray
    histogram: np.ndarray = _ReadOnAccess()
    truth: Truth
    ifov_deg: float
    pulses: int
    gate_start_m: float
    bin_width_m: float
    extras: dict = field(default_factory=dict)

    @property
    def flux(self) -> np.ndarray:
        """Photon-flux estimate -ln(1 - n / M) per pulse, (H, W) float32 (inf at n = M)."""
        with np.errstate(divide="ignore"):
            return (-np.log1p(-self.intensity / self.pulses)).astype(np.float32)
