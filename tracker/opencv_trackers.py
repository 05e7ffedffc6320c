"""OpenCV's standard single-object trackers as baselines: ``opencv-mil``, ``opencv-kcf``,
``opencv-csrt``.

What they are given and what they see
-------------------------------------
* The first box, as ``meanshift`` is (``needs_box = True``: the harness hands them the
  true box of the initialisation frame). A rotated box is replaced by its axis-aligned
  bounding rectangle and rounded to whole pixels, OpenCV's ``Rect`` (x, y, w, h): pixel
  columns ``x .. x + w - 1`` (pixel centres at integers, docs/architecture.md#image-coordinates, so the rectangle's
  left edge is at ``x - 0.5``).
* The 8-bit image of :mod:`tracker.grey8` (``grey = rint(255 * detections / pulses)``),
  as three equal channels (BGR), the input OpenCV's trackers are written for. Nothing
  else of the frame: no range image, no histogram (``sees = ("intensity-8bit",)``).

The trackers are OpenCV's own (``cv2.TrackerMIL``, ``cv2.TrackerKCF``, ``cv2.TrackerCSRT``
of the pinned ``opencv-contrib-python-headless``) with their default parameters, through
the modern API, whose boxes are whole pixels. Around them this adapter only does what
OpenCV needs to run at all:

* The first box is clipped to the image, and a side shorter than ``MIN_BOX_PX`` = 5 px
  is grown about its centre to 5 px, for all three alike: OpenCV 5.1's MIL never returns
  from ``init`` with a 4 px box (its Haar features do not fit) and CSRT raises on a 1 px
  one. A box that misses the image, an image smaller than 5 x 5 px, or a first box
  OpenCV refuses (an assertion in ``init``, e.g. MIL finding no positive sample in a
  corner of the image; kept in ``init_error``) cannot be tracked: the tracker reports no
  target for the whole sequence.
* A frame whose shape differs from the first frame's reports no target (OpenCV's
  trackers keep images of the first frame's size); the tracker goes on with the next
  frame of the right shape.
* The random number generators are seeded (0) at ``init``, OpenCV's (``cv2.setRNGSeed``)
  and the C library's (``srand``): MIL draws its training samples with ``rand()``, and
  the same sequence must give the same boxes.
* OpenCV's own verdict is reported as is: ``update`` returning ``False`` is "lost"; MIL
  never does, so it reports a box on every frame. ``score`` is 1 when a box is reported
  (OpenCV gives no confidence), 0 when lost. No size estimate (``size_m`` None).

Nano, DaSiamRPN and Vit (``cv2.TrackerNano`` ...) need ONNX network weights that no
package registry the project can install from ships; they are not registered.
"""
from __future__ import annotations

import numpy as np

from .base import TrackState, Tracker, box_corners, box_pixels, register
from .grey8 import Grey8

__all__ = ["MIN_BOX_PX", "OpenCVTracker", "OpenCVMIL", "OpenCVKCF", "OpenCVCSRT", "cv_rect", "rect_corners"]

MIN_BOX_PX = 5
"""Smallest first box side [px] handed to OpenCV (module docstring)."""


def cv_rect(box, shape) -> tuple[int, int, int, int] | None:
    """OpenCV ``Rect`` (x, y, w, h) [whole px] of a box (corners or x, y, w, h; see
    :func:`tracker.base.box_corners`) on an image of ``shape`` (H, W).

    The axis-aligned hull's edges are rounded outwards to pixel edges where they cut a
    pixel in half (inwards otherwise), clipped to
    the image, and a side below :data:`MIN_BOX_PX` is grown about its centre (moved inside
    the image). None when the box misses the image or the image is smaller than
    ``MIN_BOX_PX`` on a side.
    """
    H, W = shape
    if H < MIN_BOX_PX or W < MIN_BOX_PX or box_pixels(box, shape) is None:
        return None
    c = box_corners(box)
    lo, hi = c.min(axis=0) + 0.5, c.max(axis=0) + 0.5  # edges, pixel j spanning [j, j + 1]
    out = []
    for a, b, n in ((lo[0], hi[0], W), (lo[1], hi[1], H)):
        # a pixel the box covers half of is in: symmetric, so the centre stays put
        x0, x1 = min(max(int(np.ceil(a - 0.5)), 0), n), min(max(int(np.floor(b + 0.5)), 0), n)
        if x1 - x0 < MIN_BOX_PX:  # grow about the (clipped) centre, then move inside
            x0 = int(np.floor((x0 + x1) / 2 - MIN_BOX_PX / 2 + 0.5))
            x0 = min(max(x0, 0), n - MIN_BOX_PX)
            x1 = x0 + MIN_BOX_PX
        out.append((x0, x1 - x0))
    return out[0][0], out[1][0], out[0][1], out[1][1]


def rect_corners(rect) -> np.ndarray:
    """Corners (4, 2) [px, docs/architecture.md#image-coordinates] of an OpenCV ``Rect`` (x, y, w, h)."""
    x, y, w, h = (float(v) for v in rect)
    x0, y0 = x - 0.5, y - 0.5
    return np.array([[x0, y0], [x0 + w, y0], [x0 + w, y0 + h], [x0, y0 + h]])


def _seed_random() -> None:
    """Seed OpenCV's RNG and the C library's ``rand()`` (which MIL's sampler uses) with 0."""
    import ctypes

    import cv2

    cv2.setRNGSeed(0)
    try:
        ctypes.CDLL(None).srand(0)
    except (OSError, AttributeError):  # no C library to seed (not on Linux / macOS)
        pass


class OpenCVTracker(Tracker):
    """One OpenCV tracker behind the :class:`tracker.base.Tracker` interface (module
    docstring). Subclasses set ``cv_name``, the ``cv2`` constructor's name. No parameters:
    OpenCV's defaults."""

    needs_box = True
    sees = ("intensity-8bit",)
    cv_name = ""

    def __init__(self):
        import cv2

        if not hasattr(cv2, self.cv_name):
            raise ValueError(f"{self.name}: cv2.{self.cv_name} is missing from OpenCV {cv2.__version__}; "
                             f"install opencv-contrib-python-headless (pyproject.toml)")
        self._create = getattr(cv2, self.cv_name)
        self._cv = None
        self._shape = None
        self._grey = Grey8()
        self._ready = False
        self.init_error: str | None = None

    def prepare(self, frame):
        """The tracker's input for ``frame``: its 8-bit image as (H, W, 3) uint8 BGR. The
        harness calls this outside the timed section (decoding, not tracking)."""
        if isinstance(frame, np.ndarray) and frame.dtype == np.uint8 and frame.ndim == 3:
            return frame
        g = self._grey(frame)
        return np.repeat(g[:, :, None], 3, axis=2)

    def init(self, frame, box=None) -> TrackState:
        if box is None:
            raise ValueError(f"{self.name} needs a first box: init(frame, box=corners (4, 2) or (x, y, w, h))")
        box_corners(box)  # validate before anything else
        self._ready = True
        img = self.prepare(frame)
        self._shape = img.shape[:2]
        rect = cv_rect(box, self._shape)
        self._cv = None
        if rect is None:
            return TrackState.lost_state()
        import cv2

        _seed_random()
        self._cv = self._create()
        try:
            self._cv.init(img, rect)
        except cv2.error as exc:  # OpenCV refuses this first box: nothing to track
            self._cv, self.init_error = None, str(exc).strip().splitlines()[-1]
            return TrackState.lost_state()
        return self._state(True, rect)

    def update(self, frame) -> TrackState:
        if not self._ready:
            raise RuntimeError(f"{self.name}: update() called before init()")
        img = self.prepare(frame)
        if self._cv is None or img.shape[:2] != self._shape:
            return TrackState.lost_state()
        ok, rect = self._cv.update(img)
        return self._state(ok, rect)

    @staticmethod
    def _state(ok, rect) -> TrackState:
        if not ok or rect[2] <= 0 or rect[3] <= 0:
            return TrackState.lost_state()
        k = rect_corners(rect)
        return TrackState(k.mean(axis=0), k, None, False, 1.0)


@register("opencv-mil")
class OpenCVMIL(OpenCVTracker):
    """OpenCV's MIL tracker (Babenko et al., CVPR 2009), ``cv2.TrackerMIL``; see
    :mod:`tracker.opencv_trackers`."""

    cv_name = "TrackerMIL_create"


@register("opencv-kcf")
class OpenCVKCF(OpenCVTracker):
    """OpenCV's KCF tracker (Henriques et al., TPAMI 2015), ``cv2.TrackerKCF`` (contrib);
    see :mod:`tracker.opencv_trackers`."""

    cv_name = "TrackerKCF_create"


@register("opencv-csrt")
class OpenCVCSRT(OpenCVTracker):
    """OpenCV's CSRT tracker (Lukezic et al., CVPR 2017), ``cv2.TrackerCSRT`` (contrib);
    see :mod:`tracker.opencv_trackers`."""

    cv_name = "TrackerCSRT_create"
