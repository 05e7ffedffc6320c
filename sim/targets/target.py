"""A target: a fixed list of rigid :class:`Part` (mesh in metres, name, 1064 nm
reflectance, opacity), their motion over time, and which parts are the body; frames as in
:mod:`sim.targets`."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import trimesh

from ..pose import apply


@dataclass(frozen=True)
class Part:
    """One rigid piece of a target: mesh in metres (its own local frame), name, reflectance.

    ``opacity`` < 1 marks a time-averaged surface (a propeller's swept disc): the fraction
    of the frame time the real, moving surface is there. Render it as a Mitsuba ``mask``
    BSDF of this opacity over a ``diffuse`` of ``reflectance``; a renderer that ignores
    opacity should use :attr:`effective_reflectance` on an opaque surface (same mean
    return, but it then hides what lies behind it).
    """

    name: str
    mesh: trimesh.Trimesh
    reflectance: float
    opacity: float = 1.0

    @property
    def effective_reflectance(self) -> float:
        """``reflectance * opacity``: the time-averaged albedo of an opaque stand-in."""
        return self.reflectance * self.opacity


def side_extent_m(points: np.ndarray) -> tuple[float, float]:
    """(W, H) of target-frame points (N, 3) in the side view: extents along y and z [m]."""
    p = np.asarray(points, float)
    return float(np.ptp(p[:, 1])), float(np.ptp(p[:, 2]))


@dataclass(frozen=True, eq=False)
class Target:
    """A target: fixed parts, their motion, and which parts are the body.

    Attributes
    ----------
    name : str
    parts : tuple of Part
        Fixed list; meshes in each part's local frame.
    body : tuple of bool
        Per part: True for the body (fuselage, gear, motors), False for propellers,
        wings, strings (what "deployed" adds).
    motion : callable ``t_s -> list of (4, 4)``, optional
        Part-to-target transforms at time ``t_s``; None: identity for every part.
    envelope_m : (N, 3) float, optional
        Target-frame points bounding everything the moving parts sweep (propeller discs,
        the wing stroke); the deployed extent is body + envelope. None: the non-body parts
        at t = 0.
    info : dict
        Model parameters as built (rotor speeds, blur model, fill fractions, ...).
    """

    name: str
    parts: tuple[Part, ...]
    body: tuple[bool, ...]
    motion: Callable[[float], list[np.ndarray]] | None = None
    envelope_m: np.ndarray | None = None
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        if len(self.parts) != len(self.body):
            raise ValueError(f"body: {len(self.body)} flags for {len(self.parts)} parts")
        if not any(self.body):
            raise ValueError("body: at least one part must be body")

    def transforms(self, t_s: float = 0.0) -> list[np.ndarray]:
        """Part-to-target 4x4 transforms at time ``t_s`` [s], one per part."""
        if self.motion is None:
            return [np.eye(4) for _ in self.parts]
        return [np.array(T, float) for T in self.motion(float(t_s))]

    def placed(self, t_s: float, pose: np.ndarray) -> list[tuple[Part, np.ndarray]]:
        """``(Part, 4x4 part-to-world)`` at time ``t_s`` for the target-to-world ``pose``."""
        pose = np.asarray(pose, float)
        return [(p, pose @ T) for p, T in zip(self.parts, self.transforms(t_s))]

    def points(self, t_s: float = 0.0, *, which: str = "instant", transforms=None) -> np.ndarray:
        """Target-frame vertices (N, 3) of ``which``: ``"body"`` (body parts), ``"deployed"``
        (body + swept envelope of the moving parts) or ``"instant"`` (all parts at t_s).
        ``transforms``: :meth:`transforms` of ``t_s`` when the caller has them."""
        if which not in ("body", "deployed", "instant"):
            raise ValueError(f"which: must be 'body', 'deployed' or 'instant', got {which!r}")
        Ts = self.transforms(t_s) if transforms is None else transforms
        sel = [apply(T, p.mesh.vertices) for p, T, b in zip(self.parts, Ts, self.body)
               if b or which == "instant" or (which == "deployed" and self.envelope_m is None)]
        if which == "deployed" and self.envelope_m is not None:
            sel.append(np.asarray(self.envelope_m, float))
        return np.concatenate(sel)

    @property
    def extent_body_m(self) -> tuple[float, float]:
        """Side-view (W, H) of the body alone [m] (truth ``size_body_m`` of a side view)."""
        return side_extent_m(self.points(0.0, which="body"))

    @property
    def extent_deployed_m(self) -> tuple[float, float]:
        """Side-view (W, H) of the body with the moving parts' swept envelope [m]."""
        return side_extent_m(self.points(0.0, which="deployed"))

    def image_extent_m(self, t_s: float, pose: np.ndarray, sensor_position_m, *, which: str = "body",
                       up=(0.0, 0.0, 1.0), transforms=None) -> tuple[float, float, float]:
        """Physical (W, H) of the target as the sensor sees it, and the box angle.

        Vertices are projected orthographically onto the plane through the target centre
        perpendicular to the line of sight, and measured along a box aligned with the
        projection of the body's up (z) axis: H along it, W across it. Looking nearly
        along the body's z axis (projected length < 0.2) the box is the image's axes.

        Parameters
        ----------
        t_s : float
            Time [s] (propeller and wing positions).
        pose : (4, 4)
            Target-to-world transform.
        sensor_position_m : (3,)
        which : "body", "deployed" or "instant" (see :meth:`points`).
        up : (3,)
            The sensor's up vector.
        transforms : list of (4, 4), optional
            :meth:`transforms` of ``t_s`` when the caller has them (computed otherwise).

        Returns
        -------
        W, H : float
            Extents [m] (truth ``size_body_m`` / ``size_deployed_m``).
        theta : float
            Angle [rad] of the box's H axis from the image's up, positive towards the
            image's +x (clockwise as displayed).
        """
        pose = np.asarray(pose, float)
        c = pose[:3, 3]
        d = c - np.asarray(sensor_position_m, float)
        d /= np.linalg.norm(d)
        r = np.cross(d, np.asarray(up, float))
        r /= np.linalg.norm(r)
        u = np.cross(r, d)
        q = apply(pose, self.points(t_s, which=which, transforms=transforms)) - c
        a, b = q @ r, q @ u
        zb = pose[:3, 2]
        za, zu = zb @ r, zb @ u
        theta = math.atan2(za, zu) if math.hypot(za, zu) >= 0.2 else 0.0
        s, co = math.sin(theta), math.cos(theta)
        W = float(np.ptp(a * co - b * s))
        H = float(np.ptp(a * s + b * co))
        return W, H, theta

    def flat_parts(self, t_s: float = 0.0) -> list[Part]:
        """The parts with meshes moved into the target frame at ``t_s`` (copies)."""
        out = []
        for p, T in zip(self.parts, self.transforms(t_s)):
            m = p.mesh.copy()
            m.apply_transform(T)
            out.append(Part(p.name, m, p.reflectance, p.opacity))
        return out
