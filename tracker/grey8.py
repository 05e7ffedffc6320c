"""The 8-bit image an off-the-shelf tracker sees of a Gm-APD frame.

OpenCV's trackers (:mod:`tracker.opencv_trackers`), outside GOT-10k trackers
(:mod:`tracker.got10k_adapter`) and the OTB / GOT-10k export
(:func:`benchmarks.importer.export_dataset`) all see the same image:

    grey = clip(rint(intensity * 255 / M), 0, 255)   (uint8)

with ``intensity`` the frame's detections per pixel and ``M`` its pulses per frame. A
grey level is the fraction of the frame's pulses on which the pixel fired: a Gm-APD pixel
detects at most once per pulse, so ``0 <= intensity <= M`` and no real frame clips. The
scale is set by the sensor, not by the scene: the same for every frame of a sequence and
for every sequence with the same pulse count, causal (it never looks at later frames),
and what a user who knows the pulse count would choose. The 8-bit image is a rounding of
the detection fraction, nothing more: no contrast stretch, no gamma.

A frame whose pulse count is unknown (a plain intensity array) is scaled as if ``M`` were
``max(peak of the first frame, 1)``, fixed from then on (:class:`Grey8`).
Non-finite intensities count as 0 (as :func:`tracker.base.as_frame` does).
"""
from __future__ import annotations

import numpy as np

from .base import as_frame

__all__ = ["full_scale", "to_grey8", "Grey8"]


def full_scale(pulses: int | None, intensity: np.ndarray | None = None) -> float:
    """The detections per pixel that map to grey 255: ``pulses`` M.

    Without a pulse count, ``max(max(intensity), 1)`` of the given intensity image.

    Raises
    ------
    ValueError
        ``pulses`` is not a positive integer, or neither it nor an image is given.
    """
    if pulses is not None:
        if not (float(pulses) == int(pulses) and int(pulses) > 0):
            raise ValueError(f"pulses: must be a positive integer, got {pulses!r}")
        return float(int(pulses))
    if intensity is None:
        raise ValueError("pulses: unknown and no intensity image to scale by")
    a = np.asarray(intensity, dtype=np.float64)
    peak = float(np.max(a[np.isfinite(a)], initial=0.0))
    return max(peak, 1.0)


def to_grey8(intensity, full: float) -> np.ndarray:
    """``clip(rint(intensity * 255 / full), 0, 255)`` as uint8, same shape (NaN, inf -> 0).

    ``full`` is the intensity that maps to 255 (:func:`full_scale`); the product is formed
    before the division, so integer counts round exactly (100 of 200 pulses -> 128).
    """
    a = np.asarray(intensity, dtype=np.float64)
    a = np.where(np.isfinite(a), a, 0.0)
    return np.clip(np.rint(a * 255.0 / float(full)), 0, 255).astype(np.uint8)


class Grey8:
    """The 8-bit image of every frame of one sequence, scale fixed by its first frame.

    ``Grey8()(frame)`` returns the (H, W) uint8 image (module docstring); ``full``, the
    intensity shown as 255, is ``frame.pulses`` of the first frame it sees (or its peak,
    module docstring) and is kept for the later frames.
    """

    def __init__(self):
        self.full: float | None = None

    def __call__(self, frame) -> np.ndarray:
        f = as_frame(frame)
        if self.full is None:
            self.full = full_scale(f.pulses, f.intensity)
        return to_grey8(f.intensity, self.full)
