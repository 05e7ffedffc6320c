"""The sensor's camera model: one pinhole, the one Mitsuba renders, used everywhere
(the renderer's crop window and truth, target placement in :mod:`sim.flight`, the
servo's line of sight, the rig rotation of a moving pointing).

Frames
------
World: x east, y north, z up [m]. The sensor is a pinhole at ``position_m`` looking at
``look_at_m`` with an ``up`` hint: forward ``f = normalize(look_at - position)``, image
right ``r = normalize(f x up)``, image up ``u = r x f``. This is Mitsuba's
``perspective`` sensor with ``to_world = look_at(origin, target, up)`` and
``fov_axis = "x"`` (Mitsuba's camera +x is ``-r``, its +y is ``u``): the film's column
index grows towards ``r`` and its row index downwards (``-u``), so the image is *not*
mirrored: a point east of the axis of a camera looking north appears right of centre.
Tests check this against where Mitsuba renders a point.

Pixel coordinates
-----------------
OpenCV convention: ``x`` = column rightwards, ``y`` = row downwards, 0-based, pixel
centres at integer coordinates; the image spans -0.5 .. N - 0.5 and the optical axis
passes through the centre of the square ``N`` x ``N`` film,

    c = (N - 1) / 2          (the same number as N / 2 - 0.5).

With the focal length ``f_px = (N / 2) / tan(fov / 2)`` pixels (the square field is
exactly ``fov_deg`` wide), a point with camera coordinates (X, Y, Z) along (r, u, f)
projects to

    x = c + f_px X / Z,        y = c - f_px Y / Z.

Near the axis one pixel subtends ``ifov = fov / N`` (paper Eq. 18,
:attr:`sim.scenario.SensorConfig.ifov_rad`; the two differ by < 1e-4 at 1.8 deg).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Camera"]


@dataclass(frozen=True)
class Camera:
    """Pinhole camera of the sensor (module docstring).

    Attributes
    ----------
    position_m : (3,) float64
        Pinhole position [m].
    right, up, forward : (3,) float64
        Unit axes: image +x (columns), image -y (rows grow downwards), viewing direction.
    fov_deg : float
        Full field of view along x (= y, square) [deg].
    pixels : int
        The film is ``pixels`` x ``pixels``.
    """

    position_m: np.ndarray
    right: np.ndarray
    up: np.ndarray
    forward: np.ndarray
    fov_deg: float
    pixels: int

    @classmethod
    def from_sensor(cls, sensor, look_at_m=None) -> "Camera":
        """Camera of a :class:`sim.scenario.SensorConfig`, pointed at ``look_at_m`` (3,)
        [m] when given (a pointing schedule or a servo) instead of ``sensor.look_at_m``."""
        look = sensor.look_at_m if look_at_m is None else look_at_m
        return cls.look_at(sensor.position_m, look, sensor.up, fov_deg=sensor.fov_deg, pixels=sensor.pixels)

    @classmethod
    def look_at(cls, position_m, look_at_m, up=(0.0, 0.0, 1.0), *, fov_deg: float = 1.8,
                pixels: int = 64) -> "Camera":
        """Camera at ``position_m`` (3,) [m] looking at ``look_at_m`` (3,) [m] with the
        ``up`` (3,) hint.

        Raises
        ------
        ValueError
            ``look_at_m`` equals ``position_m`` or ``up`` is parallel to the view.
        """
        p = np.asarray(position_m, float)
        f = np.asarray(look_at_m, float) - p
        n = np.linalg.norm(f)
        if n == 0:
            raise ValueError(f"look_at_m: must differ from position_m, got {tuple(look_at_m)}")
        f = f / n
        r = np.cross(f, np.asarray(up, float))
        nr = np.linalg.norm(r)
        if nr < 1e-9:
            raise ValueError(f"up: must not be parallel to the viewing direction, got {tuple(up)}")
        r = r / nr
        return cls(p, r, np.cross(r, f), f, float(fov_deg), int(pixels))

    @property
    def centre_px(self) -> float:
        """Pixel coordinate of the optical axis in x and in y, ``(N - 1) / 2`` [px]."""
        return (self.pixels - 1) / 2

    @property
    def focal_px(self) -> float:
        """Focal length in pixels, ``(N / 2) / tan(fov / 2)``."""
        return (self.pixels / 2) / math.tan(math.radians(self.fov_deg) / 2)

    @property
    def axes(self) -> np.ndarray:
        """(3, 3) rotation whose columns are ``right, up, forward`` (camera -> world)."""
        return np.stack((self.right, self.up, self.forward), axis=1)

    def window_fov_deg(self, w: int) -> float:
        """Full field of view [deg] of a ``w`` x ``w`` window of the film (a crop)."""
        tan_half = math.tan(math.radians(self.fov_deg) / 2)
        return math.degrees(2 * math.atan(tan_half * w / self.pixels))

    def to_camera(self, points_m) -> np.ndarray:
        """(N, 3) world points [m] -> (N, 3) camera coordinates (right, up, forward) [m]."""
        q = np.atleast_2d(np.asarray(points_m, float)) - self.position_m
        return np.stack([q @ self.right, q @ self.up, q @ self.forward], axis=-1)

    def project(self, points_m) -> tuple[np.ndarray, np.ndarray]:
        """Project world points to pixel coordinates.

        Parameters
        ----------
        points_m : (N, 3) or (3,) float
            World positions [m].

        Returns
        -------
        xy_px : (N, 2) float64
            (x = column, y = row) [px]; NaN for points at or behind the sensor plane.
        depth_m : (N,) float64
            Distance along the optical axis [m] (<= 0 behind the camera; the range is
            ``np.linalg.norm(p - position_m)``).
        """
        q = np.atleast_2d(np.asarray(points_m, float)) - self.position_m
        z = q @ self.forward
        c = self.centre_px
        fp = self.focal_px
        with np.errstate(divide="ignore", invalid="ignore"):
            x = c + fp * (q @ self.right) / z
            y = c - fp * (q @ self.up) / z
        bad = z <= 0
        x[bad] = np.nan
        y[bad] = np.nan
        return np.stack([x, y], axis=1), z

    def rays(self, xy_px) -> np.ndarray:
        """(N, 2) pixel coordinates (may be fractional or outside the film) -> (N, 3) world
        directions of their lines of sight, *not* normalised: unit length along
        ``forward`` (so ``position_m + depth * rays`` is at axial depth ``depth``)."""
        xy = np.atleast_2d(np.asarray(xy_px, float))
        c = self.centre_px
        fp = self.focal_px
        return (self.forward + ((xy[:, 0:1] - c) / fp) * self.right - ((xy[:, 1:2] - c) / fp) * self.up)

    def ray_direction(self, xy_px) -> np.ndarray:
        """(N, 2) pixel coordinates -> (N, 3) unit world directions of the pixel rays."""
        d = self.rays(xy_px)
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def point_at(self, px, range_m: float) -> np.ndarray:
        """World point (3,) [m] seen at pixel ``px = (x, y)`` [px] (may be fractional or
        outside the film) at Euclidean distance ``range_m`` [m] (> 0) from the pinhole."""
        if not range_m > 0:
            raise ValueError(f"range_m: must be > 0, got {range_m!r}")
        d = self.rays([(float(px[0]), float(px[1]))])[0]
        return self.position_m + range_m * d / np.linalg.norm(d)

    def unproject(self, xy_px, depth_m) -> np.ndarray:
        """(N, 3) world points [m] at pixel coordinates ``xy_px`` (N, 2) and axial depth
        ``depth_m`` (scalar or (N,)) [m]."""
        d = self.rays(xy_px)
        z = np.broadcast_to(np.asarray(depth_m, float), d.shape[:1])
        return self.position_m + z[:, None] * d
