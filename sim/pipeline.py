"""The per-frame physics chain: pose -> render -> Gm-APD detector -> reconstruction -> truth.

:func:`array_specs` says what one frame stores; :class:`FrameSimulator` computes it.
"""
from __future__ import annotations

import numpy as np

from . import flight, targets
from .blade_states import blade_period_s, blade_schedule
from .camera import Camera
from .detector import histogram_dtype
from .finish import EVENT_ARRAYS, FrameFinisher, RenderedFrame
from .range_gate import fixed_gate, oracle_gate
from .render import Renderer
from .scenario import Scenario, ScenarioError
from .store import ArraySpec

NAN = float("nan")


def array_specs(scn: Scenario) -> list[ArraySpec]:
    """The per-frame arrays of a store (shapes exclude the frame axis).

    ``intensity`` detections per pixel; ``range_m`` reconstructed range (NaN: no return);
    ``signal_photons`` expected signal photoelectrons per pulse (truth); ``background_pe``
    expected background + dark primary events per gate (truth); ``histogram`` TDC counts
    (H, W, K); ``coverage`` pixel fraction covered by the target; ``range_map_m`` true
    range per pixel; ``center_px``, ``corners_px`` projected centre and rotated box
    (the ``deployed`` truth box); ``corners_body_px``, ``corners_imaged_px`` the ``body``
    and ``imaged`` truth boxes (:mod:`sim.truth_boxes`);
    ``true_range_m``; ``size_body_m``, ``size_deployed_m`` (W, H) [m]; ``visible``;
    ``time_s`` frame mid-time; ``gate_start_m`` the gate used for the frame. Scenes with
    ``[[objects]]`` (distractors, clutter; the arrays above are the primary target's) add
    ``objects_center_px`` (n_objects, 2) projected origin of each object [px] and
    ``objects_range_m`` (n_objects,) its distance from the sensor [m], in ``[[objects]]``
    order. With ``atmosphere.backscatter`` a store adds ``backscatter_pe`` (n, n): expected
    haze-backscatter photoelectrons per pulse in the gate (truth; not in ``signal_photons``).
    A tracker-driven gate (``detector.gate_mode = "tracker"``) adds
    ``gate_width_m`` () [m], the frame's gate length (its histogram holds the gate's
    ``round(gate_width_m / bin)`` first bins of the store's ``store_bins``; the rest are 0).
    """
    n = scn.sensor.pixels
    k = scn.detector.store_bins
    return [
        ArraySpec("intensity", (n, n), "f4", 0),
        ArraySpec("range_m", (n, n), "f4", NAN),
        ArraySpec("signal_photons", (n, n), "f4", 0),
        ArraySpec("background_pe", (n, n), "f4", 0),
        ArraySpec("histogram", (n, n, k), f"u{histogram_dtype(scn.detector.pulses_per_frame).itemsize}", 0),
        ArraySpec("coverage", (n, n), "f4", 0),
        ArraySpec("range_map_m", (n, n), "f4", NAN),
        ArraySpec("center_px", (2,), "f8", NAN),
        ArraySpec("corners_px", (4, 2), "f8", NAN),
        ArraySpec("corners_body_px", (4, 2), "f8", NAN),
        ArraySpec("corners_imaged_px", (4, 2), "f8", NAN),
        ArraySpec("true_range_m", (), "f8", NAN),
        ArraySpec("size_body_m", (2,), "f8", NAN),
        ArraySpec("size_deployed_m", (2,), "f8", NAN),
        ArraySpec("visible", (), "u1", 0),
        ArraySpec("time_s", (), "f8", NAN),
        ArraySpec("gate_start_m", (), "f8", NAN),
    ] + ([ArraySpec("objects_center_px", (len(scn.objects), 2), "f8", NAN),
          ArraySpec("objects_range_m", (len(scn.objects),), "f8", NAN)] if scn.objects else []) \
        + ([ArraySpec("backscatter_pe", (n, n), "f4", 0)] if scn.atmosphere.backscatter else []) \
        + ([ArraySpec("gate_width_m", (), "f8", NAN)] if scn.detector.gate_mode == "tracker" else [])


def event_names(scn: Scenario) -> tuple[str, ...]:
    """The raw event arrays each frame of ``scn`` stores: :data:`EVENT_ARRAYS` in events
    mode (``detector.mode = "events"``), else none."""
    return EVENT_ARRAYS if scn.detector.mode == "events" else ()


RENDER_STREAM = 0x524E4452  # "RNDR": the renderer's per-frame sampler seeds
OBJECT_STREAM = 0x4F424A53  # "OBJS": the flights of the scene's other objects
BLADE_STREAM = 0x424C4144  # "BLAD": the per-frame offset of the blade-phase grid


def render_seed(seed: int, index: int) -> int:
    """The renderer's sampler seed of frame ``index`` (32-bit), from (seed, index) alone."""
    return int(np.random.SeedSequence(int(seed), spawn_key=(RENDER_STREAM, int(index))).generate_state(1)[0])


def blade_offset(seed: int, index: int) -> float:
    """Offset in [0, 1) of frame ``index``'s blade-phase grid (:func:`sim.blade_states.blade_schedule`),
    from (seed, index) alone."""
    return float(np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(BLADE_STREAM, int(index)))).random())


def object_seed(seed: int, k: int) -> int:
    """Flight seed (32-bit) of ``scn.objects[k]``, from (seed, k) alone: apart from the
    primary's flight and from every other object's."""
    return int(np.random.SeedSequence(int(seed), spawn_key=(OBJECT_STREAM, int(k))).generate_state(1)[0])


def object_trajectory(scn: Scenario, seed: int, k: int):
    """The :class:`sim.flight.Trajectory` of ``scn.objects[k]`` (a static one too)."""
    o = scn.objects[k]
    return flight.Trajectory(o.flight, sensor=scn.sensor, position_m=o.target.position_m,
                      orientation_deg=o.target.orientation_deg, seed=object_seed(seed, k))


def object_trajectories(scn: Scenario, seed: int) -> list:
    """The :class:`sim.flight.Trajectory` of each of ``scn.objects`` (static ones too)."""
    return [object_trajectory(scn, seed, k) for k in range(len(scn.objects))]


def preflight(scn: Scenario) -> None:
    """Build what can fail on bad input (target geometry, flight) without rendering, so
    that ``simulate`` raises before anything is written."""
    try:
        targets.from_config(scn.target)
        flight.trajectory(scn).pose(0.0)
        for k, o in enumerate(scn.objects):
            try:
                targets.from_config(o.target)
                object_trajectory(scn, scn.run.seed, k).pose(0.0)
            except (ValueError, OSError) as exc:  # an OSError: the object's mesh could not be read
                msg = str(exc) if isinstance(exc, ValueError) else f"target: {exc}"
                raise ValueError(f"objects[{k}].{msg}") from None
    except (ValueError, OSError) as exc:
        raise ScenarioError(f"{scn.name}: {exc}") from None


def _rig_rotation(sensor, look_at_m) -> np.ndarray:
    """(3, 3) rotation taking the sensor pointed at ``look_at_m`` back to its initial
    pointing (``sensor.look_at_m``): world' = R (world - s) + s."""
    return Camera.from_sensor(sensor).axes @ Camera.from_sensor(sensor, look_at_m).axes.T


class FrameSimulator:
    """Computes frames of one scenario: pose at the frame's mid-time -> render one pulse's
    photon budget -> Gm-APD histogram (or events) over M pulses -> intensity and range
    images, and the truth.

    The Mitsuba scene is built once (the first frame compiles its kernels); each frame
    only moves the target (:mod:`sim.render`). :meth:`frame` is :meth:`render` (Mitsuba)
    then :meth:`finish` (NumPy), so that a caller may render the next frame while it
    finishes this one. Frames are independent: frame ``i`` depends on (scenario, seed,
    i) only, so any split of the work gives the same bytes.

    A pointing change (``flight.follow_lag_s`` or ``look_at_schedule``) is rendered by
    rotating the target (and the scene's other objects, ``[[objects]]``) about the sensor
    into the sensor's initial frame (the laser rides with the sensor and the overcast sky is
    isotropic; for a clear sky the sun direction is kept fixed relative to the sensor,
    an error of the pointing change, a few degrees at most). The range gate is
    :mod:`sim.range_gate`'s: fixed at ``detector.gate_start_m``, centred on the true range
    (``gate_mode = "oracle-truth"``), or given by the caller (``gate_mode = "tracker"``:
    the closed loop's range-gate servo, :mod:`sim.closed_loop`).
    """

    def __init__(self, scn: Scenario, *, seed: int | None = None):
        self.scn = scn
        self.seed = scn.run.seed if seed is None else int(seed)
        self.target = targets.from_config(scn.target)
        self.trajectory = flight.trajectory(scn, seed=self.seed)
        self.object_trajectories = object_trajectories(scn, self.seed)
        self.blade_period_s = None  # propeller_model = "mixture": the blades, state by state
        if scn.target.propeller_model == "mixture":
            blades = targets.from_config(scn.target.model_copy(update={"propeller_blur": "blades"}))
            self.blade_period_s = blade_period_s(blades)
            if self.blade_period_s is not None:
                self.target = blades
        self.renderer = Renderer(scn, self.target)
        self.finisher = FrameFinisher(scn, seed=self.seed)
        self.detector = self.finisher.detector
        self.times = None

    def detector_for(self, n_bins: int):
        """The detector with a gate of ``n_bins`` TDC bins (:meth:`sim.finish.FrameFinisher.detector_for`)."""
        return self.finisher.detector_for(n_bins)

    def gate(self, true_range_m: float):
        """The gate of an open-loop frame (:class:`sim.range_gate.Gate`): fixed, or the
        oracle's on ``true_range_m`` [m]."""
        det = self.scn.detector
        if det.gate_mode == "oracle-truth":
            return oracle_gate(det, true_range_m)
        if det.gate_mode == "tracker":
            raise ValueError(f"{self.scn.name}: detector.gate_mode: 'tracker' gates are set by the closed loop's "
                             f"range-gate servo (sim.closed_loop), not in an open-loop frame")
        return fixed_gate(det)

    def frame(self, index: int) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray] | None]:
        """Arrays of frame ``index`` (names as :func:`array_specs`) and its raw events
        (events mode) or None."""
        return self.finish(index, self.render(index))

    def render(self, index: int, *, look_at_m=None, gate=None) -> RenderedFrame:
        """First stage of :meth:`frame`: pose, gate and the renderer's photons (Mitsuba).

        ``look_at_m`` (3,) [m]: point the sensor there for this frame instead of the
        flight's pointing (the closed-loop servo, :mod:`sim.closed_loop`); the truth is
        then in that sensor's image. ``gate`` (:class:`sim.range_gate.Gate`): this frame's
        range gate (the range-gate servo's); default :meth:`gate`."""
        scn = self.scn
        t = float(flight.frame_times(scn, frames=1, start=int(index))[0])
        pose = self.trajectory.pose(t)
        m = np.array(pose.matrix, float)
        look = pose.look_at_m if look_at_m is None else np.asarray(look_at_m, float)
        moved = (not np.allclose(look, scn.sensor.look_at_m) if look_at_m is None
                 else not np.array_equal(look, np.asarray(scn.sensor.look_at_m, float)))
        if moved:
            s = np.asarray(scn.sensor.position_m, float)
            rig = np.eye(4)
            rig[:3, :3] = _rig_rotation(scn.sensor, look)
            rig[:3, 3] = s - rig[:3, :3] @ s
            m = rig @ m
        objs = None
        if self.object_trajectories:  # the other objects, turned with the primary when pointing moved
            objs = [np.array(tr.pose(t).matrix, float) for tr in self.object_trajectories]
            if moved:
                objs = [rig @ o for o in objs]
        if gate is None:
            gate = self.gate(pose.range_m)
        if self.blade_period_s is not None:
            sched = blade_schedule(self.blade_period_s, t, scn.detector.pulses_per_frame, scn.laser.repetition_hz,
                                   scn.target.propeller_states, blade_offset(self.seed, index))
            res = self.renderer.render_states(m, sched, seed=render_seed(self.seed, index), gate_start_m=gate.start_m,
                                              object_poses=objs)
        else:
            res = self.renderer.render(m, t_s=t, seed=render_seed(self.seed, index), gate_start_m=gate.start_m,
                                       object_poses=objs)
        return RenderedFrame(int(index), t, gate, res)

    def finish(self, index: int, rendered: RenderedFrame) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray] | None]:
        """Second stage of :meth:`frame` (NumPy only, no Mitsuba): the detector, the
        reconstruction and the truth of a :meth:`render` result
        (:meth:`sim.finish.FrameFinisher.finish`)."""
        return self.finisher.finish(index, rendered)
