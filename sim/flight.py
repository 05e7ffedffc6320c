"""Flights: the target's position and attitude at any time, and the frames' timing.

A scenario's optional ``[flight]`` table (:class:`FlightConfig`) picks a ``kind``:

- ``waypoints``: a natural cubic spline through ``waypoints_m``, flown at ``speed_m_s``
  or at ``segment_speeds_m_s`` (one per leg), parametrised by arc length so the speed
  along the path is the given one (it steps at a waypoint between legs: no along-track
  acceleration is modelled there); holds at the last waypoint.
- ``hover``: at ``position_m`` with yaw ``yaw_deg``; add ``wobble_deg`` (attitude) and
  ``wander_m`` (position) for a live hover.
- ``turn``: from ``position_m`` with the nose at ``yaw_deg``, repeated legs of
  ``straight_m`` followed by a turn of ``turn_angle_deg`` (None: circle for ever) of
  ``radius_m`` to the ``left``, ``right`` or ``alternate`` (left first), at ``speed_m_s``.
  The bank is that of a coordinated turn, ``atan(v^2 / (g r))``.
- ``drift``: straight, at ``speed_m_s``, from the point seen at pixel ``start_px`` to the
  one seen at ``end_px`` (both at ``range_m`` from the sensor, through the sensor's
  pointing at t = 0) and on, out of the field of view.
- ``approach`` / ``recede``: along the line of sight through pixel ``los_px`` from
  ``start_range_m`` to ``end_range_m`` (defaults 1500 -> 100 m and 100 -> 1500 m) at
  ``speed_m_s``; holds at the end.

Without a flight the target stays at ``target.position_m`` with ``target.orientation_deg``.
Times before 0 evaluate as t = 0.

Attitude (frames and angle conventions in :mod:`sim.pose`): the yaw follows the heading
of the horizontal velocity (nose along it) except in a hover or with ``attitude =
"upright"``, and keeps the last heading when the target stops. ``attitude`` picks the
tilt model, with ``a`` the acceleration, ``v`` the velocity, ``n`` / ``e`` the horizontal
nose / right unit vectors and ``g_eff = g + a_z``:

- ``multirotor`` (default): the thrust tilts to produce the horizontal acceleration and to
  balance a quadratic drag, ``tilt = (a_h + k v_h |v_h|) / g_eff`` with ``k =
  drag_per_m`` (default 0.025 /m: 5 m/s -> 3.6 deg, 10 m/s -> 14 deg, 20 m/s -> 45 deg;
  a Phantom 4 reaches 20 m/s at its 42 deg tilt limit); ``pitch = -atan(tilt . n)``
  (nose down to speed up), ``roll = atan(tilt . e)``. In a steady turn this is the
  coordinated bank ``atan(v^2 / (g r))``.
- ``fixed-wing``: pitch = flight-path angle ``atan2(v_z, |v_h|)`` (angle of attack
  neglected), roll = ``atan(a . e / g_eff)`` (coordinated turn).
- ``upright``: pitch = roll = 0, yaw fixed at ``yaw_deg`` or the target's (a balloon).

On top of that, ``wobble_deg`` = (yaw, pitch, roll) amplitudes and ``wander_m`` (per
axis) add smooth seeded motion: ``wobble = "sine"`` is ``A sin(2 pi f t + phase)`` with
``f = wobble_hz`` and a seeded phase per axis; ``"noise"`` (default) is a sum of 8
sinusoids of seeded frequencies in [0.5, 1.5] f and seeded phases, scaled to the same
RMS as the sinusoid (A / sqrt 2). Wander always uses the noise form at ``wander_hz``.
All random draws come from ``numpy.random.default_rng([seed, STREAM])``: the same seed
gives the same flight, evaluated at any times in any order.

Frames: frame time ``T = pulses_per_frame / repetition_hz``; frame ``i`` is posed at its
mid-time ``t_i = (i + 0.5) T`` (:func:`frame_times`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, Callable, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from .camera import Camera
from .pose import rotation_ypr, transform

if TYPE_CHECKING:  # scenario imports this module
    from .scenario import Scenario, SensorConfig

__all__ = ["FlightConfig", "Pose", "Trajectory", "trajectory", "frame_times", "G_M_S2", "STREAM"]

G_M_S2 = 9.80665  # standard gravity [m/s^2]
STREAM = 0x464C4954  # "FLIT": the flight's random stream, apart from the detector's per-frame streams
_N_NOISE = 8  # sinusoids in a noise channel
_MIN_SPEED = 0.3  # below this horizontal speed [m/s] the yaw keeps its last heading

Vec3 = Annotated[tuple[float, float, float], Field(description="x, y, z [m] (world: x east, y north, z up)")]
Px = Annotated[tuple[float, float], Field(description="(x, y) pixel, OpenCV convention (x column, y row)")]
Pos = Annotated[float, Field(gt=0)]
Kind = Literal["waypoints", "hover", "turn", "drift", "approach", "recede"]

# fields that belong to one kind or a few; any other kind must leave them unset (None)
_KIND_FIELDS = {
    "waypoints": {"waypoints_m", "speed_m_s", "segment_speeds_m_s", "yaw_deg"},
    "hover": {"position_m", "yaw_deg"},
    "turn": {"position_m", "yaw_deg", "speed_m_s", "radius_m", "direction", "turn_angle_deg", "straight_m"},
    "drift": {"start_px", "end_px", "range_m", "speed_m_s", "yaw_deg"},
    "approach": {"start_range_m", "end_range_m", "los_px", "speed_m_s", "yaw_deg"},
    "recede": {"start_range_m", "end_range_m", "los_px", "speed_m_s", "yaw_deg"},
}
_REQUIRED = {"waypoints": ("waypoints_m",), "hover": (), "turn": ("speed_m_s", "radius_m"),
             "drift": ("end_px", "speed_m_s"), "approach": ("speed_m_s",), "recede": ("speed_m_s",)}
_SPECIFIC = set().union(*_KIND_FIELDS.values())


class FlightConfig(BaseModel):
    """The ``[flight]`` table of a scenario (see the module docstring)."""

    model_config = ConfigDict(extra="forbid", validate_default=True, frozen=True, allow_inf_nan=False)

    kind: Kind = Field(description="trajectory kind: waypoints, hover, turn, drift, approach, recede")
    # --- kind-specific (None: unset; each kind accepts only its own, see _KIND_FIELDS)
    speed_m_s: float | None = Field(None, gt=0, le=200, description="speed along the path [m/s] (paper: < 5 near, 10 far)")
    segment_speeds_m_s: tuple[Pos, ...] | None = Field(None, description="waypoints: speed on each leg [m/s], one per leg, instead of speed_m_s")
    waypoints_m: tuple[Vec3, ...] | None = Field(None, description="waypoints: positions [m], at least 2, consecutive ones distinct")
    position_m: Vec3 | None = Field(None, description="hover: position; turn: start [m]; default target.position_m")
    yaw_deg: float | None = Field(None, ge=-360, le=360, description="hover: yaw; turn: initial yaw; waypoints/drift/approach/recede: hold this heading (a multirotor flying sideways) instead of following the velocity [deg] (0 nose north, 90 west); default target yaw")
    radius_m: float | None = Field(None, gt=0, description="turn: radius [m]")
    direction: Literal["left", "right", "alternate"] | None = Field(None, description="turn: direction of the turns (default left; alternate starts left)")
    turn_angle_deg: float | None = Field(None, gt=0, le=3600, description="turn: heading change of each turn [deg]; unset: circle for ever")
    straight_m: float | None = Field(None, ge=0, description="turn: straight leg before each turn [m] (default 0)")
    start_px: Px | None = Field(None, description="drift: start pixel (default the image centre)")
    end_px: Px | None = Field(None, description="drift: pixel the target drifts through, and on")
    range_m: float | None = Field(None, gt=0, description="drift: range of start and end points from the sensor [m] (default the target's)")
    start_range_m: float | None = Field(None, gt=0, description="approach/recede: range at t = 0 [m] (default 1500 / 100)")
    end_range_m: float | None = Field(None, gt=0, description="approach/recede: range where it stops [m] (default 100 / 1500)")
    los_px: Px | None = Field(None, description="approach/recede: pixel whose line of sight it flies along (default the image centre)")
    # --- every kind
    attitude: Literal["multirotor", "fixed-wing", "upright"] = Field("multirotor", description="tilt model (module docstring)")
    drag_per_m: float = Field(0.025, ge=0, le=1, description="multirotor quadratic drag / mass k [1/m]: tan(tilt) = k v^2 / g in level flight")
    wobble_deg: tuple[float, float, float] = Field((0.0, 0.0, 0.0), description="attitude wobble amplitudes (yaw, pitch, roll) [deg]")
    wobble_hz: float = Field(0.5, gt=0, le=100, description="wobble frequency (sine) or band centre (noise) [Hz]")
    wobble: Literal["noise", "sine"] = Field("noise", description="wobble form: seeded smooth noise or a sinusoid")
    wander_m: float = Field(0.0, ge=0, le=100, description="position wander amplitude per axis [m] (RMS = amplitude / sqrt 2)")
    wander_hz: float = Field(0.2, gt=0, le=100, description="wander band centre [Hz]")
    follow_lag_s: float | None = Field(None, ge=0, le=10, description="sensor pointing follows the flight path (wander excluded) with this delay [s], an operator-driven servo; waypoints, hover and turn only")
    look_at_schedule: tuple[tuple[float, float, float, float], ...] | None = Field(
        None, description="sensor pointing over time: rows (t_s, x, y, z) [s, m], linear in between, held outside; default sensor.look_at_m")

    @model_validator(mode="after")
    def _kind_fields(self):
        allowed = _KIND_FIELDS[self.kind]
        for name in sorted(_SPECIFIC - allowed):
            if getattr(self, name) is not None:
                raise ValueError(f"{name}: not used by flight kind {self.kind!r}")
        for name in _REQUIRED[self.kind]:
            if getattr(self, name) is None:
                raise ValueError(f"{name}: required for flight kind {self.kind!r}")
        if any(a < 0 for a in self.wobble_deg):
            raise ValueError(f"wobble_deg: amplitudes must be >= 0, got {self.wobble_deg}")
        if self.kind == "waypoints":
            wp = np.asarray(self.waypoints_m, float)
            if len(wp) < 2:
                raise ValueError(f"waypoints_m: needs at least 2 waypoints, got {len(wp)}")
            gaps = np.linalg.norm(np.diff(wp, axis=0), axis=1)
            if np.any(gaps < 1e-6):
                raise ValueError(f"waypoints_m: waypoint {int(np.argmin(gaps)) + 1} repeats the one before it")
            if (self.speed_m_s is None) == (self.segment_speeds_m_s is None):
                raise ValueError("speed_m_s: give exactly one of speed_m_s or segment_speeds_m_s")
            if self.segment_speeds_m_s is not None and len(self.segment_speeds_m_s) != len(wp) - 1:
                raise ValueError(f"segment_speeds_m_s: needs one speed per leg ({len(wp) - 1}), got {len(self.segment_speeds_m_s)}")
        if self.kind in ("approach", "recede"):
            a, b = self.ranges_m
            if self.kind == "approach" and not b < a:
                raise ValueError(f"end_range_m: an approach must end nearer than it starts ({a:g} m), got {b:g}")
            if self.kind == "recede" and not b > a:
                raise ValueError(f"end_range_m: a recede must end farther than it starts ({a:g} m), got {b:g}")
        if self.follow_lag_s is not None:
            if self.kind in ("drift", "approach", "recede"):
                raise ValueError(f"follow_lag_s: not used by flight kind {self.kind!r} (its path is defined through the initial pointing)")
            if self.look_at_schedule is not None:
                raise ValueError("follow_lag_s: give either follow_lag_s or look_at_schedule, not both")
        if self.look_at_schedule is not None:
            ts = [row[0] for row in self.look_at_schedule]
            if len(ts) == 0 or any(t1 <= t0 for t0, t1 in zip(ts, ts[1:])):
                raise ValueError("look_at_schedule: needs at least one row and strictly increasing times")
        return self

    @property
    def ranges_m(self) -> tuple[float, float]:
        """(start, end) range of an approach/recede with defaults applied [m]."""
        d = (1500.0, 100.0) if self.kind == "approach" else (100.0, 1500.0)
        return (self.start_range_m if self.start_range_m is not None else d[0],
                self.end_range_m if self.end_range_m is not None else d[1])


# --------------------------------------------------------------------------- poses

@dataclass(frozen=True)
class Pose:
    """The target at one time.

    Attributes
    ----------
    t_s : float
    position_m, velocity_m_s, acceleration_m_s2 : (3,) float64
        Reference centre in the world and its derivatives.
    yaw_deg, pitch_deg, roll_deg : float
        Attitude (:func:`sim.pose.rotation_ypr`).
    look_at_m : (3,) float64
        Where the sensor points at ``t_s``.
    range_m : float
        Distance from the sensor to the reference centre [m].
    """

    t_s: float
    position_m: np.ndarray
    velocity_m_s: np.ndarray
    acceleration_m_s2: np.ndarray
    yaw_deg: float
    pitch_deg: float
    roll_deg: float
    look_at_m: np.ndarray
    range_m: float

    @property
    def rotation(self) -> np.ndarray:
        """Body-to-world rotation (3, 3)."""
        return rotation_ypr(self.yaw_deg, self.pitch_deg, self.roll_deg)

    @property
    def matrix(self) -> np.ndarray:
        """Target-to-world transform (4, 4)."""
        return transform(self.rotation, self.position_m)


class _Noise:
    """Smooth seeded channel: A / sqrt(K) * sum_k sin(2 pi f_k t + phi_k) (or one sinusoid)."""

    def __init__(self, rng: np.random.Generator, amplitude: float, hz: float, sine: bool):
        f = rng.uniform(0.5, 1.5, _N_NOISE) * hz
        ph = rng.uniform(0.0, 2 * np.pi, _N_NOISE)
        if sine:
            self.w, self.ph, self.b = np.array([2 * np.pi * hz]), ph[:1], np.array([amplitude])
        else:
            self.w, self.ph, self.b = 2 * np.pi * f, ph, np.full(_N_NOISE, amplitude / math.sqrt(_N_NOISE))

    def __call__(self, t: np.ndarray, order: int = 0) -> np.ndarray:
        x = np.outer(t, self.w) + self.ph
        if order == 0:
            return np.sin(x) @ self.b
        if order == 1:
            return np.cos(x) @ (self.b * self.w)
        return -np.sin(x) @ (self.b * self.w ** 2)


# --------------------------------------------------------------------------- paths
# A path returns (p, v, a) as (N, 3) arrays for times t (N,) >= 0.

class _Static:
    fixed_yaw = None

    def __init__(self, p):
        self.p0 = np.asarray(p, float)
        self.end_yaw = 0.0

    def __call__(self, t):
        z = np.zeros((len(t), 3))
        return np.broadcast_to(self.p0, (len(t), 3)).copy(), z, z.copy()


class _Line:
    """p0 + u s(t), s = v t, held at ``length`` (None: never)."""

    fixed_yaw = None

    def __init__(self, p0, u, speed, length=None):
        self.p0, self.u, self.v, self.L = np.asarray(p0, float), np.asarray(u, float), float(speed), length
        self.end_yaw = _yaw_of(self.u)

    def __call__(self, t):
        s = self.v * t
        moving = np.ones_like(t) if self.L is None else (s < self.L).astype(float)
        if self.L is not None:
            s = np.minimum(s, self.L)
        p = self.p0 + s[:, None] * self.u
        return p, (self.v * moving)[:, None] * self.u, np.zeros_like(p)


class _Spline:
    """Natural cubic spline through waypoints, flown by arc length."""

    fixed_yaw = None

    def __init__(self, waypoints, speeds):
        from scipy.interpolate import CubicSpline

        W = np.asarray(waypoints, float)
        u = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(W, axis=0), axis=1))])
        self.cs = CubicSpline(u, W, bc_type="natural")
        n = 512
        uu = np.concatenate([np.linspace(u[i], u[i + 1], n, endpoint=False) for i in range(len(u) - 1)] + [u[-1:]])
        sp = np.linalg.norm(self.cs(uu, 1), axis=1)
        # arc length s(u), trapezoid on 512 sub-intervals per leg
        ss = np.concatenate([[0.0], np.cumsum(0.5 * (sp[1:] + sp[:-1]) * np.diff(uu))])
        self.uu, self.ss = uu, ss
        S = np.interp(u, uu, ss)  # arc length at the waypoints
        self.S = S
        v = np.asarray(speeds, float)
        self.seg_v = v
        self.T = np.concatenate([[0.0], np.cumsum(np.diff(S) / v)])  # times at the waypoints
        self.end_yaw = _yaw_of(self.cs(u[-1], 1))

    def __call__(self, t):
        s = np.interp(t, self.T, self.S)
        k = np.clip(np.searchsorted(self.T, t, side="right") - 1, 0, len(self.seg_v) - 1)
        sdot = np.where(t < self.T[-1], self.seg_v[k], 0.0)
        uq = np.interp(s, self.ss, self.uu)
        d1, d2 = self.cs(uq, 1), self.cs(uq, 2)
        m = np.linalg.norm(d1, axis=1, keepdims=True)
        T = d1 / m
        curv = (d2 - np.sum(d2 * T, axis=1, keepdims=True) * T) / m ** 2  # d2P/ds2
        return self.cs(uq), T * sdot[:, None], curv * (sdot ** 2)[:, None]


class _Turn:
    """Repeated [straight L, arc of angle theta] cycles at constant speed (module docstring)."""

    fixed_yaw = None

    def __init__(self, p0, yaw_deg, speed, radius, direction, theta_deg, straight):
        self.p0, self.v, self.r, self.L = np.asarray(p0, float), float(speed), float(radius), float(straight)
        self.psi0 = math.radians(yaw_deg)
        self.theta = None if theta_deg is None else math.radians(theta_deg)
        self.dirs = {"left": (1,), "right": (-1,), "alternate": (1, -1)}[direction]
        self.C = None if self.theta is None else self.L + self.r * self.theta
        self._starts = [(np.zeros(2), 0.0)]  # cycle start (xy offset, heading offset), grown on demand
        self.end_yaw = yaw_deg

    def _local(self, sig, d):
        """Point, unit tangent, curvature vector at arc length sig of a cycle that starts at
        the origin heading north (+y), turning d (+1 left)."""
        n = len(sig)
        p, T, K = np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2))
        st = sig < self.L
        p[st, 1] = sig[st]
        T[st, 1] = 1.0
        a = ~st
        psi = d * (sig[a] - self.L) / self.r
        left = np.stack([-np.cos(psi), -np.sin(psi)], axis=1)
        c = np.array([-d * self.r, self.L])
        p[a] = c - d * self.r * left
        T[a] = np.stack([-np.sin(psi), np.cos(psi)], axis=1)
        K[a] = left * d / self.r
        return p, T, K

    def _start(self, m):
        while len(self._starts) <= m:
            i = len(self._starts) - 1
            off, h = self._starts[-1]
            d = self.dirs[i % len(self.dirs)]
            pe, _, _ = self._local(np.array([self.C]), d)
            self._starts.append((off + _rot2(self.psi0 + h) @ pe[0], h + d * self.theta))
        return self._starts[m]

    def __call__(self, t):
        s = self.v * t
        if self.C is None:
            m, sig = np.zeros(len(t), int), s
        else:
            m = np.floor(s / self.C).astype(int)
            sig = s - m * self.C
        p = np.zeros((len(t), 3))
        v, a = np.zeros_like(p), np.zeros_like(p)
        p[:, 2] = self.p0[2]
        for mi in np.unique(m):
            sel = m == mi
            off, h = self._start(int(mi))
            d = self.dirs[int(mi) % len(self.dirs)]
            pl, Tl, Kl = self._local(sig[sel], d)
            R = _rot2(self.psi0 + h)
            p[sel, :2] = self.p0[:2] + off + pl @ R.T
            v[sel, :2] = self.v * (Tl @ R.T)
            a[sel, :2] = self.v ** 2 * (Kl @ R.T)
        return p, v, a


class _Hover(_Static):
    def __init__(self, p, yaw_deg):
        super().__init__(p)
        self.fixed_yaw = float(yaw_deg)
        self.end_yaw = float(yaw_deg)


def _rot2(psi: float) -> np.ndarray:
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s], [s, c]])


def _yaw_of(vec) -> float:
    """Yaw [deg] that points the nose along the horizontal part of ``vec``."""
    return math.degrees(math.atan2(-vec[0], vec[1]))


# --------------------------------------------------------------------------- trajectory

class Trajectory:
    """Evaluates a flight: :meth:`pose` / :meth:`sample` at any times.

    Parameters
    ----------
    flight : FlightConfig or None
        None: static at ``position_m`` with ``orientation_deg``.
    sensor : sim.scenario.SensorConfig
        Sensor position and pointing (drift and approach/recede geometry, ranges).
    position_m, orientation_deg : (3,)
        The target's configured position and (yaw, pitch, roll): defaults of the flight.
    seed : int
        Seed of the random elements (wobble, wander).
    look_at_fn : callable ``t_s -> (3,)``, optional
        Sensor pointing over time; overrides ``flight.look_at_schedule``.
    """

    def __init__(self, flight: FlightConfig | None, *, sensor: SensorConfig, position_m=(0.0, 51.0, 50.0),
                 orientation_deg=(0.0, 0.0, 0.0), seed: int = 0,
                 look_at_fn: Callable[[float], np.ndarray] | None = None):
        self.flight, self.sensor, self.seed = flight, sensor, int(seed)
        self.orientation_deg = tuple(float(x) for x in orientation_deg)
        self._look_at_fn = look_at_fn
        self._sensor_pos = np.asarray(sensor.position_m, float)
        f = flight
        rng = np.random.default_rng([self.seed, STREAM])
        sine = f is not None and f.wobble == "sine"
        amps = f.wobble_deg if f is not None else (0.0, 0.0, 0.0)
        hz = f.wobble_hz if f is not None else 1.0
        self._wobble = [_Noise(rng, a, hz, sine) for a in amps]  # yaw, pitch, roll
        wm, whz = (f.wander_m, f.wander_hz) if f is not None else (0.0, 1.0)
        self._wander = [_Noise(rng, wm, whz, False) for _ in range(3)]
        self._wander_on = wm > 0
        self._path = self._make_path(np.asarray(position_m, float))

    def _make_path(self, p_cfg: np.ndarray):
        f, sensor = self.flight, self.sensor
        if f is None:
            return _Static(p_cfg)
        yaw0 = f.yaw_deg if f.yaw_deg is not None else self.orientation_deg[0]
        look0 = self.look_at(0.0) if f.follow_lag_s is None else None  # follow: not used by these kinds
        camera = Camera.from_sensor(sensor, look0)
        centre = (camera.centre_px, camera.centre_px)
        if f.kind == "hover":
            return _Hover(f.position_m if f.position_m is not None else p_cfg, yaw0)
        if f.kind == "waypoints":
            n = len(f.waypoints_m) - 1
            speeds = f.segment_speeds_m_s if f.segment_speeds_m_s is not None else (f.speed_m_s,) * n
            return _Spline(f.waypoints_m, speeds)
        if f.kind == "turn":
            p0 = f.position_m if f.position_m is not None else p_cfg
            return _Turn(p0, yaw0, f.speed_m_s, f.radius_m, f.direction or "left", f.turn_angle_deg, f.straight_m or 0.0)
        if f.kind == "drift":
            rng_m = f.range_m if f.range_m is not None else float(np.linalg.norm(p_cfg - self._sensor_pos))
            p0 = camera.point_at(f.start_px if f.start_px is not None else centre, rng_m)
            p1 = camera.point_at(f.end_px, rng_m)
            d = p1 - p0
            if np.linalg.norm(d) < 1e-9:
                raise ValueError("flight.end_px: must differ from start_px")
            return _Line(p0, d / np.linalg.norm(d), f.speed_m_s)
        # approach / recede
        r0, r1 = f.ranges_m
        u = camera.point_at(f.los_px if f.los_px is not None else centre, 1.0) - self._sensor_pos
        u /= np.linalg.norm(u)
        sgn = 1.0 if r1 > r0 else -1.0
        return _Line(self._sensor_pos + r0 * u, sgn * u, f.speed_m_s, abs(r1 - r0))

    def look_at(self, t_s: float) -> np.ndarray:
        """Sensor look-at point at ``t_s`` [m]."""
        if self._look_at_fn is not None:
            return np.asarray(self._look_at_fn(float(t_s)), float)
        if self.flight is not None and self.flight.follow_lag_s is not None:
            return self._path(np.array([max(float(t_s) - self.flight.follow_lag_s, 0.0)]))[0][0].copy()
        sch = None if self.flight is None else self.flight.look_at_schedule
        if sch is None:
            return np.asarray(self.sensor.look_at_m, float)
        a = np.asarray(sch, float)
        return np.array([np.interp(t_s, a[:, 0], a[:, k]) for k in (1, 2, 3)])

    def sample(self, times) -> dict[str, np.ndarray]:
        """Vectorised evaluation at ``times`` (N,) [s].

        Returns a dict of ``position_m``, ``velocity_m_s``, ``acceleration_m_s2`` (N, 3) and
        ``yaw_deg``, ``pitch_deg``, ``roll_deg`` (N,).
        """
        t = np.maximum(np.atleast_1d(np.asarray(times, float)), 0.0)
        p, v, a = self._path(t)
        if self._wander_on:
            for k, w in enumerate(self._wander):
                p[:, k] += w(t)
                v[:, k] += w(t, 1)
                a[:, k] += w(t, 2)
        yaw, pitch, roll = self._attitude(t, v, a)
        return {"position_m": p, "velocity_m_s": v, "acceleration_m_s2": a,
                "yaw_deg": yaw, "pitch_deg": pitch, "roll_deg": roll}

    def _attitude(self, t, v, a):
        f = self.flight
        if f is None:
            y, p, r = self.orientation_deg
            return np.full(len(t), y), np.full(len(t), p), np.full(len(t), r)
        path = self._path
        vh = np.hypot(v[:, 0], v[:, 1])
        held = f.yaw_deg is not None and f.kind in ("waypoints", "drift", "approach", "recede")
        if path.fixed_yaw is not None or f.attitude == "upright" or held:
            base = path.fixed_yaw if path.fixed_yaw is not None else (f.yaw_deg if f.yaw_deg is not None else self.orientation_deg[0])
            yaw = np.full(len(t), float(base))
        else:
            yaw = np.where(vh >= _MIN_SPEED, np.degrees(np.arctan2(-v[:, 0], v[:, 1])), path.end_yaw)
        psi = np.radians(yaw)
        n = np.stack([-np.sin(psi), np.cos(psi)], axis=1)
        e = np.stack([np.cos(psi), np.sin(psi)], axis=1)
        g_eff = G_M_S2 + a[:, 2]
        if f.attitude == "multirotor":
            tilt = (a[:, :2] + f.drag_per_m * v[:, :2] * vh[:, None]) / g_eff[:, None]
            pitch = -np.degrees(np.arctan(np.sum(tilt * n, axis=1)))
            roll = np.degrees(np.arctan(np.sum(tilt * e, axis=1)))
        elif f.attitude == "fixed-wing":
            pitch = np.degrees(np.arctan2(v[:, 2], vh))
            roll = np.degrees(np.arctan(np.sum(a[:, :2] * e, axis=1) / g_eff))
        else:
            pitch, roll = np.zeros(len(t)), np.zeros(len(t))
        wy, wp, wr = (w(t) for w in self._wobble)
        return yaw + wy, pitch + wp, roll + wr

    def pose(self, t_s: float) -> Pose:
        """The :class:`Pose` at ``t_s`` [s]."""
        return self.poses([t_s])[0]

    def poses(self, times) -> list[Pose]:
        """Poses at ``times`` (N,) [s]. Each is evaluated on its own, so a frame's pose is
        bit-identical however the frames are batched or split between workers
        (:meth:`sample` agrees to rounding)."""
        out = []
        for t in np.atleast_1d(np.asarray(times, float)):
            s = self.sample(np.array([t]))
            p = s["position_m"][0]
            out.append(Pose(float(t), p, s["velocity_m_s"][0], s["acceleration_m_s2"][0], float(s["yaw_deg"][0]),
                            float(s["pitch_deg"][0]), float(s["roll_deg"][0]), self.look_at(float(t)),
                            float(np.linalg.norm(p - self._sensor_pos))))
        return out


def trajectory(scn: Scenario, *, seed: int | None = None,
               look_at_fn: Callable[[float], np.ndarray] | None = None) -> Trajectory:
    """The :class:`Trajectory` of a scenario (``scn.flight``, or static at the target's
    position), seeded with ``seed`` (default ``scn.run.seed``)."""
    return Trajectory(getattr(scn, "flight", None), sensor=scn.sensor, position_m=scn.target.position_m,
                      orientation_deg=scn.target.orientation_deg,
                      seed=scn.run.seed if seed is None else seed, look_at_fn=look_at_fn)


def frame_times(scn: Scenario, frames: int | None = None, *, start: int = 0) -> np.ndarray:
    """Mid-times ``(i + 0.5) T`` [s] of frames ``start .. start + frames - 1``
    (default all of ``scn.run.frames``)."""
    n = scn.run.frames if frames is None else int(frames)
    return (np.arange(start, start + n) + 0.5) * scn.frame_time_s
