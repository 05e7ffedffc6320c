"""Rigid poses and the sensor's viewing geometry.

Frames
------
World: x east, y north, z up [m] (as :mod:`sim.scenario`).

Target (body) frame: x right (starboard), y forward (nose), z up; right-handed. The
attitude ``(yaw, pitch, roll)`` [deg] maps body to world as

    R = Rz(yaw) @ Rx(pitch) @ Ry(roll)

(intrinsic z-x'-y'': yaw about +z, then pitch about the new right axis, then roll about
the new nose axis). Signs: yaw > 0 turns the nose anticlockwise seen from above (yaw 0:
nose north, +90: nose west, -90: nose east); pitch > 0 is nose up; roll > 0 is right
wing down (a right bank). The nose points along ``(-sin yaw cos pitch, cos yaw cos pitch,
sin pitch)``.

Sensor: a pinhole at ``position_m`` looking at ``look_at_m``; forward ``f``, image right
``r = normalize(f x up)``, image up ``u = r x f``. Pixel coordinates follow OpenCV
(x = column rightwards, y = row downwards, pixel centres at integers; the optical axis
passes through ``((N - 1) / 2, (N - 1) / 2)``; the image spans -0.5 .. N - 0.5). The focal
length is ``f_px = (N / 2) / tan(fov / 2)``, so the square field is exactly ``fov_deg``
wide, as a Mitsuba ``perspective`` sensor with ``fov = fov_deg`` renders it. Near the
axis one pixel subtends ``ifov = fov / N`` (paper Eq. 18; the two differ by < 1e-4 at
1.8 deg).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["rot_x", "rot_y", "rot_z", "rotation_ypr", "ypr_from_rotation", "transform", "apply",
           "camera_basis", "focal_px", "pixel_to_world", "world_to_pixel", "nose_direction"]


def rot_x(deg: float) -> np.ndarray:
    """Rotation by ``deg`` about +x, (3, 3)."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(deg: float) -> np.ndarray:
    """Rotation by ``deg`` about +y, (3, 3)."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def rot_z(deg: float) -> np.ndarray:
    """Rotation by ``deg`` about +z, (3, 3)."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rotation_ypr(yaw_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """Body-to-world rotation ``Rz(yaw) @ Rx(pitch) @ Ry(roll)``, (3, 3) (module docstring)."""
    return rot_z(yaw_deg) @ rot_x(pitch_deg) @ rot_y(roll_deg)


def ypr_from_rotation(rotation: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`rotation_ypr`: ``(yaw, pitch, roll)`` [deg], pitch in [-90, 90]."""
    m = np.asarray(rotation, float)
    # R = Rz Rx Ry: R[2,1] = sin p, R[0,1] = -sin y cos p, R[1,1] = cos y cos p,
    # R[2,0] = -cos p sin r, R[2,2] = cos p cos r
    pitch = math.asin(max(-1.0, min(1.0, m[2, 1])))
    yaw = math.atan2(-m[0, 1], m[1, 1])
    roll = math.atan2(-m[2, 0], m[2, 2])
    return math.degrees(yaw), math.degrees(pitch), math.degrees(roll)


def nose_direction(yaw_deg: float, pitch_deg: float = 0.0) -> np.ndarray:
    """Unit vector of the body's +y (nose) in the world, (3,)."""
    y, p = math.radians(yaw_deg), math.radians(pitch_deg)
    return np.array([-math.sin(y) * math.cos(p), math.cos(y) * math.cos(p), math.sin(p)])


def transform(rotation: np.ndarray | None = None, translation=None) -> np.ndarray:
    """Homogeneous 4x4 ``[[R, t], [0, 1]]`` (identity parts where omitted)."""
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = rotation
    if translation is not None:
        T[:3, 3] = translation
    return T


def apply(T: np.ndarray, points) -> np.ndarray:
    """Apply the 4x4 ``T`` to points (N, 3) -> (N, 3)."""
    p = np.asarray(points, float)
    return p @ T[:3, :3].T + T[:3, 3]


def camera_basis(position_m, look_at_m, up=(0.0, 0.0, 1.0)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit vectors ``(right, up, forward)`` of the sensor image (module docstring).

    Raises
    ------
    ValueError
        ``look_at_m`` equals ``position_m`` or ``up`` is parallel to the view.
    """
    f = np.asarray(look_at_m, float) - np.asarray(position_m, float)
    n = np.linalg.norm(f)
    if n == 0:
        raise ValueError(f"look_at_m: must differ from position_m, got {tuple(look_at_m)}")
    f = f / n
    r = np.cross(f, np.asarray(up, float))
    nr = np.linalg.norm(r)
    if nr < 1e-9:
        raise ValueError(f"up: must not be parallel to the viewing direction, got {tuple(up)}")
    r = r / nr
    return r, np.cross(r, f), f


def focal_px(sensor) -> float:
    """Pinhole focal length in pixels, ``(N / 2) / tan(fov / 2)``."""
    return (sensor.pixels / 2) / math.tan(math.radians(sensor.fov_deg) / 2)


def pixel_to_world(sensor, px, range_m: float, *, look_at_m=None) -> np.ndarray:
    """World point seen at pixel ``px = (x, y)`` (OpenCV, may be fractional or outside the
    image) at distance ``range_m`` from the sensor, (3,).

    Parameters
    ----------
    sensor : sim.scenario.SensorConfig
        Position, look-at, up, fov and pixels.
    px : (2,) float
        Column, row [px]; ``((N - 1) / 2, (N - 1) / 2)`` is the optical axis.
    range_m : float
        Euclidean distance from the sensor [m], > 0.
    look_at_m : (3,) float, optional
        Override of ``sensor.look_at_m`` (a pointing schedule).
    """
    if not range_m > 0:
        raise ValueError(f"range_m: must be > 0, got {range_m!r}")
    look = sensor.look_at_m if look_at_m is None else look_at_m
    r, u, f = camera_basis(sensor.position_m, look, sensor.up)
    c = (sensor.pixels - 1) / 2
    fp = focal_px(sensor)
    d = f + ((px[0] - c) / fp) * r - ((px[1] - c) / fp) * u
    return np.asarray(sensor.position_m, float) + range_m * d / np.linalg.norm(d)


def world_to_pixel(sensor, points, *, look_at_m=None) -> tuple[np.ndarray, np.ndarray]:
    """Project world points (N, 3) to pixels.

    Returns
    -------
    px : (N, 2) float64
        (x, y) OpenCV pixel coordinates; NaN for points at or behind the sensor plane.
    depth_m : (N,) float64
        Distance along the optical axis [m] (range is ``np.linalg.norm(p - position)``).
    """
    look = sensor.look_at_m if look_at_m is None else look_at_m
    r, u, f = camera_basis(sensor.position_m, look, sensor.up)
    q = np.atleast_2d(np.asarray(points, float)) - np.asarray(sensor.position_m, float)
    z = q @ f
    c = (sensor.pixels - 1) / 2
    fp = focal_px(sensor)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = c + fp * (q @ r) / z
        y = c - fp * (q @ u) / z
    bad = z <= 0
    x[bad] = np.nan
    y[bad] = np.nan
    return np.stack([x, y], axis=1), z
