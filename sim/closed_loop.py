"""Closed-loop simulation: the tracker's output steers the sensor (``[servo]`` scenarios)
and/or its range estimate steers the range gate (``detector.gate_mode = "tracker"``).

For frame k, in order (``T`` the frame time, ``t_k = (k + 0.5) T`` its mid-time):

1. the gimbal (:class:`sim.servo.Servo`) is integrated to ``t_k``; its (az, el) is the
   sensor's pointing for the frame (held over the frame: no pointing blur);
2. the frame is simulated with that pointing (:meth:`sim.pipeline.FrameSimulator.render`
   with ``look_at_m``), so the stored truth is in the steered sensor's image, as the
   tracker sees it;
3. the in-loop tracker (an instance the caller gives; ``servo.tracker`` names the one the
   application creates, :func:`benchmarks.simulate`) gets the frame as a :class:`sim.frame.Frame`
   built from the arrays cast to the store's dtypes by :func:`sim.sequence.frame_from_arrays`,
   as :func:`sim.sequence.open_sequence` builds it (the same Frame, ``extras`` included,
   that a reader of the store gets); a tracker that needs a first box gets the true box
   of the first frame where the target is visible (an operator's designation) and is not
   run before it;
4. its centre (x, y) [px] becomes the target's absolute (az, el) through the camera model
   (:func:`sim.servo.pixel_az_el`), the servo's measurement at ``t_k``; the command is
   issued at the frame's end and applied ``latency_s`` later. A frame where the tracker
   reports no target coasts, then holds (:mod:`sim.servo`).
5. with a tracker-driven gate, the tracker's ``predicted_range_m()`` after frame k goes
   to the range-gate servo (:class:`sim.range_gate.RangeGateServo`), which sets the gate
   of frame ``k + gate_latency_frames`` (rendered with it in step 2): the tracking gate
   centred on the prediction, or the wide acquisition gate while the tracker has no range.
   Without ``[servo]`` the pointing is the flight's (steps 1 and 4 are skipped).

The store is a normal sequence store (``gmapd bench``, ``track``, ``view`` score it with
any tracker, open loop on the steered images) with per-frame arrays of the loop added:

``servo_look_at_m`` (3,) [m]      where the sensor pointed (the frame's look-at point)
``servo_az_el_deg`` (2,) [deg]    gimbal (az, el) at ``t_k``
``servo_rate_deg_s`` (2,) [deg/s] gimbal rates at ``t_k``
``servo_offaxis_deg`` () [deg]    true angle between the boresight and the target centre
``servo_track_center_px`` (2,)    the in-loop tracker's centre (NaN when it reports none)
``servo_track_lost`` () u1        the in-loop tracker reported no target
``servo_mode`` () u1              the command issued after the frame: 0 hold, 1 track, 2 coast

and, with a tracker-driven gate (besides the frame's ``gate_start_m`` and ``gate_width_m``):

``gate_locked`` () u1                the frame's gate was the tracking gate (1) or the acquisition gate (0)
``gate_predicted_range_m`` () [m]    the tracker's predicted range after the frame (NaN: none)

Frames depend on the frames before them, so a closed-loop run is in-process and in
order (``--workers`` / ``--scheduler``: an error). The same scenario and seed give the
same bytes. ``resume`` replays the tracker and the servo over the stored frames (no
rendering) to rebuild the loop's state, checks that the replay reproduces the stored
pointing and tracker output bit for bit (else :class:`sim.store.StoreError`), and goes on
from the first frame not written (the tracker given must be a fresh instance of the one
that made the store).

The loop knows no tracker registry: it is given an object with ``init(frame[, box])`` and
``update(frame)`` returning a state with ``lost`` and ``center_px`` (a
:class:`tracker.TrackState`), and ``needs_box`` when it wants a first box: a registered
tracker, an outside one, an oracle or a test double.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import flight
from .pipeline import FrameSimulator, array_specs, event_names, preflight
from .range_gate import RangeGateServo, predicted_range
from .progress import write_frames
from .scenario import Scenario
from .sequence import frame_from_arrays, open_sequence  # the Frame a reader of the store gets
from .servo import Servo, az_el, look_at_from_az_el, pixel_az_el
from .simulate import store_record, with_run
from .store import ArraySpec, SequenceWriter, StoreError

NAN = float("nan")
MODES = {"hold": 0, "track": 1, "coast": 2}

__all__ = ["servo_specs", "closed_loop_specs", "frame_from_arrays", "ClosedLoop", "simulate_closed_loop"]


def servo_specs() -> list[ArraySpec]:
    """The loop's per-frame arrays (module docstring)."""
    return [
        ArraySpec("servo_look_at_m", (3,), "f8", NAN),
        ArraySpec("servo_az_el_deg", (2,), "f8", NAN),
        ArraySpec("servo_rate_deg_s", (2,), "f8", NAN),
        ArraySpec("servo_offaxis_deg", (), "f8", NAN),
        ArraySpec("servo_track_center_px", (2,), "f8", NAN),
        ArraySpec("servo_track_lost", (), "u1", 1),
        ArraySpec("servo_mode", (), "u1", 0),
    ]


def gate_specs() -> list[ArraySpec]:
    """The range-gate servo's per-frame arrays (module docstring)."""
    return [ArraySpec("gate_locked", (), "u1", 0), ArraySpec("gate_predicted_range_m", (), "f8", NAN)]


def closed_loop_specs(scn: Scenario) -> list[ArraySpec]:
    """Every per-frame array of a closed-loop store: the frame's and the loop's."""
    return (array_specs(scn) + (servo_specs() if scn.servo is not None else [])
            + (gate_specs() if scn.detector.gate_mode == "tracker" else []))


def _cast(specs: dict[str, ArraySpec], data: dict) -> dict[str, np.ndarray]:
    """``data`` with each array in its store dtype (what SequenceWriter writes)."""
    out = {}
    for k, v in data.items():
        a = np.asarray(v).astype(specs[k].dtype, copy=False) if k in specs else v
        out[k] = a.copy() if isinstance(a, np.ndarray) and not a.flags.c_contiguous else a
    return out


class ClosedLoop:
    """The loop's state over one sequence: servo, in-loop tracker and (on first use) the
    frame simulator. :meth:`step` simulates frame k; :meth:`replay` feeds a stored one.

    Parameters
    ----------
    scn : a scenario with ``servo`` set or a tracker-driven gate (``scn.loop_tracker``).
    tracker : the in-loop tracker, a fresh instance (module docstring).
    seed : default ``scn.run.seed``.
    """

    def __init__(self, scn: Scenario, tracker, *, seed: int | None = None):
        if scn.loop_tracker is None:
            raise ValueError(f"{scn.name}: servo: the scenario has no [servo] section and no tracker-driven gate")
        self.scn = scn
        self.seed = scn.run.seed if seed is None else int(seed)
        self.specs = {s.name: s for s in closed_loop_specs(scn)}
        self.trajectory = flight.trajectory(scn, seed=self.seed)
        self.tracker = tracker
        self.needs_box = bool(getattr(self.tracker, "needs_box", False))
        self.started = False
        s = scn.sensor
        self.angle0 = az_el(np.subtract(s.look_at_m, s.position_m))
        t0 = float(flight.frame_times(scn, frames=1, start=0)[0])
        self.servo = None if scn.servo is None else Servo(scn.servo, self.angle0, frame_time_s=scn.frame_time_s, t0_s=t0)
        self.gate_servo = RangeGateServo(scn.detector) if scn.detector.gate_mode == "tracker" else None
        self.gate = None  # the gate of the frame being simulated
        self._sim = None
        self.next_index = 0

    @property
    def simulator(self):
        if self._sim is None:
            self._sim = FrameSimulator(self.scn, seed=self.seed)
        return self._sim

    def _point(self, index: int) -> tuple[float, np.ndarray | None]:
        """Advance the gimbal to frame ``index``'s mid-time and set the frame's gate; (t_k,
        look-at point (3,), or None without a servo: the flight's pointing)."""
        if index != self.next_index:
            raise ValueError(f"index: the closed loop runs frames in order; expected frame {self.next_index}, got {index}")
        t = float(flight.frame_times(self.scn, frames=1, start=index)[0])
        self.gate = None if self.gate_servo is None else self.gate_servo.gate(index)
        if self.servo is None:
            return t, None
        g = self.servo.gimbal
        g.advance(t)
        if np.array_equal(g.angle_deg, self.angle0):
            look = np.asarray(self.scn.sensor.look_at_m, float)
        else:
            look = look_at_from_az_el(self.scn.sensor, g.angle_deg)
        return t, look

    def _observe(self, index: int, t: float, look: np.ndarray | None, data: dict) -> dict[str, np.ndarray]:
        """Run the tracker on the frame, command the servos; the loop's arrays of the frame."""
        frame = frame_from_arrays(self.scn, index, data)
        state = None
        if self.started:
            state = self.tracker.update(frame)
        elif not self.needs_box:
            state = self.tracker.init(frame)
            self.started = True
        elif frame.truth.visible:
            state = self.tracker.init(frame, box=np.array(frame.truth.corners_px, float))
            self.started = True
        out = {}
        if self.gate_servo is not None:
            r = self.gate_servo.report(index, predicted_range(self.tracker) if self.started else None)
            out["gate_locked"] = np.asarray(self.gate.locked, np.uint8)
            out["gate_predicted_range_m"] = np.asarray(NAN if r is None else r, float)
        if self.servo is not None:
            out.update(self._steer(t, look, state))
        self.next_index = index + 1
        return _cast(self.specs, out)

    def _steer(self, t: float, look: np.ndarray, state) -> dict[str, np.ndarray]:
        """Command the pointing servo from the tracker's ``state``; the servo's arrays."""
        sensor = self.scn.sensor
        g = self.servo.gimbal
        out = {"servo_look_at_m": look.copy(), "servo_az_el_deg": g.angle_deg.copy(),
               "servo_rate_deg_s": g.rate_deg_s.copy()}
        p = self.trajectory.pose(t).position_m - np.asarray(sensor.position_m, float)
        b = look - np.asarray(sensor.position_m, float)
        cos = p @ b / (np.linalg.norm(p) * np.linalg.norm(b))
        out["servo_offaxis_deg"] = np.asarray(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
        center = None
        if state is not None and not state.lost and state.center_px is not None:
            c = np.asarray(state.center_px, float)
            center = c if c.shape == (2,) and np.isfinite(c).all() else None
        z = None if center is None else pixel_az_el(sensor, center, look)
        mode = self.servo.measure(t, z)
        out["servo_track_center_px"] = center.copy() if center is not None else np.full(2, NAN)
        out["servo_track_lost"] = np.asarray(center is None, np.uint8)
        out["servo_mode"] = np.asarray(MODES[mode], np.uint8)
        return out

    def step(self, index: int) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray] | None]:
        """Simulate frame ``index`` (the next one) with the servo's pointing, track it and
        command the servo; returns the store arrays (frame's and loop's) and the events."""
        t, look = self._point(index)
        sim = self.simulator
        data, events = sim.finish(index, sim.render(index, look_at_m=look, gate=self.gate))
        data = _cast(self.specs, data)
        data.update(self._observe(index, t, look, data))
        return data, events

    def replay(self, index: int, stored: dict[str, np.ndarray]) -> None:
        """Feed stored frame ``index`` (the next one) through the tracker and the servo,
        checking that the loop's arrays come out as stored.

        Raises
        ------
        StoreError
            The replay differs from the store (other software or a damaged store).
        """
        t, look = self._point(index)
        if self.gate is not None:
            for k, v in (("gate_start_m", self.gate.start_m), ("gate_width_m", self.gate.width_m)):
                if not np.array_equal(np.asarray(stored[k]), np.asarray(v, float)):
                    raise StoreError(f"frame {index}: replaying the closed loop to resume gives a different {k} than "
                                     f"the store holds (made by other software?); use --force to start again")
        got = self._observe(index, t, look, stored)
        for k, v in got.items():
            if not np.array_equal(np.asarray(stored[k]), v, equal_nan=v.dtype.kind == "f"):
                raise StoreError(f"frame {index}: replaying the closed loop to resume gives a different {k} than "
                                 f"the store holds (made by other software?); use --force to start again")


def simulate_closed_loop(scn: Scenario, out, tracker, *, frames: int | None = None, seed: int | None = None,
                         workers: int | None = None, scheduler: str | None = None, client=None,
                         resume: bool = False, force: bool = False, progress: bool = True):
    """Simulate a ``[servo]`` scenario into the store ``out`` (in order, in-process), steered
    by ``tracker`` (a fresh instance, module docstring), and return it opened
    (:func:`sim.sequence.open_sequence`). The other parameters are :func:`sim.simulate`'s.

    Raises
    ------
    ValueError
        ``workers``, ``scheduler`` or ``client`` given: the frames depend on each other.
    sim.store.StoreError
        As :func:`sim.simulate`; a store to resume whose written frames are not the first
        ones, or whose replay differs.
    """
    scn = with_run(scn, frames=frames, seed=seed)
    if workers or scheduler or client is not None:
        raise ValueError(f"{scn.name}: servo: a closed-loop scenario runs in order in one process (each frame's "
                         f"pointing depends on the tracker's output on the frames before it); drop --workers/--scheduler")
    preflight(scn)
    n = scn.run.frames
    specs = closed_loop_specs(scn)
    writer = SequenceWriter(out, specs, n, store_record(scn), resume=resume, force=force, events=event_names(scn))
    done = writer.done_frames()
    n_done = int(np.argmin(done)) if not done.all() else n
    # frames after the first missing or corrupt one (resume re-verifies) depend on it: all rerun, bit-exact
    loop = ClosedLoop(scn, tracker)
    names = [s.name for s in specs]
    for k in range(n_done):
        loop.replay(k, {name: np.asarray(writer.group[name][k]) for name in names})
    _run(writer, loop, scn, range(n_done, n), progress)
    writer.finish()
    seq = open_sequence(Path(out))
    seq.written_frames = n - n_done
    return seq


def _run(writer: SequenceWriter, loop: ClosedLoop, scn: Scenario, todo: range, progress: bool) -> None:
    """Step the loop over ``todo`` and write each frame, with a progress bar on stderr."""
    name = getattr(loop.tracker, "name", "") or type(loop.tracker).__name__
    write_frames(writer, ((k, *loop.step(k)) for k in todo), label=f"simulate {scn.name} (closed loop, {name})",
                 total=scn.run.frames, n_todo=len(todo), progress=progress)
