"""Camera geometry and ground truth: target poses, world -> pixel projection with the
camera model Mitsuba uses, and the :class:`sim.frame.Truth` of a rendered frame.

Camera (Mitsuba's ``perspective`` sensor with ``to_world = look_at(origin, target, up)``,
``fov_axis = "x"``, square film of ``pixels`` x ``pixels``): forward
``d = normalize(target - origin)``, Mitsuba's camera +x is ``left = normalize(up x d)``
and +y is ``up' = d x left``; the film's column index grows towards ``right = -left``
and its row index grows downwards (``-up'``), i.e. the image is *not* mirrored: a point
east of the axis for a camera looking north appears right of centre. With
``f = (W / 2) / tan(fov / 2)`` pixels, a point with camera coordinates
(right, up', forward) = (X, Y, Z) projects to the OpenCV pixel coordinates

    x = W / 2 - 0.5 + f X / Z,        y = H / 2 - 0.5 - f Y / Z

(pixel centres at integer coordinates; the image spans -0.5 .. W - 0.5). Tests check
this against where Mitsuba renders a point.

This is the camera model of :func:`sim.pose.world_to_pixel` (tests check they agree);
:class:`Camera` adds what the renderer needs (pixel rays, unprojection).

Target pose: ``orientation_deg = (yaw, pitch, roll)`` [deg], ``R = Rz(yaw) Rx(pitch) Ry(roll)``
(the convention of :mod:`sim.pose`), then translated to ``position_m``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .frame import Truth
from .pose import rotation_ypr, transform
from .truth_boxes import imaged_box, min_area_box


def pose_matrix(position_m: Sequence[float], orientation_deg: Sequence[float] = (0, 0, 0)) -> np.ndarray:
    """(4, 4) target-to-world transform from a position [m] and (yaw, pitch, roll) [deg]
    (``R = Rz(yaw) Rx(pitch) Ry(roll)``, :func:`sim.pose.rotation_ypr`)."""
    return transform(rotation_ypr(*map(float, orientation_deg)), np.asarray(position_m, dtype=float))


def transform_points(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a (4, 4) affine transform to (N, 3) points; returns (N, 3) float64."""
    p = np.asarray(points, dtype=float)
    t = np.asarray(matrix, dtype=float)
    return p @ t[:3, :3].T + t[:3, 3]


@dataclass(frozen=True)
class Camera:
    """Pinhole camera matching Mitsuba's ``perspective`` sensor (see module docstring).

    Attributes
    ----------
    position_m : (3,) float64
    forward, right, up : (3,) float64
        Unit axes: viewing direction, image +x (columns), image -y (rows grow downwards).
    fov_deg : float
        Full field of view along x (= y, square) [deg].
    pixels : int
        Film is ``pixels`` x ``pixels``.
    """

    position_m: np.ndarray
    forward: np.ndarray
    right: np.ndarray
    up: np.ndarray
    fov_deg: float
    pixels: int

    @classmethod
    def from_sensor(cls, sensor) -> "Camera":
        """Camera of a :class:`sim.scenario.SensorConfig`."""
        return cls.look_at(sensor.position_m, sensor.look_at_m, sensor.up, fov_deg=sensor.fov_deg,
                           pixels=sensor.pixels)

    @classmethod
    def look_at(cls, origin, target, up, *, fov_deg: float, pixels: int) -> "Camera":
        o = np.asarray(origin, float)
        d = np.asarray(target, float) - o
        d /= np.linalg.norm(d)
        left = np.cross(np.asarray(up, float), d)
        left /= np.linalg.norm(left)
        new_up = np.cross(d, left)
        return cls(o, d, -left, new_up, float(fov_deg), int(pixels))

    @property
    def focal_px(self) -> float:
        """Focal length in pixels, ``(W / 2) / tan(fov / 2)``."""
        return (self.pixels / 2) / math.tan(math.radians(self.fov_deg) / 2)

    @property
    def ifov_rad(self) -> float:
        """Instantaneous FOV of one pixel, fov / pixels [rad] (paper Eq. 18)."""
        return math.radians(self.fov_deg) / self.pixels

    def to_camera(self, points_m: np.ndarray) -> np.ndarray:
        """(N, 3) world points -> (N, 3) camera coordinates (right, up, forward) [m]."""
        rel = np.atleast_2d(np.asarray(points_m, float)) - self.position_m
        return np.stack([rel @ self.right, rel @ self.up, rel @ self.forward], axis=-1)

    def project(self, points_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points to OpenCV pixel coordinates.

        Parameters
        ----------
        points_m : (N, 3) or (3,) float
            World positions [m].

        Returns
        -------
        xy_px : (N, 2) float64
            (x = column, y = row) [px]; NaN for points at or behind the camera.
        depth_m : (N,) float64
            Distance along the viewing axis [m] (<= 0 behind the camera).
        """
        c = self.to_camera(points_m)
        z = c[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            zs = np.where(z > 0, z, np.nan)
            x = self.pixels / 2 - 0.5 + self.focal_px * c[:, 0] / zs
            y = self.pixels / 2 - 0.5 - self.focal_px * c[:, 1] / zs
        return np.stack([x, y], axis=-1), z

    def ray_direction(self, xy_px: np.ndarray) -> np.ndarray:
        """(N, 2) pixel coordinates -> (N, 3) unit world directions of the pixel rays."""
        xy = np.atleast_2d(np.asarray(xy_px, float))
        cx = (xy[:, 0] - (self.pixels / 2 - 0.5)) / self.focal_px
        cy = -(xy[:, 1] - (self.pixels / 2 - 0.5)) / self.focal_px
        d = cx[:, None] * self.right + cy[:, None] * self.up + self.forward
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def unproject(self, xy_px: np.ndarray, depth_m) -> np.ndarray:
        """World points [m] at pixel coordinates ``xy_px`` (N, 2) and axial depth [m]."""
        xy = np.atleast_2d(np.asarray(xy_px, float))
        cx = (xy[:, 0] - (self.pixels / 2 - 0.5)) / self.focal_px
        cy = -(xy[:, 1] - (self.pixels / 2 - 0.5)) / self.focal_px
        z = np.broadcast_to(np.asarray(depth_m, float), cx.shape)
        return self.position_m + (cx * z)[:, None] * self.right + (cy * z)[:, None] * self.up + z[:, None] * self.forward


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
