"""Ground truth of a rendered frame: the :class:`sim.frame.Truth` (projected centre, box,
range, size, coverage) of the primary target, with the sensor's camera model
(:class:`sim.camera.Camera`).
"""
from __future__ import annotations

import numpy as np

from .camera import Camera
from .frame import Truth
from .truth_boxes import imaged_box, min_area_box


def make_truth(camera: Camera, *, origin_m: np.ndarray, vertices_m: np.ndarray, size_body_m,
               size_deployed_m, coverage: np.ndarray, range_map_m: np.ndarray, visible: bool,
               body_vertices_m: np.ndarray | None = None) -> Truth:
    """Assemble the :class:`Truth` of one frame.

    Parameters
    ----------
    camera : Camera
    origin_m : (3,)
        World position of the target's reference centre [m] -> ``center_px``, ``range_m``.
    vertices_m : (N, 3)
        World vertices of every part [m]; ``corners_px`` is the ``cv2.minAreaRect`` of
        their projections (``cv2.boxPoints`` order).
    size_body_m, size_deployed_m : (2,)
        (W, H) [m] in the image plane.
    coverage : (H, W) float32
        Covered fraction of each pixel.
    range_map_m : (H, W) float32
        Coverage-weighted true range per pixel [m], NaN where uncovered.
    visible : bool
    body_vertices_m : (M, 3), optional
        World vertices of the body parts [m]; ``corners_body_px`` is the
        ``cv2.minAreaRect`` of their projections (default: ``vertices_m``, a target
        that is all body). ``corners_imaged_px`` comes from ``coverage``
        (:mod:`sim.truth_boxes`).
    """
    origin_m = np.asarray(origin_m, float)
    xy, _ = camera.project(vertices_m)
    center, _ = camera.project(origin_m[None])
    return Truth(
        center_px=center[0].astype(np.float64),
        corners_px=min_area_box(xy),
        corners_body_px=min_area_box(camera.project(
            vertices_m if body_vertices_m is None else body_vertices_m)[0]),
        corners_imaged_px=imaged_box(coverage),
        range_m=float(np.linalg.norm(origin_m - camera.position_m)),
        size_body_m=np.asarray(size_body_m, dtype=np.float64),
        size_deployed_m=np.asarray(size_deployed_m, dtype=np.float64),
        visible=bool(visible),
        mask=np.asarray(coverage) > 0,
        coverage=np.asarray(coverage, dtype=np.float32),
        range_map_m=np.asarray(range_map_m, dtype=np.float32),
    )
