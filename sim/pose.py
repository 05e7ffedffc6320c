"""Rigid poses: rotations, homogeneous transforms and the attitude convention.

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

The sensor's camera (pinhole, pixel coordinates): :mod:`sim.camera`.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["rot_x", "rot_y", "rot_z", "rotation_ypr", "ypr_from_rotation", "transform", "apply",
           "pose_matrix", "nose_direction"]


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
    """Apply the (4, 4) affine ``T`` to points (N, 3) -> (N, 3) float64."""
    p = np.asarray(points, float)
    t = np.asarray(T, float)
    return p @ t[:3, :3].T + t[:3, 3]


def pose_matrix(position_m, orientation_deg=(0, 0, 0)) -> np.ndarray:
    """(4, 4) body-to-world transform from a position (3,) [m] and ``(yaw, pitch, roll)``
    (3,) [deg] (:func:`rotation_ypr`)."""
    return transform(rotation_ypr(*map(float, orientation_deg)), np.asarray(position_m, dtype=float))
