"""Target geometry: built-in targets and external meshes, as trimesh meshes in metres.

A target is a fixed list of rigid :class:`Part` (mesh + name + 1064 nm reflectance) and,
for articulated targets, a motion: ``Target.transforms(t)`` gives each part's 4x4
part-to-target transform at time ``t`` (spinning propellers, flapping wings). The number
of parts and every mesh's topology never change, so a renderer builds its scene once and
only moves vertices (``Target.placed(t, pose)`` gives ``(Part, 4x4 part-to-world)``).

Frames (see :mod:`sim.pose`): target (body) frame x right (starboard), y forward (nose),
z up, origin at the target's reference centre: for the vehicles the centre of the body's
side-view box. The *side view* looks along the body x axis (from the right): its image
width W runs along y (nose to tail) and its height H along z. With the default sensor
(looking north, +y) a vehicle is seen from the side when its nose points east or west
(yaw -90 or +90 deg).

Registered generators (``names()``): ``plate``, ``sphere`` (validation), ``elf4`` (DJI
Phantom 4 class quadcopter, the paper's target), ``fixed-wing``, ``bird``, ``balloon``, and
static clutter for scenes with several objects: ``building`` (a facade with windows),
``tree-line`` (trunks and crowns).
``create(name)`` gives a :class:`Target`; ``build(name)`` the flat list of parts at t = 0
(the original API); ``from_config(TargetConfig)`` does either, or loads an external mesh.

Reflectances are Lambertian albedos at 1064 nm; the values below are assumptions (no
1064 nm measurement of these materials is published that we know of), documented where
they are set.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import trimesh

from .pose import apply, rot_x, rot_y, rot_z, transform

__all__ = ["Part", "Target", "register", "names", "build", "create", "from_config", "load_mesh",
           "side_extent_m", "plate", "sphere", "elf4", "fixed_wing", "bird", "balloon", "building", "tree_line",
           "ELF4_BODY_SIDE_M", "ELF4_DEPLOYED_SIDE_M"]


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

    def points(self, t_s: float = 0.0, *, which: str = "instant") -> np.ndarray:
        """Target-frame vertices (N, 3) of ``which``: ``"body"`` (body parts), ``"deployed"``
        (body + swept envelope of the moving parts) or ``"instant"`` (all parts at t_s)."""
        if which not in ("body", "deployed", "instant"):
            raise ValueError(f"which: must be 'body', 'deployed' or 'instant', got {which!r}")
        Ts = self.transforms(t_s)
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
                       up=(0.0, 0.0, 1.0)) -> tuple[float, float, float]:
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
        q = apply(pose, self.points(t_s, which=which)) - c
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


_REGISTRY: dict[str, Callable[..., list[Part] | Target]] = {}


def register(name: str):
    """Register a generator ``fn(**params) -> list[Part] | Target`` under ``name``."""
    def deco(fn):
        _REGISTRY[name] = fn
        return fn

    return deco


def names() -> list[str]:
    """Names of the built-in targets."""
    return sorted(_REGISTRY)


def _static(name: str, parts: list[Part]) -> Target:
    return Target(name, tuple(parts), tuple(True for _ in parts))


def create(name: str, **params) -> Target:
    """Build the built-in target ``name`` as a :class:`Target` (see :func:`names`)."""
    if name not in _REGISTRY:
        raise ValueError(f"target.model: unknown target {name!r}; known: {', '.join(names())}")
    out = _REGISTRY[name](**params)
    return out if isinstance(out, Target) else _static(name, out)


def build(name: str, **params) -> list[Part]:
    """Build the built-in target ``name`` as a list of opaque parts in the target frame at
    t = 0 (the static API: no motion; a translucent swept-disc part comes back opaque with
    its :attr:`Part.effective_reflectance`). Articulated rendering uses :func:`create`."""
    if name not in _REGISTRY:
        raise ValueError(f"target.model: unknown target {name!r}; known: {', '.join(names())}")
    out = _REGISTRY[name](**params)
    if not isinstance(out, Target):
        return out
    return [Part(p.name, p.mesh, p.effective_reflectance) for p in out.flat_parts(0.0)]


def from_config(cfg) -> Target:
    """The :class:`Target` of a :class:`sim.scenario.TargetConfig` (model or mesh).

    Model parameters left None in the config take the generator's documented defaults;
    ``reflectance`` and ``size_m`` apply to plate, sphere and external meshes,
    ``body_reflectance`` to the vehicles (and the building's wall, the trees' foliage),
    ``width_m``, ``height_m``, ``layout_seed`` to the clutter.
    """
    if cfg.mesh is not None:
        return _static(Path(cfg.mesh).stem, load_mesh(cfg.mesh, unit=cfg.mesh_unit, scale=cfg.mesh_scale,
                                                      reflectance=cfg.reflectance))
    keys = ("body_reflectance", "propeller_reflectance", "propeller_rpm", "propeller_blur", "flap_hz",
            "width_m", "height_m", "layout_seed")
    params = {k: getattr(cfg, k) for k in keys if getattr(cfg, k, None) is not None}
    return create(cfg.model, size_m=cfg.size_m, reflectance=cfg.reflectance, **params)


# --------------------------------------------------------------------------- validation

@register("plate")
def plate(*, size_m: float = 1.0, reflectance: float = 0.3, **_) -> list[Part]:
    """Square plate of side ``size_m`` in the local x-z plane, normal along -y (facing
    a sensor that looks along +y). Tilt it with the target's orientation."""
    h = size_m / 2
    v = np.array([[-h, 0, -h], [h, 0, -h], [h, 0, h], [-h, 0, h]], float)
    f = np.array([[0, 2, 1], [0, 3, 2]])  # normals towards -y
    return [Part("plate", trimesh.Trimesh(v, f, process=False), reflectance)]


@register("sphere")
def sphere(*, size_m: float = 1.0, reflectance: float = 0.3, **_) -> list[Part]:
    """Sphere of diameter ``size_m`` (icosphere, 5 subdivisions: ~10k faces)."""
    m = trimesh.creation.icosphere(subdivisions=5, radius=size_m / 2)
    return [Part("sphere", m, reflectance)]


# --------------------------------------------------------------------------- mesh helpers

_SECTIONS = 64  # circle resolution; a multiple of 4 puts vertices on the +-x and +-y extremes


def _tube(p0, p1, radius: float, sections: int = 24) -> trimesh.Trimesh:
    return trimesh.creation.cylinder(radius=radius, segment=np.array([p0, p1], float), sections=sections)


def _vcyl(radius: float, z0: float, z1: float, x: float = 0.0, y: float = 0.0, sections: int = _SECTIONS) -> trimesh.Trimesh:
    """Closed cylinder about a vertical axis at (x, y), z0..z1, vertices at the axis extremes."""
    m = trimesh.creation.cylinder(radius=radius, height=z1 - z0, sections=sections)
    m.apply_translation([x, y, (z0 + z1) / 2])
    return m


def _box(extents, center=(0.0, 0.0, 0.0), rotation=None) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents, transform=transform(rotation, center))


def _ellipsoid(semi_axes, center=(0.0, 0.0, 0.0), count: int = 32) -> trimesh.Trimesh:
    """UV ellipsoid (vertices on the poles and, for count % 4 == 0, on the x and y extremes)."""
    m = trimesh.creation.uv_sphere(radius=1.0, count=[count + 1, count])
    m.apply_scale(np.asarray(semi_axes, float))
    m.apply_translation(center)
    return m


def _join(meshes) -> trimesh.Trimesh:
    return trimesh.util.concatenate(list(meshes))


def _closed_loft(sections: np.ndarray) -> trimesh.Trimesh:
    """Watertight mesh through closed cross-sections (S, P, 3) (a blade, a wing), capped
    at both ends, outward normals."""
    S, P, _ = sections.shape
    v = sections.reshape(-1, 3)
    faces = []
    for i in range(S - 1):
        for j in range(P):
            a, b = i * P + j, i * P + (j + 1) % P
            c, d = a + P, b + P
            faces += [[a, b, d], [a, d, c]]
    c0, c1 = len(v), len(v) + 1
    v = np.vstack([v, sections[0].mean(axis=0), sections[-1].mean(axis=0)])
    for j in range(P):
        faces.append([c0, (j + 1) % P, j])
        faces.append([c1, (S - 1) * P + j, (S - 1) * P + (j + 1) % P])
    m = trimesh.Trimesh(v, np.array(faces), process=False)
    if m.volume < 0:
        m.invert()
    return m


def _disc_caps(radius: float, z0: float, z1: float, sections: int = _SECTIONS) -> trimesh.Trimesh:
    """Two flat discs of ``radius`` at z0 (normal -z) and z1 (normal +z)."""
    ang = 2 * np.pi * np.arange(sections) / sections
    ring = np.stack([radius * np.cos(ang), radius * np.sin(ang)], axis=1)
    v = np.vstack([np.c_[ring, np.full(sections, z0)], [[0, 0, z0]], np.c_[ring, np.full(sections, z1)], [[0, 0, z1]]])
    c0, c1 = sections, 2 * sections + 1
    f = []
    for j in range(sections):
        k = (j + 1) % sections
        f.append([c0, k, j])  # bottom, facing -z
        f.append([c1, sections + 1 + j, sections + 1 + k])  # top, facing +z
    return trimesh.Trimesh(v, np.array(f), process=False)


def _rim(radius: float, z0: float, z1: float, sections: int = _SECTIONS) -> trimesh.Trimesh:
    """Open cylinder wall of ``radius`` from z0 to z1, outward normals."""
    ang = 2 * np.pi * np.arange(sections) / sections
    ring = np.stack([radius * np.cos(ang), radius * np.sin(ang)], axis=1)
    v = np.vstack([np.c_[ring, np.full(sections, z0)], np.c_[ring, np.full(sections, z1)]])
    f = []
    for j in range(sections):
        k = (j + 1) % sections
        f += [[j, k, sections + k], [j, sections + k, sections + j]]
    return trimesh.Trimesh(v, np.array(f), process=False)


# --------------------------------------------------------------------------- propellers

@dataclass(frozen=True)
class _Blades:
    """A two-blade propeller in its rotor frame (spin axis +z, hub at the origin, blade
    mid-plane z = 0). Lengths in metres, angles in degrees; tables are (radius, value)."""

    radius: float
    chord: tuple[tuple[float, float], ...]
    pitch: tuple[tuple[float, float], ...]
    thickness: tuple[tuple[float, float], ...]
    root: float
    n_stations: int = 24


def _blade_mesh(spec: _Blades, spin: int) -> trimesh.Trimesh:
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
    one = _closed_loft(np.array(secs))
    two = one.copy()
    two.apply_transform(transform(rot_z(180.0)))
    return _join([one, two])


def _polys(tri2d: np.ndarray):
    import shapely

    e1, e2 = tri2d[:, 1] - tri2d[:, 0], tri2d[:, 2] - tri2d[:, 0]
    good = np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]) > 1e-14  # drop edge-on triangles
    return shapely.union_all(shapely.polygons(tri2d[good]))


@functools.lru_cache(maxsize=32)
def _fill_fractions(spec: _Blades, n_angles: int = 36) -> tuple[float, float, float, float]:
    """Swept-disc fill fractions of a two-blade propeller: ``(plan, side, z_lo, z_hi)``.

    ``plan``: blade area seen along the spin axis / disc area pi R^2 (solidity; the time
    average is the same). ``side``: the blades' silhouette seen edge-on (along x),
    averaged over blade angles in [0, 180) deg, / the swept disc's edge-on rectangle
    2 R (z_hi - z_lo). ``z_lo, z_hi``: the blades' extent along the spin axis.
    """
    m = _blade_mesh(spec, +1)
    tri = m.triangles
    plan = _polys(tri[:, :, :2]).area / (math.pi * spec.radius ** 2)
    z_lo, z_hi = float(m.vertices[:, 2].min()), float(m.vertices[:, 2].max())
    side = []
    for psi in np.linspace(0.0, 180.0, n_angles, endpoint=False):
        t = tri @ rot_z(psi).T
        side.append(_polys(t[:, :, 1:]).area)
    side_frac = float(np.mean(side)) / (2 * spec.radius * (z_hi - z_lo))
    return float(plan), side_frac, z_lo, z_hi


def _rotor_parts(label: str, spec: _Blades, spin: int, reflectance: float, blur: str) -> list[Part]:
    """The moving parts of one rotor in its rotor frame: the blades, or the swept disc as
    two translucent parts (faces and rim, see :func:`elf4`)."""
    if blur == "blades":
        return [Part(f"prop_{label}", _blade_mesh(spec, spin), reflectance)]
    plan, side, z_lo, z_hi = _fill_fractions(spec)
    return [Part(f"prop_disc_{label}", _disc_caps(spec.radius, z_lo, z_hi), reflectance, opacity=plan),
            Part(f"prop_rim_{label}", _rim(spec.radius, z_lo, z_hi), reflectance, opacity=side)]


def _envelope(spec: _Blades, mount: np.ndarray) -> np.ndarray:
    """Target-frame points bounding a rotor's swept disc (two circles at the blade extremes)."""
    _, _, z_lo, z_hi = _fill_fractions(spec)
    ang = 2 * np.pi * np.arange(_SECTIONS) / _SECTIONS
    ring = np.stack([spec.radius * np.cos(ang), spec.radius * np.sin(ang)], axis=1)
    pts = np.vstack([np.c_[ring, np.full(_SECTIONS, z_lo)], np.c_[ring, np.full(_SECTIONS, z_hi)]])
    return apply(mount, pts)


def _check_blur(blur: str) -> None:
    if blur not in ("disc", "blades"):
        raise ValueError(f"target.propeller_blur: must be 'disc' or 'blades', got {blur!r}")


def _check_frac(name: str, value: float) -> None:
    if not 0 < value <= 1:
        raise ValueError(f"target.{name}: must be in (0, 1], got {value!r}")


# --------------------------------------------------------------------------- elf4

ELF4_BODY_SIDE_M = (0.2895, 0.180)  # paper Sec. 2 / docs/physics.md#targets-and-reflectance: fuselage, side view
ELF4_DEPLOYED_SIDE_M = (0.490, 0.194)  # with propellers
_MM = 1e-3
# DJI 9450 propeller: 9.4 in = 240 mm diameter. Rotor axes at (+-a, +-a) with
# a = 490/2 - 120 = 125 mm (diagonal 353.6 mm; DJI quotes 350 mm, 1 % less), so the
# side view with propellers spans exactly 490 mm.
_ELF4_PROP = _Blades(
    radius=120 * _MM,
    chord=((10 * _MM, 14 * _MM), (36 * _MM, 26 * _MM), (96 * _MM, 18 * _MM), (114 * _MM, 10 * _MM), (120 * _MM, 2 * _MM)),
    pitch=((10 * _MM, 24.0), (120 * _MM, 9.0)),
    thickness=((10 * _MM, 2.5 * _MM), (120 * _MM, 0.8 * _MM)),
    root=10 * _MM,
)
_ELF4_ROTORS = (("fr", +1.0, +1.0, +1), ("fl", -1.0, +1.0, -1), ("rl", -1.0, -1.0, +1), ("rr", +1.0, -1.0, -1))
_ELF4_PHASE_DEG = (0.0, 45.0, 90.0, 135.0)


@register("elf4")
def elf4(*, body_reflectance: float = 0.55, propeller_reflectance: float = 0.40, propeller_rpm: float = 5500.0,
         propeller_blur: str = "disc", motor_reflectance: float = 0.30, camera_reflectance: float = 0.10,
         **_) -> Target:
    """DJI Phantom 4 ("Elf 4") class quadcopter, the paper's target (docs/physics.md#targets-and-reflectance).

    Geometry (target frame, see the module docstring): X layout, rotor axes at
    (+-125, +-125) mm; side view of the body (shell, arms, motor pods, motors, landing
    gear, gimbal camera) 289.5 mm x 180 mm (W along the nose, H), with the propellers
    490 mm x 194 mm: the 240 mm discs overhang the pods by 100.25 mm each way and the
    blade tips rise 14 mm above the shell. The origin is the centre of the body's side
    box; the blade tops are at z = +104 mm, the skids at z = -90 mm.

    Parts (fixed): ``fuselage`` (shell, arms, pods, gear: white polycarbonate),
    ``motors`` (4 bells), ``camera`` (gimbal), ``prop_hubs`` (4 propeller hubs, static:
    they are round), then per rotor fr, fl, rl, rr either ``prop_<r>`` (``propeller_blur
    = "blades"``) or ``prop_disc_<r>`` + ``prop_rim_<r>`` (``"disc"``, the default).
    Every propeller part's name starts with ``prop``; ``Target.body`` flags the body.

    Rotors (DJI numbering): fr and rl spin anticlockwise seen from above, fl and rr
    clockwise (adjacent rotors counter-rotate). Blade angle of rotor k at time t:
    ``psi_k(t) = psi0_k + spin_k * 360 * rpm / 60 * t`` [deg] with psi0 = 0, 45, 90, 135 deg.
    Default 5500 rpm: hover of a 1.38 kg aircraft on four 9.4 in props (thrust
    C_T rho n^2 D^4 = m g / 4 with C_T ~ 0.1 gives n ~ 91 rev/s) (assumption).

    Motion blur: at 5500 rpm a 10 ms frame (200 pulses at 20 kHz) spans 0.9 revolutions,
    and two blades sweep the whole disc every half turn, so a frame sees the time average.
    ``"disc"`` models it as each rotor's swept volume, a closed flat cylinder of the tip
    radius spanning the blades' thickness along the axis (9.4 mm), split into two parts:
    its two faces with opacity = the blades' plan-area fraction of the disc (solidity,
    ~0.10) and its rim with opacity = the blades' edge-on silhouette averaged over the
    blade angle as a fraction of the rim's edge-on rectangle (~0.4); both computed from
    the blade mesh. Seen from the side (the paper's geometry) the return is the rim's,
    from above or below the faces'; intermediate views are approximate, and a ray that
    crosses both walls of the rim occludes a little more than the real blades. Slow
    rotors or sub-frame rendering: ``"blades"`` gives the instantaneous blades, and a
    renderer may average ``transforms(t)`` at several times within the frame.

    Reflectances at 1064 nm (assumptions): white glossy polycarbonate shell, 0.55 — TiO2
    pigmented white plastics reflect ~0.7-0.8 hemispherically near 1 um, less the
    specular gloss that a Lambertian model does not return, and the brief's 0.5-0.6;
    polypropylene propellers (grey/white, thin and translucent), 0.40; motor bells
    (anodised aluminium / steel), 0.30; camera and gimbal (dark grey), 0.10.
    """
    _check_blur(propeller_blur)
    for n, v in (("body_reflectance", body_reflectance), ("propeller_reflectance", propeller_reflectance)):
        _check_frac(n, v)
    if not propeller_rpm >= 0:
        raise ValueError(f"target.propeller_rpm: must be >= 0, got {propeller_rpm!r}")
    mm = _MM
    a = 125 * mm
    pod_r = ELF4_BODY_SIDE_M[0] / 2 - a  # 19.75 mm: the pods set the body's side width
    # --- body, in mm-like layout then shifted to centre the side box
    shell = _ellipsoid((62 * mm, 100 * mm, 38 * mm), (0, 0, 52 * mm))  # z 14..90 mm
    arms, pods, bells, struts = [], [], [], []
    for _, sx, sy, _ in _ELF4_ROTORS:
        ang = math.degrees(math.atan2(sy, sx))
        length = math.hypot(a, a)
        arms.append(_box((length, 26 * mm, 18 * mm), (sx * a / 2, sy * a / 2, 60 * mm), rot_z(ang)))
        pods.append(_vcyl(pod_r, 44 * mm, 72 * mm, sx * a, sy * a))
        bells.append(_vcyl(14 * mm, 72 * mm, 82 * mm, sx * a, sy * a))
        struts.append(_tube((sx * 112 * mm, sy * 118 * mm, 46 * mm), (sx * 100 * mm, sy * 112 * mm, -85.5 * mm), 5 * mm))
    skids = []
    for sx in (-1.0, 1.0):  # along y; a vertex on the bottom line sets z = -90 mm exactly
        sk = _vcyl(4.5 * mm, -126 * mm, 126 * mm, sections=32)
        sk.apply_transform(transform(rot_x(90.0), (sx * 100 * mm, 0, -85.5 * mm)))
        skids.append(sk)
    fuselage = _join([shell, *arms, *pods, *struts, *skids])
    motors = _join(bells)
    camera = _join([_ellipsoid((20 * mm, 20 * mm, 20 * mm), (0, 80 * mm, -2 * mm), 16),
                    _vcyl(8 * mm, -2 * mm, 32 * mm, 0, 80 * mm, sections=16)])
    body = np.vstack([fuselage.vertices, motors.vertices, camera.vertices])
    shift = -np.array([0.0, (body[:, 1].min() + body[:, 1].max()) / 2, (body[:, 2].min() + body[:, 2].max()) / 2])
    for m in (fuselage, motors, camera):
        m.apply_translation(shift)
    z_bottom = body[:, 2].min() + shift[2]
    # --- propellers: blade tops at z_bottom + 194 mm
    _, _, z_lo, z_hi = _fill_fractions(_ELF4_PROP)
    z_mid = z_bottom + ELF4_DEPLOYED_SIDE_M[1] - z_hi
    bell_top = 82 * mm + shift[2]
    hubs = _join([_vcyl(9 * mm, bell_top, z_mid + 1 * mm, sx * a, sy * a, sections=24) for _, sx, sy, _ in _ELF4_ROTORS])
    mounts = [transform(None, (sx * a, sy * a, z_mid)) for _, sx, sy, _ in _ELF4_ROTORS]
    rotor_parts = [_rotor_parts(lab, _ELF4_PROP, spin, propeller_reflectance, propeller_blur)
                   for lab, _, _, spin in _ELF4_ROTORS]
    parts = [Part("fuselage", fuselage, body_reflectance), Part("motors", motors, motor_reflectance),
             Part("camera", camera, camera_reflectance), Part("prop_hubs", hubs, propeller_reflectance)]
    owner = []  # rotor index of each moving part
    for k, rp in enumerate(rotor_parts):
        parts += rp
        owner += [k] * len(rp)
    spins = [s for *_, s in _ELF4_ROTORS]
    rev_per_s = propeller_rpm / 60.0
    spinning = propeller_blur == "blades"

    def motion(t_s: float) -> list[np.ndarray]:
        out = [np.eye(4)] * 4
        for k in owner:
            psi = _ELF4_PHASE_DEG[k] + spins[k] * 360.0 * rev_per_s * t_s if spinning else 0.0
            out.append(mounts[k] @ transform(rot_z(psi)))
        return out

    envelope = np.vstack([_envelope(_ELF4_PROP, M) for M in mounts] + [hubs.vertices])
    plan, side, _, _ = _fill_fractions(_ELF4_PROP)
    info = {"propeller_rpm": propeller_rpm, "propeller_blur": propeller_blur, "rotors": [r[0] for r in _ELF4_ROTORS],
            "spin": spins, "phase_deg": list(_ELF4_PHASE_DEG), "prop_radius_m": _ELF4_PROP.radius,
            "rotor_axes_m": [tuple(M[:3, 3]) for M in mounts], "disc_opacity_faces": plan, "disc_opacity_rim": side}
    return Target("elf4", tuple(parts), (True, True, True) + (False,) * (len(parts) - 3), motion, envelope, info)


def blade_angles_deg(target: Target, t_s: float) -> np.ndarray:
    """Blade angle [deg] of each rotor at ``t_s`` (elf4 with ``propeller_blur="blades"``)."""
    info = target.info
    rev = info["propeller_rpm"] / 60.0
    return np.array([p + s * 360.0 * rev * t_s for p, s in zip(info["phase_deg"], info["spin"])])


# --------------------------------------------------------------------------- fixed-wing

_FW_PROP = _Blades(
    radius=0.11,
    chord=((0.012, 0.014), (0.04, 0.024), (0.09, 0.016), (0.11, 0.003)),
    pitch=((0.012, 30.0), (0.11, 12.0)),
    thickness=((0.012, 0.004), (0.11, 0.0012)),
    root=0.012,
)


@register("fixed-wing")
def fixed_wing(*, body_reflectance: float = 0.60, propeller_reflectance: float = 0.10, propeller_rpm: float = 8000.0,
               propeller_blur: str = "disc", **_) -> Target:
    """Small fixed-wing UAV (Skywalker/Bixler class): 1.6 m span, 1.06 m long.

    High wing 1.6 m x 0.20 m on a 1.0 m fuselage (diameter 0.12 m), tailplane 0.45 m,
    fin 0.16 m; tractor propeller of 0.22 m diameter on the nose, axis +y, spinning at
    ``propeller_rpm`` (default 8000, cruise; assumption) with the same blur models as
    :func:`elf4`. Parts: ``airframe`` (body), ``prop_hub`` and ``prop_nose`` or
    ``prop_disc_nose`` + ``prop_rim_nose``.
    Reflectances (assumptions): white EPO foam airframe 0.60 (a strongly scattering foam,
    painted), black nylon propeller 0.10.
    """
    _check_blur(propeller_blur)
    fus = trimesh.creation.capsule(height=0.88, radius=0.06, count=[24, 24])  # along z, 1.0 m overall
    fus.apply_transform(transform(rot_x(-90.0)))
    wing = _box((1.6, 0.20, 0.025), (0, 0.08, 0.05))
    htail = _box((0.45, 0.12, 0.012), (0, -0.44, 0.02))
    fin = _box((0.012, 0.14, 0.16), (0, -0.45, 0.10))
    airframe = _join([fus, wing, htail, fin])
    _, _, z_lo, z_hi = _fill_fractions(_FW_PROP)
    nose = float(fus.vertices[:, 1].max())
    mount = transform(rot_x(-90.0), (0, nose + 0.02 - z_lo, 0))  # rotor +z -> body +y
    hub = _tube((0, nose - 0.01, 0), (0, nose + 0.02 - z_lo + z_hi, 0), 0.015, sections=24)
    rp = _rotor_parts("nose", _FW_PROP, +1, propeller_reflectance, propeller_blur)
    parts = [Part("airframe", airframe, body_reflectance), Part("prop_hub", hub, propeller_reflectance), *rp]
    rev = propeller_rpm / 60.0
    spinning = propeller_blur == "blades"

    def motion(t_s: float) -> list[np.ndarray]:
        psi = 360.0 * rev * t_s if spinning else 0.0
        return [np.eye(4), np.eye(4)] + [mount @ transform(rot_z(psi))] * len(rp)

    envelope = np.vstack([_envelope(_FW_PROP, mount), hub.vertices])
    info = {"propeller_rpm": propeller_rpm, "propeller_blur": propeller_blur, "span_m": 1.6}
    return Target("fixed-wing", tuple(parts), (True, False) + (False,) * len(rp), motion, envelope, info)


# --------------------------------------------------------------------------- bird

@register("bird")
def bird(*, body_reflectance: float = 0.35, flap_hz: float = 4.0, flap_amplitude_deg: float = 35.0,
         flap_mean_deg: float = 10.0, **_) -> Target:
    """Flapping bird (gull/crow class): 0.79 m span, 0.45 m long.

    Torso (ellipsoid 0.09 x 0.30 x 0.09 m), head, tail; two wings, each a tapered plate
    0.36 m long (chord 0.14 m to 0.05 m) hinged at the shoulders on the body's y axis.
    Wing elevation (right wing tip up is positive, the left mirrors it):
    ``phi(t) = flap_mean_deg + flap_amplitude_deg * sin(2 pi flap_hz t)``; default 4 Hz
    (pigeons flap at 5-7 Hz, gulls near 3 Hz). A 10 ms frame spans 4 % of a stroke, so
    the wings are rendered where they are at the frame's mid-time. Parts: ``torso``
    (body: torso, head, tail), ``wing_r``, ``wing_l``; "deployed" adds the wings'
    envelope over a stroke. Plumage reflectance 0.35 at 1064 nm (assumption: feathers
    are bright in the near infrared, grey plumage).
    """
    if not flap_hz > 0:
        raise ValueError(f"target.flap_hz: must be > 0, got {flap_hz!r}")
    torso = _join([_ellipsoid((0.045, 0.15, 0.045)), _ellipsoid((0.035, 0.035, 0.035), (0, 0.17, 0.02), 16),
                   _box((0.08, 0.10, 0.006), (0, -0.19, 0.0))])
    span, c_root, c_tip = 0.36, 0.14, 0.05
    xs = np.linspace(0.0, span, 12)
    secs = []
    for x in xs:
        c = c_root + (c_tip - c_root) * x / span
        t = 0.012 * (1 - 0.7 * x / span)
        secs.append([(x, 0.35 * c, 0.0), (x, 0.0, t / 2), (x, -0.65 * c, 0.0), (x, 0.0, -t / 2)])
    wing_r = _closed_loft(np.array(secs))
    wing_l = wing_r.copy()
    wing_l.apply_transform(np.diag([-1.0, 1.0, 1.0, 1.0]))
    if wing_l.volume < 0:  # keep outward normals whatever the mirror did to the winding
        wing_l.invert()
    sh_r, sh_l = (0.035, 0.03, 0.02), (-0.035, 0.03, 0.02)
    w = 2 * math.pi * flap_hz

    def phi(t_s: float) -> float:
        return flap_mean_deg + flap_amplitude_deg * math.sin(w * t_s)

    def motion(t_s: float) -> list[np.ndarray]:
        p = phi(t_s)
        return [np.eye(4), transform(rot_y(-p), sh_r), transform(rot_y(p), sh_l)]

    strokes = np.linspace(0, 1 / flap_hz, 16, endpoint=False)
    env = np.vstack([np.vstack([apply(T1, wing_r.vertices), apply(T2, wing_l.vertices)])
                     for _, T1, T2 in (motion(t) for t in strokes)])
    parts = (Part("torso", torso, body_reflectance), Part("wing_r", wing_r, body_reflectance),
             Part("wing_l", wing_l, body_reflectance))
    info = {"flap_hz": flap_hz, "flap_amplitude_deg": flap_amplitude_deg, "flap_mean_deg": flap_mean_deg,
            "span_m": 2 * (0.035 + span)}
    return Target("bird", parts, (True, False, False), motion, env, info)


def flap_angle_deg(target: Target, t_s: float) -> float:
    """Right-wing elevation [deg] of a :func:`bird` at ``t_s``."""
    i = target.info
    return i["flap_mean_deg"] + i["flap_amplitude_deg"] * math.sin(2 * math.pi * i["flap_hz"] * t_s)


# --------------------------------------------------------------------------- balloon

@register("balloon")
def balloon(*, body_reflectance: float = 0.45, diameter_m: float = 0.40, height_m: float = 0.44,
            string_m: float = 1.0, **_) -> Target:
    """Party/sounding balloon: ellipsoid ``diameter_m`` x ``height_m`` (default 0.40 x 0.44
    m) centred at the origin, a knot, and an optional 2 mm string ``string_m`` long
    hanging below it (0: none). Parts ``envelope`` + knot (body) and ``string``.
    Latex reflectance 0.45 at 1064 nm (assumption: coloured latex is bright and partly
    translucent in the near infrared); cotton string 0.6.
    """
    if not (diameter_m > 0 and height_m > 0 and string_m >= 0):
        raise ValueError(f"target: balloon needs diameter_m, height_m > 0 and string_m >= 0, got "
                         f"{diameter_m!r}, {height_m!r}, {string_m!r}")
    env = _ellipsoid((diameter_m / 2, diameter_m / 2, height_m / 2), count=48)
    z_knot = -height_m / 2
    knot = trimesh.creation.cone(radius=0.012, height=0.025, sections=16)
    knot.apply_transform(transform(rot_x(180.0), (0, 0, z_knot + 0.005)))
    parts = [Part("envelope", _join([env, knot]), body_reflectance)]
    body = [True]
    if string_m > 0:
        z0 = z_knot - 0.02
        parts.append(Part("string", _box((0.002, 0.002, string_m), (0, 0, z0 - string_m / 2)), 0.6))
        body.append(False)
    return Target("balloon", tuple(parts), tuple(body), None, None, {"diameter_m": diameter_m, "string_m": string_m})


# --------------------------------------------------------------------------- clutter

@register("building")
def building(*, width_m: float = 40.0, height_m: float = 60.0, body_reflectance: float = 0.30,
             glass_reflectance: float = 0.05, floor_m: float = 3.5, bay_m: float = 3.0,
             window_m: tuple[float, float] = (1.5, 1.8), sill_m: float = 0.9, depth_m: float = 0.5, **_) -> Target:
    """Building facade: a wall ``width_m`` x ``height_m`` with a grid of windows.

    The wall is a box in the local x-z plane (x across, z up) whose front face lies at
    y = 0 facing -y (a sensor looking along +y sees it head-on, like :func:`plate`),
    ``depth_m`` thick behind it. The origin is the foot of the facade's centre: a
    ``position_m`` with z = 0 stands it on the ground. Windows: one per bay of ``bay_m``
    (3 m) on every floor of ``floor_m`` (3.5 m), ``window_m`` = (1.5, 1.8) m wide x tall,
    sill ``sill_m`` above the floor, centred in the bay; each a flat pane 2 cm proud of
    the wall (a recessed window would need holes in the wall; the 2 cm shift is below the
    7.5 cm TDC bin). Parts: ``wall``, ``glass`` (both body: static).

    Reflectances at 1064 nm (assumptions): weathered grey concrete 0.30 (``body_reflectance``;
    construction-concrete spectra of the ASTER/ECOSTRESS spectral library lie near 0.3-0.4
    around 1 um); glass 0.05 (``glass_reflectance``): float glass reflects ~4 % per surface
    specularly (Fresnel, n = 1.5) and returns almost nothing diffusely to an off-normal
    sensor, so a window's return is the dim room behind it, a dark Lambertian stand-in.
    A few hundred faces.
    """
    for n, v in (("body_reflectance", body_reflectance), ("glass_reflectance", glass_reflectance)):
        _check_frac(n, v)
    ww, wh = (float(x) for x in window_m)
    if not (width_m > 0 and height_m > 0 and depth_m > 0 and floor_m > 0 and bay_m > 0):
        raise ValueError(f"target: building needs width_m, height_m > 0, got {width_m!r}, {height_m!r}")
    if not (0 < ww < bay_m and 0 < wh and sill_m >= 0 and sill_m + wh < floor_m):
        raise ValueError(f"target: building windows {window_m!r} with sill {sill_m!r} do not fit a "
                         f"{bay_m!r} m bay of a {floor_m!r} m floor")
    wall = _box((width_m, depth_m, height_m), (0.0, depth_m / 2, height_m / 2))
    n_bays, n_floors = int(width_m // bay_m), int(height_m // floor_m)
    x0 = -n_bays * bay_m / 2
    v, f = [], []
    for i in range(n_bays):
        xc = x0 + (i + 0.5) * bay_m
        for j in range(n_floors):
            z = j * floor_m + sill_m
            k = len(v)
            v += [[xc - ww / 2, -0.02, z], [xc + ww / 2, -0.02, z], [xc + ww / 2, -0.02, z + wh], [xc - ww / 2, -0.02, z + wh]]
            f += [[k, k + 1, k + 2], [k, k + 2, k + 3]]  # normals towards -y
    parts = [Part("wall", wall, body_reflectance)]
    if f:
        parts.append(Part("glass", trimesh.Trimesh(np.array(v, float), np.array(f), process=False), glass_reflectance))
    info = {"width_m": width_m, "height_m": height_m, "windows": len(f) // 2, "bay_m": bay_m, "floor_m": floor_m}
    return Target("building", tuple(parts), tuple(True for _ in parts), None, None, info)


@register("tree-line")
def tree_line(*, width_m: float = 40.0, height_m: float = 10.0, layout_seed: int = 0, body_reflectance: float = 0.45,
              trunk_reflectance: float = 0.30, spacing_m: float = 5.0, **_) -> Target:
    """A line of deciduous trees along the local x axis, ``width_m`` long, feet at z = 0.

    One tree per ``spacing_m`` (5 m), at seeded positions (+-20 % of the spacing along
    the line, +-1.5 m across it) and heights (``height_m`` x U(0.8, 1.2)); for a tree of
    height h: trunk a cylinder of radius 0.1 + 0.015 h from the ground to 0.5 h, crown an
    ellipsoid from 0.35 h to h (semi-axes 0.22 h x U(0.85, 1.15) across, 0.325 h up).
    Parts ``trunks``, ``crowns`` (both body: static); ~300 faces per tree. Sizes and
    positions come from ``numpy.random.default_rng([layout_seed, STREAM])``.

    Reflectances at 1064 nm (assumptions): foliage 0.45 (``body_reflectance``): green
    leaves sit on the near-infrared plateau, 0.4-0.5 from 750 to 1300 nm (PROSPECT-class
    leaf spectra); a solid crown ignores the gaps and self-shadowing that make a real
    canopy's return lower and spread in range. Bark 0.30.
    """
    for n, v in (("body_reflectance", body_reflectance), ("trunk_reflectance", trunk_reflectance)):
        _check_frac(n, v)
    if not (width_m > 0 and height_m > 0 and spacing_m > 0):
        raise ValueError(f"target: tree-line needs width_m, height_m > 0, got {width_m!r}, {height_m!r}")
    rng = np.random.default_rng([int(layout_seed), 0x54524545])  # "TREE"
    n = max(1, int(round(width_m / spacing_m)))
    xs = -width_m / 2 + (np.arange(n) + 0.5) * (width_m / n) + rng.uniform(-0.2, 0.2, n) * spacing_m
    ys = rng.uniform(-1.5, 1.5, n)
    hs = height_m * rng.uniform(0.8, 1.2, n)
    rs = rng.uniform(0.85, 1.15, n)
    trunks, crowns = [], []
    for x, y, h, r in zip(xs, ys, hs, rs):
        trunks.append(_vcyl(0.1 + 0.015 * h, 0.0, 0.5 * h, x, y, sections=12))
        crowns.append(_ellipsoid((0.22 * h * r, 0.22 * h * r, 0.325 * h), (x, y, 0.675 * h), count=12))
    parts = (Part("trunks", _join(trunks), trunk_reflectance), Part("crowns", _join(crowns), body_reflectance))
    info = {"trees": n, "x_m": xs.tolist(), "y_m": ys.tolist(), "height_m": hs.tolist(), "layout_seed": int(layout_seed)}
    return Target("tree-line", parts, (True, True), None, None, info)


# --------------------------------------------------------------------------- external meshes

_UNIT_TO_M = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}


def load_mesh(path: str | Path, *, unit: str = "m", scale: float = 1.0, reflectance: float = 0.3,
              center: bool = True) -> list[Part]:
    """Load an external mesh (STL, OBJ, PLY via trimesh) as one part, converted to metres.

    ``center`` moves the bounding-box centre to the origin.
    """
    path = Path(path)
    try:
        loaded = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many types on bad files
        raise ValueError(f"target.mesh: cannot read {path}: {exc}") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ValueError(f"target.mesh: {path} holds no triangles")
    if unit not in _UNIT_TO_M:
        raise ValueError(f"target.mesh_unit: must be one of {', '.join(_UNIT_TO_M)}, got {unit!r}")
    m = loaded.copy()
    m.apply_scale(_UNIT_TO_M[unit] * scale)
    if center:
        m.apply_translation(-m.bounds.mean(axis=0))
    return [Part(path.stem, m, reflectance)]
