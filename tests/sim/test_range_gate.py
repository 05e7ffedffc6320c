"""The range gate (sim.range_gate): fixed, tracker-driven (a range-gate servo on the
tracker's predicted range, with latency, acquisition and reacquisition) and the
truth-centred oracle; background per gate grows with the gate's length."""
import math
import warnings
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import stats

from sim.constants import C_M_PER_S
from sim.detector import Detector
from sim.range_gate import RangeGateServo
from sim.scenario import DetectorConfig, ScenarioError, scenario_from_dict
from tracker.base import TrackState

BIN_M = C_M_PER_S * 500e-12 / 2


def tracker_det(**kw) -> DetectorConfig:
    base = dict(gate_mode="tracker", gate_start_m=40.0, acquisition_gate_width_m=90.0, gate_width_m=30.0)
    return DetectorConfig(**{**base, **kw})


# ------------------------------------------------------------------ the servo alone
@pytest.mark.parametrize("latency", [1, 3])
def test_gate_follows_the_predicted_range_with_the_stated_latency(latency):
    det = tracker_det(gate_latency_frames=latency)
    servo = RangeGateServo(det)
    pred = 60.0 + 0.5 * np.arange(20)  # the tracker's prediction after each frame
    for k in range(20):
        g = servo.gate(k)
        if k < latency:  # nothing reported yet: acquisition
            assert not g.locked and g.start_m == 40.0 and g.n_bins == det.acquisition_bins
        else:
            assert g.locked and g.n_bins == det.n_bins
            assert g.start_m == pred[k - latency] - 15.0  # centred on the report of frame k - latency
        servo.report(k, pred[k])
    assert det.acquisition_bins == round(90.0 / BIN_M) and det.n_bins == round(30.0 / BIN_M)


def test_acquisition_track_loss_reacquisition():
    servo = RangeGateServo(tracker_det())
    script = [None, None, 70.0, 70.5, 71.0, None, float("nan"), -3.0, 72.0, 72.5]
    locked = []
    for k, r in enumerate(script):
        locked.append(servo.gate(k).locked)
        servo.report(k, r)
    # frame k's gate is set by the report after frame k - 1
    assert locked == [False, False, False, True, True, True, False, False, False, True]
    assert servo.gate(len(script)).start_m == 72.5 - 15.0
    g = servo.gate(len(script) + 5)  # no report for that frame's predecessor: acquisition
    assert not g.locked and g.start_m == 40.0


def test_tracking_gate_does_not_start_before_zero():
    servo = RangeGateServo(tracker_det())
    servo.report(0, 5.0)
    assert servo.gate(1).start_m == 0.0


# ------------------------------------------------------------------ scenario fields
SCENE = {
    "name": "hover60", "sensor": {"position_m": [0.0, 0.0, 50.0], "look_at_m": [0.0, 60.0, 50.0], "pixels": 32},
    "laser": {}, "atmosphere": {}, "target": {"model": "elf4", "position_m": [0.0, 60.0, 50.0]},
    "render": {"spp": 4}, "run": {"frames": 10, "seed": 1},
}


def scene(**det):
    return scenario_from_dict({**SCENE, "detector": det})


def test_gate_tracking_true_is_the_oracle_with_a_deprecation_warning():
    with pytest.warns(DeprecationWarning, match="gate_mode"):
        old = scene(gate_tracking=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        new = scene(gate_mode="oracle-truth")
    assert old.detector.gate_mode == "oracle-truth"
    assert old.model_dump() == new.model_dump()  # same scenario, same store fingerprint
    assert "gate_mode" not in scene().model_dump()["detector"]  # a fixed-gate scene's dump is unchanged


@pytest.mark.parametrize("det, field", [
    (dict(gate_tracking=True, gate_mode="fixed"), "gate_tracking"),
    (dict(gate_mode="fixed", acquisition_gate_width_m=60.0), "acquisition_gate_width_m"),
    (dict(gate_mode="oracle-truth", gate_tracker="range-gated"), "gate_tracker"),
    (dict(gate_mode="tracker"), "detector.gate_tracker"),
    (dict(gate_mode="tracker", gate_tracker="range-gated", gate_latency_frames=0), "gate_latency_frames"),
    (dict(gate_mode="tracker", gate_tracker="range-gated", acquisition_gate_width_m=-1.0), "acquisition_gate_width_m"),
    (dict(gate_mode="tracker", gate_tracker="range-gated", gate_start_m=7000.0, acquisition_gate_width_m=900.0),
     "gate_width_m"),
])
def test_bad_gate_fields_name_the_field(det, field):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        with pytest.raises(ScenarioError, match=field):
            scene(**det)


def test_open_loop_frame_refuses_a_tracker_gate():
    from sim.pipeline import FrameSimulator

    scn = scene(gate_mode="tracker", gate_tracker="range-gated")
    assert scn.loop_tracker == "range-gated"
    with pytest.raises(ValueError, match="gate_mode"):
        FrameSimulator.gate(SimpleNamespace(scn=scn), 60.0)  # the method alone: no renderer built


# ------------------------------------------------------------------ background per gate
@pytest.mark.parametrize("width_m", [30.0, 90.0])
def test_background_per_gate_grows_with_the_gate_as_the_closed_form(width_m):
    """Mean events per gate (pde fill B + DCR) K dt, and the first-detection law of a
    background-only pixel: detections Binomial(M, 1 - exp(-n K)), bins truncated geometric."""
    cfg = DetectorConfig(gate_width_m=width_m, hot_pixel_fraction=0.0, dead_pixel_fraction=0.0,
                         crosstalk_probability=0.0, timing_jitter_ps=0.0, pulses_per_frame=400)
    det = Detector(cfg, (16, 16), seed=0)
    b_hz = np.full((16, 16), 2.6695e7)  # the long-range scenes' sky (3600 lux)
    k, dt = cfg.n_bins, cfg.tdc_bin_s
    n = (det.efficiency * b_hz[0, 0] + cfg.dark_count_rate_hz) * dt  # events per bin per pulse
    np.testing.assert_allclose(det.expected_background_pe(b_hz), n * k, rtol=1e-6)
    assert n * k == pytest.approx(1.123 * width_m / 30.0, rel=2e-3)  # ~1.1 events per 30 m gate
    h = det.sample_histogram(np.zeros((16, 16, k)), b_hz, np.random.default_rng(5))
    assert h.shape[-1] == k
    m_tot = 256 * cfg.pulses_per_frame
    p_fire = -math.expm1(-n * k)
    z = (h.sum() - m_tot * p_fire) / math.sqrt(m_tot * p_fire * (1 - p_fire))
    assert abs(z) < 4
    # bin law: P_k proportional to exp(-n k), in 10 equal groups of bins (chi-square)
    edges = np.linspace(0, k, 11).astype(int)
    obs = np.add.reduceat(h.sum(axis=(0, 1)).astype(float), edges[:-1])
    cdf = -np.expm1(-n * edges)
    exp = h.sum() * np.diff(cdf) / cdf[-1]
    assert stats.chisquare(obs, exp).pvalue > 1e-3


# ------------------------------------------------------------------ in the closed loop
class ScriptedRange:
    """Test double: reports the target at the image centre and a scripted predicted range
    (None: no range) after each frame."""

    needs_box = False
    name = "scripted"

    def __init__(self, script):
        self.script, self.k = list(script), -1

    def _state(self):
        self.k += 1
        return TrackState(np.array([15.5, 15.5]), None, None, False, 1.0)

    def init(self, frame, box=None):
        return self._state()

    def update(self, frame):
        assert frame.histogram.shape[-1] == round(frame_width(frame) / BIN_M)
        return self._state()

    def predicted_range_m(self):
        return self.script[self.k]


def frame_width(frame):
    return frame.histogram.shape[-1] * BIN_M


SCRIPT = [None, 61.0, 62.0, None, 64.0, 65.0]


@pytest.fixture(scope="module")
def loop_frames():
    from sim.closed_loop import ClosedLoop

    scn = scenario_from_dict({**SCENE, "run": {"frames": 6, "seed": 1}, "detector": dict(
        gate_mode="tracker", gate_tracker="range-gated", gate_start_m=45.0, acquisition_gate_width_m=60.0,
        gate_latency_frames=1)})
    loop = ClosedLoop(scn, ScriptedRange(SCRIPT))
    return scn, [loop.step(k)[0] for k in range(6)]


def test_closed_loop_gate_follows_the_tracker(loop_frames):
    scn, frames = loop_frames
    det = scn.detector
    k_acq, k_trk = det.acquisition_bins, det.n_bins
    assert k_acq == round(60.0 / BIN_M) and det.store_bins == k_acq
    for k, d in enumerate(frames):
        prev = SCRIPT[k - 1] if k else None
        locked = prev is not None
        assert bool(d["gate_locked"]) == locked
        assert float(d["gate_start_m"]) == (prev - 15.0 if locked else 45.0)
        assert float(d["gate_width_m"]) == (k_trk if locked else k_acq) * BIN_M
        assert d["histogram"].shape[-1] == k_acq
        if locked:  # a 30 m gate: the stored bins beyond it hold nothing
            assert not d["histogram"][..., k_trk:].any()
        got = float(d["gate_predicted_range_m"])
        assert (math.isnan(got) if SCRIPT[k] is None else got == SCRIPT[k])
    # background per gate follows the gate's length (same sky, same pixels)
    bg_acq, bg_trk = frames[0]["background_pe"], frames[2]["background_pe"]
    live = (bg_trk > 0) & (frames[0]["coverage"] == 0) & (frames[2]["coverage"] == 0)  # sky pixels
    assert live.sum() > 900
    np.testing.assert_allclose(bg_acq[live] / bg_trk[live], k_acq / k_trk, rtol=1e-5)
    # the drone (60 m) is in every gate: its signal is seen in the acquisition gate too
    assert frames[0]["signal_photons"].sum() == pytest.approx(frames[2]["signal_photons"].sum(), rel=0.05)


def test_reader_frame_has_the_gate_bins(loop_frames):
    from sim.sequence import frame_from_arrays

    scn, frames = loop_frames
    assert frame_from_arrays(scn, 0, frames[0]).histogram.shape[-1] == scn.detector.acquisition_bins
    assert frame_from_arrays(scn, 2, frames[2]).histogram.shape[-1] == scn.detector.n_bins


def test_an_unknown_gate_tracker_is_named():
    from benchmarks.simulation import loop_tracker

    scn = scene(gate_mode="tracker", gate_tracker="no-such")
    with pytest.raises(ScenarioError, match="detector.gate_tracker: unknown tracker 'no-such'"):
        loop_tracker(scn)
    assert loop_tracker(scene(gate_mode="tracker", gate_tracker="range-gated")).name == "range-gated"


def test_a_tracker_without_a_range_leaves_the_acquisition_gate():
    import tracker
    from sim.closed_loop import ClosedLoop

    scn = scenario_from_dict({**SCENE, "run": {"frames": 3, "seed": 1}, "detector": dict(
        gate_mode="tracker", gate_tracker="meanshift", gate_start_m=45.0, acquisition_gate_width_m=60.0)})
    loop = ClosedLoop(scn, tracker.create("meanshift"))
    assert not hasattr(loop.tracker, "predicted_range_m")
    for k in range(3):
        loop._point(k)
        assert not loop.gate.locked and loop.gate.start_m == 45.0
        loop.gate_servo.report(k, None)
        loop.next_index = k + 1
