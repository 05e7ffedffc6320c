"""gmapd-bench trackers: follow a small target in Gm-APD intensity/range frames.

``tracker.create(name, **params)`` builds a tracker, ``tracker.names()`` lists them;
each has ``init(frame, box=None) -> TrackState`` and ``update(frame) -> TrackState``
(:mod:`tracker.base`). Registered here by importing their modules:

* ``improved-meanshift`` — the paper's method (:mod:`tracker.improved_meanshift`);
* ``meanshift`` — classical Mean-Shift, first box given (:mod:`tracker.meanshift`);
* ``kalman`` — constant-velocity Kalman filter on detections (:mod:`tracker.kalman`);
* ``camshift-kalman`` — CamShift with a Kalman-predicted window (:mod:`tracker.camshift_kalman`);
* ``opencv-mil``, ``opencv-kcf``, ``opencv-csrt`` — OpenCV's standard trackers on the 8-bit
  intensity image, first box given (:mod:`tracker.opencv_trackers`, :mod:`tracker.grey8`);
* ``range-gated`` — ours: range gate on the TDC histogram, (x, y, range) filter, accumulation
  over frames, Mean-Shift refinement, full-frame re-acquisition (the package
  :mod:`tracker.range_gated`).

Building blocks: :mod:`tracker.region` (target region), :mod:`tracker.centers` (centre
fitting methods), :mod:`tracker.edges` (Canny edge points), :mod:`tracker.rectangle`
(PCA rotated rectangle), :mod:`tracker.size` (Eq. 28), :mod:`tracker.synthetic` (drawn
test targets).
"""
from .base import (FrameView, SensorFrame, TrackState, Tracker, as_frame, box_corners, create, names,
                   register)
from . import meanshift, improved_meanshift, kalman, camshift_kalman, range_gated, opencv_trackers  # noqa: F401  (registration)

__all__ = ["create", "names", "register", "Tracker", "TrackState", "SensorFrame", "FrameView", "as_frame",
           "box_corners"]
