"""The closed loop (sim.closed_loop): the steered sensor keeps a crossing drone nearer the
centre than a fixed one; same seed, same bytes; resume replays; no Dask; the loop is given
its tracker (a registered one, or any object with init/update)."""
import numpy as np
import pytest

import sim
import tracker
from sim.closed_loop import simulate_closed_loop
from sim.scenario import scenario_from_dict
from sim.store import manifest

# Elf 4 at 60 m crossing at 5 m/s: 1.7 px per frame, out of a fixed 1.8 deg field
# (0.94 m either side, the drone 0.49 m wide) after ~24 frames
SCENE = {
    "name": "cross60",
    "sensor": {"position_m": [0.0, 0.0, 50.0], "look_at_m": [0.0, 51.0, 50.0]},
    "laser": {}, "detector": {"gate_tracking": True}, "atmosphere": {},
    "target": {"model": "elf4"},
    "render": {"spp": 4},
    "flight": {"kind": "waypoints", "waypoints_m": [[0.0, 60.0, 50.0], [3.0, 60.0, 50.5]], "speed_m_s": 5.0},
    "run": {"frames": 30, "seed": 3},
}
SERVO = {"tracker": "improved-meanshift", "max_rate_deg_s": 20.0, "max_accel_deg_s2": 200.0, "latency_s": 0.015}


def scene(servo: bool, **run):
    d = {**SCENE, "run": {**SCENE["run"], **run}}
    if servo:
        d["servo"] = SERVO
    return scenario_from_dict(d)


def closed_loop(scn, out, **kw):
    """The closed loop steered by a fresh instance of the scenario's tracker."""
    return simulate_closed_loop(scn, out, tracker.create(scn.servo.tracker), progress=False, **kw)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("closed_loop")
    steered = closed_loop(scene(True), root / "steered")
    fixed = sim.simulate(scene(False), root / "fixed", progress=False)
    return root, steered, fixed


def test_steered_sensor_keeps_the_target_near_the_centre(runs):
    _, steered, fixed = runs
    c = (64 - 1) / 2
    vs, vf = steered.array("visible").astype(bool), fixed.array("visible").astype(bool)
    assert vs.all()
    assert not vf[-5:].any()  # the fixed mount has lost it by the end
    # true centre's distance from the image centre [px] (projected, in view or not)
    ds = np.hypot(*(steered.array("center_px") - c).T)
    df = np.hypot(*(fixed.array("center_px") - c).T)
    late = slice(15, None)  # after the servo has learned the rate (measured: 2.2 px at most)
    assert ds.max() < 10.0  # measured 7.9 px while it learns (the drone starts at 5 m/s)
    assert ds[late].max() < 3.0
    assert ds[10:].mean() + 15.0 < df[10:].mean()  # measured 1.6 against 34 px
    # the in-loop tracker had the target the whole time, the servo tracked (mode 1)
    assert not steered.array("servo_track_lost")[1:].any()
    assert (steered.array("servo_mode")[1:] == 1).all()
    # the gimbal turned east (az > 0) by about the drone's bearing, ~1.4 deg at the end
    az = steered.array("servo_az_el_deg")[:, 0]
    truth_az = np.degrees(np.arctan2(5.0 * steered.array("time_s")[-1] * 3 / np.hypot(3, 0.5), 60.0))
    assert az[-1] == pytest.approx(truth_az, abs=0.2)
    assert steered.array("servo_offaxis_deg")[late].max() < 0.1  # measured 0.062 deg
    # a steered store is a normal store for the harness
    from benchmarks import harness

    rec = harness.track_sequence(harness.resolve_trackers(["improved-meanshift"])[0],
                                 harness.load_sequence(steered.path))
    assert rec["status"] == "ok" and rec["summary"]["in_view_fraction"] == 1.0


def test_same_seed_same_bytes_and_resume_replays(runs, monkeypatch):
    import sim.closed_loop as cl

    root, _, _ = runs
    scn = scene(True, frames=8)
    closed_loop(scn, root / "a")
    orig = cl._run

    def interrupted(writer, loop, scn, todo, progress):
        orig(writer, loop, scn, range(todo.start, 4), progress)
        raise KeyboardInterrupt

    monkeypatch.setattr(cl, "_run", interrupted)
    with pytest.raises(KeyboardInterrupt):
        closed_loop(scn, root / "b")
    monkeypatch.setattr(cl, "_run", orig)
    assert sum(bool(h) for h in manifest(root / "b")) == 4
    closed_loop(scn, root / "b", resume=True)
    assert manifest(root / "b") == manifest(root / "a")
    # the first 8 frames of the 30-frame run are those too (frames depend on the past only)
    # (a different frame count is a different store: compare the frame arrays)
    long, short = sim.open_sequence(root / "steered"), sim.open_sequence(root / "a")
    for name in ("intensity", "servo_look_at_m", "servo_track_center_px"):
        assert np.array_equal(long.array(name)[:8], short.array(name), equal_nan=True)


def test_resume_refuses_a_store_whose_replay_differs(runs):
    import zarr

    from sim.store import StoreError

    root, _, _ = runs
    scn = scene(True, frames=3)
    closed_loop(scn, root / "c")
    g = zarr.open_group(str(root / "c"), mode="r+")
    g["servo_look_at_m"][1] = np.array([0.0, 51.0, 50.5])
    g["checksum"][2] = np.zeros(32, np.uint8)  # frame 2 "not written": resume replays 0, 1
    with pytest.raises(StoreError, match="frame 1: replaying the closed loop to resume gives a different servo_look_at_m"):
        closed_loop(scn, root / "c", resume=True)


def test_servo_scenario_refuses_dask(tmp_path):
    with pytest.raises(ValueError, match="servo: a closed-loop scenario runs in order in one process"):
        closed_loop(scene(True, frames=2), tmp_path / "x", workers=2)
    assert not (tmp_path / "x").exists()


def test_open_loop_simulate_refuses_a_servo_scenario(tmp_path):
    # sim.simulate knows no tracker: a [servo] scenario needs the closed loop and its tracker
    with pytest.raises(ValueError, match="servo: a closed-loop scenario needs its in-loop tracker"):
        sim.simulate(scene(True, frames=2), tmp_path / "x", progress=False)
    assert not (tmp_path / "x").exists()


class TruthTracker:
    """A test double steering the loop: reports the true centre of every frame (the
    oracle an outside tracker could be), so the loop's steering is that of the servo alone."""

    needs_box = False

    def __init__(self):
        self.frames = []

    def init(self, frame):
        return self.update(frame)

    def update(self, frame):
        self.frames.append(frame.index)
        t = frame.truth
        return tracker.TrackState(np.array(t.center_px, float), None, None, not t.visible, 1.0)


def test_an_outside_tracker_instance_steers_the_loop(runs, tmp_path):
    _, steered, fixed = runs
    double = TruthTracker()
    seq = simulate_closed_loop(scene(True, frames=20), tmp_path / "d", double, progress=False)
    assert double.frames == list(range(20))  # every frame, in order, once
    # the loop recorded the double's centres as its measurements and tracked throughout
    np.testing.assert_array_equal(seq.array("servo_track_center_px"), seq.array("center_px"))
    assert (seq.array("servo_mode") == 1).all()
    c = (64 - 1) / 2
    d = np.hypot(*(seq.array("center_px") - c).T)
    d_ms = np.hypot(*(steered.array("center_px")[:20] - c).T)  # improved Mean-Shift in the loop
    d_fixed = np.hypot(*(fixed.array("center_px")[:20] - c).T)
    assert d[-1] < 1.0 and d_fixed[-1] > 30.0  # measured 0.62 against 33.1 px
    # steered by the truth, the servo centres the drone at least as well (measured 0.62 vs 1.08 px)
    assert (d[12:] <= d_ms[12:] + 1e-9).all()


def test_cli_workers_with_servo_exits_2(tmp_path, cli):
    r = cli("simulate", "elf4_cross_sky_servo", "--out", tmp_path / "out", "--workers", "2", "--frames", "2")
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1
    assert r.stderr.startswith("error: elf4_cross_sky_servo: servo: a closed-loop scenario runs in order")
    assert not (tmp_path / "out").exists()


def test_in_loop_tracker_sees_the_frame_a_reader_of_the_store_gets(tmp_path, monkeypatch):
    # one Frame builder (sim.sequence.frame_from_arrays) for the loop and the reader: with
    # [[objects]] the in-loop frame carries their truth in extras as the stored frame does
    import dataclasses

    import sim.closed_loop as cl
    from sim.sequence import frame_from_arrays

    assert cl.frame_from_arrays is frame_from_arrays
    seen = []

    def capture(scn, index, data):
        f = frame_from_arrays(scn, index, data)
        seen.append(f)
        return f

    monkeypatch.setattr(cl, "frame_from_arrays", capture)
    d = {**SCENE, "servo": SERVO, "run": {"frames": 2, "seed": 0},
         "objects": [{"name": "b", "target": {"model": "elf4", "position_m": [0.6, 62.0, 50.0]}}]}
    seq = closed_loop(scenario_from_dict(d), tmp_path / "o")
    assert len(seen) == 2
    for k, live in enumerate(seen):
        stored = seq[k]
        assert set(live.extras) == set(stored.extras) == {"objects_center_px", "objects_range_m"}
        for fld in dataclasses.fields(live):
            a, b = getattr(live, fld.name), getattr(stored, fld.name)
            if fld.name == "truth":
                for tf in dataclasses.fields(a):
                    np.testing.assert_array_equal(getattr(a, tf.name), getattr(b, tf.name), err_msg=tf.name)
            elif fld.name == "extras":
                for key in a:
                    np.testing.assert_array_equal(a[key], b[key], err_msg=key)
            else:
                np.testing.assert_array_equal(a, b, err_msg=fld.name)
                assert np.asarray(a).dtype == np.asarray(b).dtype, fld.name
