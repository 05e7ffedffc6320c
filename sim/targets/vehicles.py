"""Vehicles: the DJI Phantom 4 class quadcopter ("Elf 4", the paper's target), a small
fixed-wing UAV, a flapping bird and a balloon; frames as in :mod:`sim.targets`."""
from __future__ import annotations

import math

import numpy as np
import trimesh

from ..pose import apply, rot_x, rot_y, rot_z, transform
from .propellers import Blades, check_blur, fill_fractions, rotor_parts, swept_envelope
from .registry import check_fraction, register
from .shapes import box, closed_loft, ellipsoid, join, tube, vcyl
from .target import Part, Target


ELF4_BODY_SIDE_M = (0.2895, 0.180)  # paper Sec. 2 / docs/physics.md#targets-and-reflectance: fuselage, side view
ELF4_DEPLOYED_SIDE_M = (0.490, 0.194)  # with propellers
_MM = 1e-3
# DJI 9450 propeller: 9.4 in = 240 mm diameter. Rotor axes at (+-a, +-a) with
# a = 490/2 - 120 = 125 mm (diagonal 353.6 mm; DJI quotes 350 mm, 1 % less), so the
# side view with propellers spans exactly 490 mm.
_ELF4_PROP = Blades(
    radius=120 * _MM,
    chord=((10 * _MM, 14 * _MM), (36 * _MM, 26 * _MM), (96 * _MM, 18 * _MM), (114 * _MM, 10 * _MM), (120 * _MM, 2 * _MM)),
    pitch=((10 * _MM, 24.0), (120 * _MM, 9.0)),
    thickness=((10 * _MM, 2.5 * _MM), (120 * _MM, 0.8 * _MM)),
    root=10 * _MM,
)
_ELF4_ROTORS = (("fr", +1.0, +1.0, +1), ("fl", -1.0, +1.0, -1), ("rl", -1.0, -1.0, +1), ("rr", +1.0, -1.0, -1))
_ELF4_PHASE_DEG = (0.0, 45.0, 90.0, 135.0)
_ELF4_ARM_M = 125 * _MM  # rotor axes at (+-a, +-a)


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
    check_blur(propeller_blur)
    for n, v in (("body_reflectance", body_reflectance), ("propeller_reflectance", propeller_reflectance)):
        check_fraction(n, v)
    if not propeller_rpm >= 0:
        raise ValueError(f"target.propeller_rpm: must be >= 0, got {propeller_rpm!r}")
    fuselage, motors, camera, z_bottom, bell_top = _elf4_body()
    # --- propellers: blade tops at z_bottom + 194 mm
    a = _ELF4_ARM_M
    _, _, z_lo, z_hi = fill_fractions(_ELF4_PROP)
    z_mid = z_bottom + ELF4_DEPLOYED_SIDE_M[1] - z_hi
    hubs = join([vcyl(9 * _MM, bell_top, z_mid + 1 * _MM, sx * a, sy * a, sections=24) for _, sx, sy, _ in _ELF4_ROTORS])
    mounts = [transform(None, (sx * a, sy * a, z_mid)) for _, sx, sy, _ in _ELF4_ROTORS]
    rotors = [rotor_parts(lab, _ELF4_PROP, spin, propeller_reflectance, propeller_blur)
              for lab, _, _, spin in _ELF4_ROTORS]
    parts = [Part("fuselage", fuselage, body_reflectance), Part("motors", motors, motor_reflectance),
             Part("camera", camera, camera_reflectance), Part("prop_hubs", hubs, propeller_reflectance)]
    owner = []  # rotor index of each moving part
    for k, rp in enumerate(rotors):
        parts += rp
        owner += [k] * len(rp)
    spins = [s for *_, s in _ELF4_ROTORS]
    motion = _elf4_motion(mounts, owner, spins, propeller_rpm / 60.0, propeller_blur == "blades")
    envelope = np.vstack([swept_envelope(_ELF4_PROP, M) for M in mounts] + [hubs.vertices])
    plan, side, _, _ = fill_fractions(_ELF4_PROP)
    info = {"propeller_rpm": propeller_rpm, "propeller_blur": propeller_blur, "rotors": [r[0] for r in _ELF4_ROTORS],
            "spin": spins, "phase_deg": list(_ELF4_PHASE_DEG), "prop_radius_m": _ELF4_PROP.radius,
            "rotor_axes_m": [tuple(M[:3, 3]) for M in mounts], "disc_opacity_faces": plan, "disc_opacity_rim": side}
    return Target("elf4", tuple(parts), (True, True, True) + (False,) * (len(parts) - 3), motion, envelope, info)


def _elf4_body() -> tuple[trimesh.Trimesh, trimesh.Trimesh, trimesh.Trimesh, float, float]:
    """The Elf 4's body meshes in the target frame (centred on the body's side box):
    ``(fuselage, motors, camera, z_bottom, bell_top)``, the last two the z [m] of the
    skids' bottom line and of the motor bells' tops."""
    mm = _MM
    a = _ELF4_ARM_M
    pod_r = ELF4_BODY_SIDE_M[0] / 2 - a  # 19.75 mm: the pods set the body's side width
    # --- body, in mm-like layout then shifted to centre the side box
    shell = ellipsoid((62 * mm, 100 * mm, 38 * mm), (0, 0, 52 * mm))  # z 14..90 mm
    arms, pods, bells, struts = [], [], [], []
    for _, sx, sy, _ in _ELF4_ROTORS:
        ang = math.degrees(math.atan2(sy, sx))
        length = math.hypot(a, a)
        arms.append(box((length, 26 * mm, 18 * mm), (sx * a / 2, sy * a / 2, 60 * mm), rot_z(ang)))
        pods.append(vcyl(pod_r, 44 * mm, 72 * mm, sx * a, sy * a))
        bells.append(vcyl(14 * mm, 72 * mm, 82 * mm, sx * a, sy * a))
        struts.append(tube((sx * 112 * mm, sy * 118 * mm, 46 * mm), (sx * 100 * mm, sy * 112 * mm, -85.5 * mm), 5 * mm))
    skids = []
    for sx in (-1.0, 1.0):  # along y; a vertex on the bottom line sets z = -90 mm exactly
        sk = vcyl(4.5 * mm, -126 * mm, 126 * mm, sections=32)
        sk.apply_transform(transform(rot_x(90.0), (sx * 100 * mm, 0, -85.5 * mm)))
        skids.append(sk)
    fuselage = join([shell, *arms, *pods, *struts, *skids])
    motors = join(bells)
    camera = join([ellipsoid((20 * mm, 20 * mm, 20 * mm), (0, 80 * mm, -2 * mm), 16),
                   vcyl(8 * mm, -2 * mm, 32 * mm, 0, 80 * mm, sections=16)])
    body = np.vstack([fuselage.vertices, motors.vertices, camera.vertices])
    shift = -np.array([0.0, (body[:, 1].min() + body[:, 1].max()) / 2, (body[:, 2].min() + body[:, 2].max()) / 2])
    for m in (fuselage, motors, camera):
        m.apply_translation(shift)
    z_bottom = body[:, 2].min() + shift[2]
    bell_top = 82 * mm + shift[2]
    return fuselage, motors, camera, z_bottom, bell_top


def _elf4_motion(mounts: list[np.ndarray], owner: list[int], spins: list[int], rev_per_s: float, spinning: bool):
    """The Elf 4's ``motion(t_s)``: identity for the 4 static parts, then for each moving
    part of rotor ``owner[i]`` its mount (4, 4) times the blade rotation ``psi_k(t)``
    about +z (0 when not ``spinning``: the swept disc)."""
    def motion(t_s: float) -> list[np.ndarray]:
        out = [np.eye(4)] * 4
        for k in owner:
            psi = _ELF4_PHASE_DEG[k] + spins[k] * 360.0 * rev_per_s * t_s if spinning else 0.0
            out.append(mounts[k] @ transform(rot_z(psi)))
        return out

    return motion


def blade_angles_deg(target: Target, t_s: float) -> np.ndarray:
    """Blade angle [deg] of each rotor at ``t_s`` (elf4 with ``propeller_blur="blades"``)."""
    info = target.info
    rev = info["propeller_rpm"] / 60.0
    return np.array([p + s * 360.0 * rev * t_s for p, s in zip(info["phase_deg"], info["spin"])])


# --------------------------------------------------------------------------- fixed-wing

_FW_PROP = Blades(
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
    check_blur(propeller_blur)
    fus = trimesh.creation.capsule(height=0.88, radius=0.06, count=[24, 24])  # along z, 1.0 m overall
    fus.apply_transform(transform(rot_x(-90.0)))
    wing = box((1.6, 0.20, 0.025), (0, 0.08, 0.05))
    htail = box((0.45, 0.12, 0.012), (0, -0.44, 0.02))
    fin = box((0.012, 0.14, 0.16), (0, -0.45, 0.10))
    airframe = join([fus, wing, htail, fin])
    _, _, z_lo, z_hi = fill_fractions(_FW_PROP)
    nose = float(fus.vertices[:, 1].max())
    mount = transform(rot_x(-90.0), (0, nose + 0.02 - z_lo, 0))  # rotor +z -> body +y
    hub = tube((0, nose - 0.01, 0), (0, nose + 0.02 - z_lo + z_hi, 0), 0.015, sections=24)
    rp = rotor_parts("nose", _FW_PROP, +1, propeller_reflectance, propeller_blur)
    parts = [Part("airframe", airframe, body_reflectance), Part("prop_hub", hub, propeller_reflectance), *rp]
    rev = propeller_rpm / 60.0
    spinning = propeller_blur == "blades"

    def motion(t_s: float) -> list[np.ndarray]:
        psi = 360.0 * rev * t_s if spinning else 0.0
        return [np.eye(4), np.eye(4)] + [mount @ transform(rot_z(psi))] * len(rp)

    envelope = np.vstack([swept_envelope(_FW_PROP, mount), hub.vertices])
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
    torso = join([ellipsoid((0.045, 0.15, 0.045)), ellipsoid((0.035, 0.035, 0.035), (0, 0.17, 0.02), 16),
                   box((0.08, 0.10, 0.006), (0, -0.19, 0.0))])
    span, c_root, c_tip = 0.36, 0.14, 0.05
    xs = np.linspace(0.0, span, 12)
    secs = []
    for x in xs:
        c = c_root + (c_tip - c_root) * x / span
        t = 0.012 * (1 - 0.7 * x / span)
        secs.append([(x, 0.35 * c, 0.0), (x, 0.0, t / 2), (x, -0.65 * c, 0.0), (x, 0.0, -t / 2)])
    wing_r = closed_loft(np.array(secs))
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
    env = ellipsoid((diameter_m / 2, diameter_m / 2, height_m / 2), count=48)
    z_knot = -height_m / 2
    knot = trimesh.creation.cone(radius=0.012, height=0.025, sections=16)
    knot.apply_transform(transform(rot_x(180.0), (0, 0, z_knot + 0.005)))
    parts = [Part("envelope", join([env, knot]), body_reflectance)]
    body = [True]
    if string_m > 0:
        z0 = z_knot - 0.02
        parts.append(Part("string", box((0.002, 0.002, string_m), (0, 0, z0 - string_m / 2)), 0.6))
        body.append(False)
    return Target("balloon", tuple(parts), tuple(body), None, None, {"diameter_m": diameter_m, "string_m": string_m})
