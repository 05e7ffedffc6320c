"""A two-axis (azimuth, elevation) gimbal servo that points the sensor at a tracked target.

Pure NumPy, deterministic; angles in degrees, times in seconds.

Angles
------
Azimuth ``az`` from north (+y) towards east (+x), elevation ``el`` above the horizontal
(world frame of :mod:`sim.scenario`): the direction is
``d = (sin az cos el, cos az cos el, sin el)`` (:func:`direction`, :func:`az_el`). The
sensor keeps ``sensor.up`` (no roll about the boresight), as an az/el mount does.

Plant (:class:`Gimbal`), per axis, independent motors
-----------------------------------------------------
State: angle ``theta`` [deg], rate ``omega`` [deg/s]. Every sub-step ``h`` (``substep_s``,
shortened to land exactly on a command's application time) the controller gives a rate
command ``omega_c`` from the state at the start of the step; the motor moves the rate
towards it at no more than ``a_max`` and the rate stays within ``omega_max``::

    a     = clip((omega_c - omega) / h, -a_max, a_max)
    omega' = clip(omega + a h, -omega_max, omega_max)
    theta' = theta + (omega + omega') h / 2          # exact for constant a over the step

Controller (position loop with rate feed-forward and a time-optimal braking curve)
-----------------------------------------------------------------------------------
The active :class:`Command` holds a reference angle ``theta_r`` valid at ``t_ref_s`` and
a reference rate ``omega_r`` (the target's angular rate); at time ``t``::

    theta_ref(t) = theta_r + omega_r (t - t_ref)        # extrapolated: latency compensated
    e            = theta_ref(t) - theta                  # azimuth wrapped to (-180, 180]
    omega_c      = omega_r + sign(e) min(kp |e|, sqrt(2 a_max |e|))

(the braking term, sampled, lands on the curve at the end of each step:
:meth:`Gimbal.rate_command`).

The square-root term is the braking curve of a time-optimal (bang-bang) move: far from
the reference the gimbal accelerates at ``a_max`` up to ``omega_max`` and decelerates
at ``a_max`` to arrive without overshoot; within ``|e| < 2 a_max / kp^2`` it is the
proportional loop ``omega = kp e`` (first order, time constant ``1 / kp``). The elevation
reference is clipped to +-``el_limit_deg`` (85: the az/el mount's zenith singularity), and
while it is clipped its rate feed-forward is zero (the reference is the limit, at rest);
the integrated elevation is clamped to the limit as well (a mechanical stop: the rate
outwards drops to 0), so the gimbal never passes it.

Latency
-------
:meth:`Gimbal.command` issued at ``issued_s`` becomes active at ``issued_s + latency_s``
exactly (the step is split there); until then the previous command acts.

Tracking filter (:class:`AngleFilter`) and the loop policy (:class:`Servo`)
---------------------------------------------------------------------------
The tracker's pixel estimate of frame k, turned into the target's absolute (az, el) at
the frame's mid-time ``t_k`` (gimbal angle + camera offset, :func:`pixel_az_el`), feeds an
alpha-beta filter per axis (frame period T between updates)::

    x_pred = x + v T;   r = z - x_pred;   x = x_pred + alpha r;   v = v + (beta / T) r

whose (x, v) at ``t_k`` become the command (``theta_r``, ``omega_r``, ``t_ref = t_k``),
issued at the end of the frame ``t_k + T / 2`` and applied ``latency_s`` later. When the
tracker reports no target the filter *coasts* (prediction only, the command follows the
predicted motion) for up to ``coast_s``; after that the servo *holds*: it brakes to rest
(``omega_r`` = 0, ``theta_r`` = where the gimbal stops braking at ``a_max`` once the
command applies, ``theta + omega (T/2 + latency) + omega |omega| / (2 a_max)``) and the
filter is reset, so a later detection starts it afresh. With ``feedforward = False`` the command is
the last measured angle alone (``theta_r = z``, ``omega_r`` = 0, no extrapolation): a plain
position loop on the last measurement; while coasting it holds the last measured ``z``
(the filter still runs, only to decide coast / hold).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .camera import Camera

__all__ = ["Command", "Gimbal", "Trace", "AngleFilter", "Servo", "direction", "az_el", "look_at_from_az_el",
           "pixel_az_el", "wrap_deg"]

EL_LIMIT_DEG = 85.0


def wrap_deg(a):
    """Angle(s) wrapped to (-180, 180] [deg]."""
    a = np.asarray(a, float)
    return 180.0 - np.mod(180.0 - a, 360.0)


def direction(az_deg: float, el_deg: float) -> np.ndarray:
    """Unit vector (3,) of azimuth ``az_deg`` (from north towards east) and elevation ``el_deg``."""
    az, el = math.radians(az_deg), math.radians(el_deg)
    return np.array([math.sin(az) * math.cos(el), math.cos(az) * math.cos(el), math.sin(el)])


def az_el(vec) -> np.ndarray:
    """(az, el) [deg], (2,), of a direction ``vec`` (3,) (need not be unit)."""
    v = np.asarray(vec, float)
    return np.array([math.degrees(math.atan2(v[0], v[1])), math.degrees(math.atan2(v[2], math.hypot(v[0], v[1])))])


def look_at_from_az_el(sensor, az_el_deg) -> np.ndarray:
    """World look-at point (3,) [m] for a sensor pointed at ``az_el_deg`` (2,): at the
    distance of ``sensor.look_at_m`` from ``sensor.position_m`` along that direction."""
    p = np.asarray(sensor.position_m, float)
    dist = float(np.linalg.norm(np.asarray(sensor.look_at_m, float) - p))
    return p + dist * direction(float(az_el_deg[0]), float(az_el_deg[1]))


def pixel_az_el(sensor, px, look_at_m) -> np.ndarray:
    """(az, el) [deg], (2,), of the line of sight through pixel ``px = (x, y)`` of the
    sensor pointed at ``look_at_m``, with the simulator's camera model
    (:meth:`sim.camera.Camera.point_at`)."""
    q = Camera.from_sensor(sensor, look_at_m).point_at((float(px[0]), float(px[1])), 1.0)
    return az_el(q - np.asarray(sensor.position_m, float))


@dataclass(frozen=True)
class Command:
    """A pointing reference: angles ``angle_deg`` (2,) valid at ``t_ref_s``, moving at
    ``rate_deg_s`` (2,) (the controller extrapolates)."""

    angle_deg: np.ndarray
    rate_deg_s: np.ndarray
    t_ref_s: float


@dataclass
class Trace:
    """Recorded sub-steps of :meth:`Gimbal.advance`: ``t_s`` (n,) end time of each step,
    ``angle_deg``, ``rate_deg_s``, ``accel_deg_s2`` (n, 2) after it (accel: over it)."""

    t_s: list
    angle_deg: list
    rate_deg_s: list
    accel_deg_s2: list

    def arrays(self) -> dict[str, np.ndarray]:
        return {"t_s": np.asarray(self.t_s, float), "angle_deg": np.asarray(self.angle_deg, float).reshape(-1, 2),
                "rate_deg_s": np.asarray(self.rate_deg_s, float).reshape(-1, 2),
                "accel_deg_s2": np.asarray(self.accel_deg_s2, float).reshape(-1, 2)}


class Gimbal:
    """Two-axis rate- and acceleration-limited gimbal with a latency on its commands
    (module docstring).

    Parameters
    ----------
    angle_deg : (2,) initial (az, el) [deg]; rates start at 0.
    max_rate_deg_s, max_accel_deg_s2 : per-axis limits [deg/s], [deg/s^2], > 0.
    latency_s : delay from :meth:`command` to its application [s], >= 0.
    kp_per_s : proportional gain of the position loop [1/s], > 0.
    substep_s : integration step [s], > 0.
    t0_s : time of the initial state [s].
    el_limit_deg : the elevation reference is clipped to +- this [deg] (no feed-forward
        while clipped) and the elevation clamped to it.

    Attributes
    ----------
    t_s : float; angle_deg, rate_deg_s, accel_deg_s2 : (2,) float64 (current state; accel
    of the last sub-step).
    """

    def __init__(self, angle_deg, *, max_rate_deg_s: float, max_accel_deg_s2: float, latency_s: float = 0.0,
                 kp_per_s: float = 20.0, substep_s: float = 1e-3, t0_s: float = 0.0,
                 el_limit_deg: float = EL_LIMIT_DEG):
        for name, v, strict in (("max_rate_deg_s", max_rate_deg_s, True), ("max_accel_deg_s2", max_accel_deg_s2, True),
                                ("kp_per_s", kp_per_s, True), ("substep_s", substep_s, True),
                                ("latency_s", latency_s, False)):
            if not (math.isfinite(v) and (v > 0 if strict else v >= 0)):
                raise ValueError(f"{name}: must be {'>' if strict else '>='} 0, got {v!r}")
        a = np.asarray(angle_deg, float)
        if a.shape != (2,) or not np.isfinite(a).all():
            raise ValueError(f"angle_deg: must be 2 finite angles (az, el), got {angle_deg!r}")
        self.max_rate_deg_s, self.max_accel_deg_s2 = float(max_rate_deg_s), float(max_accel_deg_s2)
        self.latency_s, self.kp_per_s, self.substep_s = float(latency_s), float(kp_per_s), float(substep_s)
        self.el_limit_deg = float(el_limit_deg)
        self.t_s = float(t0_s)
        self.angle_deg = a.copy()
        self.rate_deg_s = np.zeros(2)
        self.accel_deg_s2 = np.zeros(2)
        self._active = Command(a.copy(), np.zeros(2), self.t_s)  # hold the initial pointing
        self._pending: list[tuple[float, Command]] = []

    def command(self, angle_deg, rate_deg_s=(0.0, 0.0), *, t_ref_s: float, issued_s: float) -> float:
        """Queue a reference; it becomes active at ``issued_s + latency_s`` (returned) [s].

        Raises
        ------
        ValueError
            A non-finite reference, or one issued before an earlier one.
        """
        a, r = np.asarray(angle_deg, float), np.asarray(rate_deg_s, float)
        if a.shape != (2,) or r.shape != (2,) or not (np.isfinite(a).all() and np.isfinite(r).all()):
            raise ValueError(f"command: angle and rate must be 2 finite values each, got {angle_deg!r}, {rate_deg_s!r}")
        t_apply = float(issued_s) + self.latency_s
        if self._pending and t_apply < self._pending[-1][0]:
            raise ValueError(f"issued_s: commands must be issued in time order, got {issued_s} after a later one")
        self._pending.append((t_apply, Command(a.copy(), r.copy(), float(t_ref_s))))
        return t_apply

    def rate_command(self, t_s: float, h_s: float) -> np.ndarray:
        """The controller's rate command (2,) [deg/s] for the step ``t_s .. t_s + h_s``
        from the current state.

        The braking term is the closing rate ``u'`` that lands on the braking curve at the
        end of the step, ``u'^2 = 2 a (|e| - (u + u') h / 2)`` with ``u`` the closing rate
        now (so the one-step lag of a sampled controller does not overshoot); it tends to
        ``sqrt(2 a |e|)`` as ``h -> 0``."""
        c = self._active
        ref = c.angle_deg + c.rate_deg_s * (t_s - c.t_ref_s)
        rate = c.rate_deg_s.copy()
        lim = self.el_limit_deg
        if abs(ref[1]) > lim:  # clipped reference: a fixed angle, no feed-forward past the limit
            ref[1] = math.copysign(lim, ref[1])
            rate[1] = 0.0
        e = ref - self.angle_deg
        e[0] = float(wrap_deg(e[0]))
        a, h = self.max_accel_deg_s2, float(h_s)
        u = np.sign(e) * (self.rate_deg_s - rate)  # closing rate
        disc = (a * h) ** 2 + 8.0 * a * np.maximum(np.abs(e) - u * h / 2, 0.0)
        brake = np.maximum((np.sqrt(disc) - a * h) / 2, 0.0)
        mag = np.minimum(self.kp_per_s * np.abs(e), brake)
        return np.clip(rate + np.sign(e) * mag, -self.max_rate_deg_s, self.max_rate_deg_s)

    def _step(self, h: float) -> None:
        w_c = self.rate_command(self.t_s, h)
        a = np.clip((w_c - self.rate_deg_s) / h, -self.max_accel_deg_s2, self.max_accel_deg_s2)
        w1 = np.clip(self.rate_deg_s + a * h, -self.max_rate_deg_s, self.max_rate_deg_s)
        th1 = self.angle_deg + 0.5 * (self.rate_deg_s + w1) * h
        lim = self.el_limit_deg
        if abs(th1[1]) > lim:  # the elevation stop: held at the limit, no rate outwards
            th1[1] = math.copysign(lim, th1[1])
            if w1[1] * th1[1] > 0:
                w1[1] = 0.0
        self.accel_deg_s2 = (w1 - self.rate_deg_s) / h
        self.angle_deg = th1
        self.rate_deg_s = w1

    def _activate_due(self, eps: float) -> None:
        while self._pending and self._pending[0][0] <= self.t_s + eps:
            self._active = self._pending.pop(0)[1]

    def advance(self, t_end_s: float, *, trace: Trace | None = None) -> None:
        """Integrate the state up to ``t_end_s`` [s] (no-op when not later than ``t_s``),
        applying queued commands at their times; append the sub-steps to ``trace``."""
        eps = 1e-9 * self.substep_s
        t_end = float(t_end_s)
        self._activate_due(eps)
        while t_end - self.t_s > eps:
            t_next = min(self.t_s + self.substep_s, t_end)
            if self._pending and self.t_s + eps < self._pending[0][0] < t_next - eps:
                t_next = self._pending[0][0]
            self._step(t_next - self.t_s)
            self.t_s = t_next
            self._activate_due(eps)
            if trace is not None:
                trace.t_s.append(self.t_s)
                trace.angle_deg.append(self.angle_deg.copy())
                trace.rate_deg_s.append(self.rate_deg_s.copy())
                trace.accel_deg_s2.append(self.accel_deg_s2.copy())


class AngleFilter:
    """Alpha-beta filter on (az, el) measurements one frame period apart (module docstring).

    Parameters
    ----------
    alpha, beta : gains (0 < alpha <= 1, 0 <= beta < 4 - 2 alpha: stable).
    period_s : T between updates [s].

    Attributes
    ----------
    x_deg, v_deg_s : (2,) estimate and rate, or None before the first measurement.
    t_s : time of the estimate [s].
    """

    def __init__(self, *, alpha: float, beta: float, period_s: float):
        if not 0 < alpha <= 1 or not 0 <= beta < 4 - 2 * alpha:
            raise ValueError(f"alpha, beta: need 0 < alpha <= 1 and 0 <= beta < 4 - 2 alpha, got {alpha}, {beta}")
        self.alpha, self.beta, self.period_s = float(alpha), float(beta), float(period_s)
        self.reset()

    def reset(self) -> None:
        self.x_deg = self.v_deg_s = None
        self.t_s = None

    def predict(self, t_s: float) -> None:
        """Move the estimate to ``t_s`` (constant rate)."""
        if self.x_deg is not None:
            self.x_deg = self.x_deg + self.v_deg_s * (t_s - self.t_s)
            self.t_s = float(t_s)

    def update(self, t_s: float, z_deg) -> None:
        """Fold in a measurement ``z_deg`` (2,) at ``t_s`` (azimuth residual wrapped)."""
        z = np.asarray(z_deg, float)
        if self.x_deg is None:
            self.x_deg, self.v_deg_s, self.t_s = z.copy(), np.zeros(2), float(t_s)
            return
        self.predict(t_s)
        r = z - self.x_deg
        r[0] = float(wrap_deg(r[0]))
        self.x_deg = self.x_deg + self.alpha * r
        self.v_deg_s = self.v_deg_s + (self.beta / self.period_s) * r


class Servo:
    """The pointing loop: a :class:`Gimbal` steered by an :class:`AngleFilter` on the
    tracker's measurements, with the coast / hold policy of the module docstring.

    Parameters
    ----------
    cfg : sim.scenario.ServoConfig
    angle_deg : (2,) initial (az, el) [deg].
    frame_time_s : T [s]; t0_s : time of the initial state (frame 0's mid-time) [s].
    """

    def __init__(self, cfg, angle_deg, *, frame_time_s: float, t0_s: float):
        self.cfg = cfg
        self.frame_time_s = float(frame_time_s)
        self.gimbal = Gimbal(angle_deg, max_rate_deg_s=cfg.max_rate_deg_s, max_accel_deg_s2=cfg.max_accel_deg_s2,
                             latency_s=cfg.latency_s, kp_per_s=cfg.kp_per_s, substep_s=cfg.substep_s, t0_s=t0_s)
        self.filter = AngleFilter(alpha=cfg.alpha, beta=cfg.beta, period_s=self.frame_time_s)
        self.last_seen_s: float | None = None
        self.last_z_deg: np.ndarray | None = None  # the last measurement (feedforward = False)
        self.mode = "hold"  # "track", "coast" or "hold": what the last command did

    def measure(self, t_frame_s: float, z_deg) -> str:
        """Take frame k's measurement (target (az, el) at its mid-time ``t_frame_s``, or
        None when the tracker reports no target), issue the command at the frame's end;
        returns the mode (``track``, ``coast``, ``hold``)."""
        cfg, f = self.cfg, self.filter
        issued = float(t_frame_s) + self.frame_time_s / 2
        if z_deg is not None:
            f.update(t_frame_s, z_deg)
            self.last_z_deg = np.array(z_deg, float)
            self.last_seen_s = float(t_frame_s)
            self.mode = "track"
        elif f.x_deg is not None and t_frame_s - self.last_seen_s <= cfg.coast_s + 1e-12:
            f.predict(t_frame_s)
            self.mode = "coast"
        else:
            if f.x_deg is not None or self.mode != "hold":
                f.reset()
                self.last_z_deg = None
                g = self.gimbal
                w = g.rate_deg_s
                stop = g.angle_deg + w * (issued - t_frame_s + g.latency_s) + w * np.abs(w) / (2 * g.max_accel_deg_s2)
                g.command(stop, (0.0, 0.0), t_ref_s=t_frame_s, issued_s=issued)
            self.mode = "hold"
            return self.mode
        if cfg.feedforward:
            self.gimbal.command(f.x_deg, f.v_deg_s, t_ref_s=t_frame_s, issued_s=issued)
        else:  # position loop on the last measurement: z on track, the same z while coasting
            self.gimbal.command(self.last_z_deg, (0.0, 0.0), t_ref_s=t_frame_s, issued_s=issued)
        return self.mode
