"""Propellers: twisted, tapered two-blade meshes and their time-averaged swept disc
(translucent faces and rim whose opacities are the blades' fill fractions)."""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import trimesh

from ..pose import apply, rot_z, transform
from .shapes import SECTIONS, closed_loft, disc_caps, join, rim
from .target import Part


@dataclass(frozen=True)
class Blades:
    """A two-blade propeller in its rotor frame (spin axis +z, hub at the origin, blade
    mid-plane z = 0). Lengths in metres, angles in degrees; tables are (radius, value)."""

    radius: float
    chord: tuple[tuple[float, float], ...]
    pitch: tuple[tuple[float, float], ...]
    thickness: tuple[tuple[float, float], ...]
    root: float
    n_stations: int = 24


def blade_mesh(spec: Blades, spin: int) -> trimesh.Trimesh:
    """Both blades of ``spec`` for rotation ``spin`` (+1 anticlockwise seen from above, -1
    clockwise). Each blade is a twisted, tapered lens section whose leading edge (towards
    the motion) is higher, as on a propeller that thrusts along +z. Blade 1 lies along +x
    at zero angle; its tip section sits exactly at x = radius."""
    rho = spec.root + (spec.radius - spec.root) * (1 - np.cos(np.linspace(0, np.pi / 2, spec.n_stations)))
    rho[-1] = spec.radius
    tab = lambda t: np.interp(rho, [p[0] for p in t], [p[1] for p in t])  # noqa: E731
    c, beta, th = tab(spec.chord), np.radians(tab(spec.pitch)), tab(spec.thickness)
    secs = []
    for r_i, c_i, b_i, t_i in zip(rho, c, beta, th):
        e_c = np.array([0.0, spin * math.cos(b_i), math.sin(b_i)])  # trailing -> leading edge, LE up
        e_n = np.array([0.0, -spin * math.sin(b_i), math.cos(b_i)])  # upper surface normal
        ring = [(c_i / 2, 0.0), (0.1 * c_i, t_i / 2), (-c_i / 2, 0.0), (0.1 * c_i, -t_i / 2)]
        pts = [np.array([r_i, 0.0, 0.0]) + xi * e_c + eta * e_n for xi, eta in ring]
        secs.append(pts)
    one = closed_loft(np.array(secs))
    two = one.copy()
    two.apply_transform(transform(rot_z(180.0)))
    return join([one, two])


def _polys(tri2d: np.ndarray):
    import shapely

    e1, e2 = tri2d[:, 1] - tri2d[:, 0], tri2d[:, 2] - tri2d[:, 0]
    good = np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]) > 1e-14  # drop edge-on triangles
    return shapely.union_all(shapely.polygons(tri2d[good]))


@functools.lru_cache(maxsize=32)
def fill_fractions(spec: Blades, n_angles: int = 36) -> tuple[float, float, float, float]:
    """Swept-disc fill fractions of a two-blade propeller: ``(plan, side, z_lo, z_hi)``.

    ``plan``: blade area seen along the spin axis / disc area pi R^2 (solidity; the time
    average is the same). ``side``: the blades' silhouette seen edge-on (along x),
    averaged over blade angles in [0, 180) deg, / the swept disc's edge-on rectangle
    2 R (z_hi - z_lo). ``z_lo, z_hi``: the blades' extent along the spin axis.
    """
    m = blade_mesh(spec, +1)
    tri = m.triangles
    plan = _polys(tri[:, :, :2]).area / (math.pi * spec.radius ** 2)
    z_lo, z_hi = float(m.vertices[:, 2].min()), float(m.vertices[:, 2].max())
    side = []
    for psi in np.linspace(0.0, 180.0, n_angles, endpoint=False):
        t = tri @ rot_z(psi).T
        side.append(_polys(t[:, :, 1:]).area)
    side_frac = float(np.mean(side)) / (2 * spec.radius * (z_hi - z_lo))
    return float(plan), side_frac, z_lo, z_hi


def rotor_parts(label: str, spec: Blades, spin: int, reflectance: float, blur: str) -> list[Part]:
    """The moving parts of one rotor in its rotor frame: the blades, or the swept disc as
    two translucent parts (faces and rim, see :func:`elf4`)."""
    if blur == "blades":
        return [Part(f"prop_{label}", blade_mesh(spec, spin), reflectance)]
    plan, side, z_lo, z_hi = fill_fractions(spec)
    return [Part(f"prop_disc_{label}", disc_caps(spec.radius, z_lo, z_hi), reflectance, opacity=plan),
            Part(f"prop_rim_{label}", rim(spec.radius, z_lo, z_hi), reflectance, opacity=side)]


def swept_envelope(spec: Blades, mount: np.ndarray) -> np.ndarray:
    """Target-frame points bounding a rotor's swept disc (two circles at the blade extremes)."""
    _, _, z_lo, z_hi = fill_fractions(spec)
    ang = 2 * np.pi * np.arange(SECTIONS) / SECTIONS
    ring = np.stack([spec.radius * np.cos(ang), spec.radius * np.sin(ang)], axis=1)
    pts = np.vstack([np.c_[ring, np.full(SECTIONS, z_lo)], np.c_[ring, np.full(SECTIONS, z_hi)]])
    return apply(mount, pts)


def check_blur(blur: str) -> None:
    if blur not in ("disc", "blades"):
        raise ValueError(f"target.propeller_blur: must be 'disc' or 'blades', got {blur!r}")
