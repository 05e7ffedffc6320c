"""The az/el gimbal servo (sim.servo) against closed forms, and the [servo] schema."""
import math

import numpy as np
import pytest

from sim.camera import Camera
from sim.servo import AngleFilter, Gimbal, Servo, Trace, az_el, direction, look_at_from_az_el, pixel_az_el, wrap_deg


def run_step(g: Gimbal, target, t_end, *, issued_s=0.0):
    g.command(target, (0.0, 0.0), t_ref_s=issued_s, issued_s=issued_s)
    tr = Trace([], [], [], [])
    g.advance(t_end, trace=tr)
    return tr.arrays()


def test_rate_limited_step_arrives_at_the_predicted_time():
    # accel unlimited: rate = min(w, kp e): cruise at w until e = w / kp, then e decays as
    # exp(-kp t); within eps of the target at T = (A - w / kp) / w + ln(w / (kp eps)) / kp
    w, kp, A, eps = 10.0, 200.0, 5.0, 1e-3
    g = Gimbal((0.0, 0.0), max_rate_deg_s=w, max_accel_deg_s2=1e7, kp_per_s=kp, substep_s=1e-4)
    d = run_step(g, (A, 0.0), 1.0)
    t_pred = (A - w / kp) / w + math.log(w / (kp * eps)) / kp
    t_hit = d["t_s"][np.argmax(np.abs(A - d["angle_deg"][:, 0]) < eps)]
    assert t_hit == pytest.approx(t_pred, abs=1e-3)
    # cruising at the limit in the middle of the move
    mid = (d["t_s"] > 0.1) & (d["t_s"] < 0.4)
    assert d["rate_deg_s"][mid, 0] == pytest.approx(w)
    assert d["angle_deg"][-1] == pytest.approx([A, 0.0], abs=1e-9)


def test_accel_limited_step_follows_the_bang_bang_profile():
    # rate unlimited: accelerate at a to the midpoint, decelerate at a: T = 2 sqrt(A / a)
    a, A = 100.0, 4.0
    g = Gimbal((0.0, 0.0), max_rate_deg_s=1e6, max_accel_deg_s2=a, kp_per_s=2000.0, substep_s=1e-4)
    d = run_step(g, (0.0, A), 0.8)
    T = 2 * math.sqrt(A / a)
    t = d["t_s"]
    ref = np.where(t < T / 2, a * t**2 / 2, np.where(t < T, A - a * (T - t) ** 2 / 2, A))
    assert np.abs(d["angle_deg"][:, 1] - ref).max() < 1e-3  # the discrete switch at T / 2
    assert np.abs(d["rate_deg_s"][:, 1]).max() == pytest.approx(math.sqrt(A * a), rel=2e-3)  # peak at T / 2
    assert d["accel_deg_s2"][t < T / 2 - 1e-3, 1] == pytest.approx(a)
    assert d["angle_deg"][t >= T + 0.001, 1] == pytest.approx(A, abs=1e-9)
    assert d["angle_deg"][:, 1].max() <= A + 1e-9  # no overshoot


def test_trapezoidal_profile_with_both_limits():
    # A > w^2 / a: accelerate to w, cruise, brake: T = A / w + w / a; within eps of the
    # target at T - sqrt(2 eps / a) (the braking parabola)
    w, a, A, eps = 10.0, 50.0, 6.0, 1e-3
    g = Gimbal((0.0, 0.0), max_rate_deg_s=w, max_accel_deg_s2=a, kp_per_s=2000.0, substep_s=1e-4)
    d = run_step(g, (A, 0.0), 1.5)
    T = A / w + w / a
    t_hit = d["t_s"][np.argmax(np.abs(A - d["angle_deg"][:, 0]) < eps)]
    assert t_hit == pytest.approx(T - math.sqrt(2 * eps / a), abs=2e-4)
    assert d["angle_deg"][:, 0].max() <= A + 1e-9


def test_latency_delays_the_response_by_exactly_latency_s():
    kw = dict(max_rate_deg_s=20.0, max_accel_deg_s2=60.0, kp_per_s=20.0, substep_s=1e-3)
    L = 0.037  # not a multiple of the sub-step: the step is split at the application time
    g0, gL = Gimbal((0.0, 0.0), latency_s=0.0, **kw), Gimbal((0.0, 0.0), latency_s=L, **kw)
    for g in (g0, gL):
        g.command((3.0, -2.0), (1.0, 0.5), t_ref_s=0.0, issued_s=0.0)
    a0, aL = Trace([], [], [], []), Trace([], [], [], [])
    g0.advance(1.0, trace=a0)
    gL.advance(1.0 + L, trace=aL)
    a0, aL = a0.arrays(), aL.arrays()
    before = aL["t_s"] <= L + 1e-12
    assert np.all(aL["angle_deg"][before] == 0.0)
    # gL at t + L equals g0 at t (reference extrapolated from t_ref: compare the same
    # command shifted, i.e. issue gL's reference L later in time as well)
    g0b, gLb = Gimbal((0.0, 0.0), latency_s=0.0, **kw), Gimbal((0.0, 0.0), latency_s=L, **kw)
    g0b.command((3.0, -2.0), (1.0, 0.5), t_ref_s=0.0, issued_s=0.0)
    gLb.command((3.0, -2.0), (1.0, 0.5), t_ref_s=L, issued_s=0.0)
    tA = np.linspace(0.01, 1.0, 50)
    for t in tA:
        g0b.advance(t)
        gLb.advance(t + L)
        assert gLb.angle_deg == pytest.approx(g0b.angle_deg, abs=1e-9)
        assert gLb.rate_deg_s == pytest.approx(g0b.rate_deg_s, abs=1e-9)


def test_never_exceeds_its_limits_over_random_commands():
    rng = np.random.default_rng(7)
    w, a = 15.0, 40.0
    g = Gimbal((0.0, 10.0), max_rate_deg_s=w, max_accel_deg_s2=a, latency_s=0.02, kp_per_s=30.0, substep_s=1e-3)
    tr = Trace([], [], [], [])
    t = 0.0
    for _ in range(200):
        g.command(rng.uniform(-60, 60, 2), rng.uniform(-30, 30, 2), t_ref_s=t, issued_s=t)
        t += rng.uniform(0.002, 0.1)
        g.advance(t, trace=tr)
    d = tr.arrays()
    assert np.abs(d["rate_deg_s"]).max() <= w * (1 + 1e-12)
    assert np.abs(d["accel_deg_s2"]).max() <= a * (1 + 1e-9)
    assert np.abs(d["rate_deg_s"]).max() > 0.99 * w  # the limits were reached, not avoided
    assert np.abs(d["accel_deg_s2"]).max() > 0.99 * a


def test_azimuth_takes_the_short_way_round():
    g = Gimbal((170.0, 0.0), max_rate_deg_s=50.0, max_accel_deg_s2=500.0, kp_per_s=50.0)
    g.command((-170.0, 0.0), t_ref_s=0.0, issued_s=0.0)
    g.advance(2.0)
    assert float(wrap_deg(g.angle_deg[0])) == pytest.approx(-170.0, abs=1e-6)
    assert g.angle_deg[0] == pytest.approx(190.0, abs=1e-6)  # through 180, not back through 0


def test_gimbal_rejects_bad_parameters():
    with pytest.raises(ValueError, match="max_rate_deg_s: must be > 0, got -1"):
        Gimbal((0, 0), max_rate_deg_s=-1, max_accel_deg_s2=1)
    with pytest.raises(ValueError, match="latency_s: must be >= 0"):
        Gimbal((0, 0), max_rate_deg_s=1, max_accel_deg_s2=1, latency_s=-0.1)


def test_alpha_beta_filter_locks_on_a_constant_rate():
    f = AngleFilter(alpha=0.5, beta=0.15, period_s=0.01)
    for k in range(300):
        f.update(k * 0.01, (2.0 + 3.0 * k * 0.01, -1.0 - 0.5 * k * 0.01))
    assert f.v_deg_s == pytest.approx([3.0, -0.5], abs=1e-6)
    assert f.x_deg == pytest.approx([2.0 + 3.0 * 2.99, -1.0 - 0.5 * 2.99], abs=1e-6)


def test_angles_and_camera_model_agree():
    from sim.scenario import SensorConfig

    assert az_el(direction(30.0, 10.0)) == pytest.approx([30.0, 10.0])
    s = SensorConfig(position_m=(1.0, 2.0, 50.0), look_at_m=(1.0, 53.0, 50.0))
    look = look_at_from_az_el(s, (12.0, 4.0))
    c = (s.pixels - 1) / 2
    assert pixel_az_el(s, (c, c), look) == pytest.approx([12.0, 4.0], abs=1e-9)
    # one pixel right of the axis: az larger by ~ifov (image not mirrored), up: el larger
    ifov = s.fov_deg / s.pixels
    assert pixel_az_el(s, (c + 1, c), look)[0] - 12.0 == pytest.approx(ifov / math.cos(math.radians(4.0)), rel=1e-3)
    assert pixel_az_el(s, (c, c - 1), look)[1] - 4.0 == pytest.approx(ifov, rel=1e-3)


def test_servo_coasts_then_holds():
    from sim.scenario import ServoConfig

    cfg = ServoConfig(coast_s=0.05, latency_s=0.0)
    sv = Servo(cfg, (0.0, 0.0), frame_time_s=0.01, t0_s=0.005)
    modes = []
    for k in range(30):
        t = 0.005 + 0.01 * k
        sv.gimbal.advance(t)
        modes.append(sv.measure(t, (2.0 * t, 0.0) if k < 20 else None))
    assert modes[:20] == ["track"] * 20
    assert modes[20:25] == ["coast"] * 5 and modes[25:] == ["hold"] * 5  # 0.01 .. 0.05 s after the last
    sv.gimbal.advance(2.0)
    assert sv.gimbal.rate_deg_s == pytest.approx([0.0, 0.0], abs=1e-9)  # braked to rest


def test_without_feedforward_the_command_is_the_last_measurement():
    # feedforward = false: a position loop on the last measured angle z (rate 0), and the
    # same z held while coasting -- not the alpha-beta estimate, which learns the rate and
    # keeps moving on a coast
    from sim.scenario import ServoConfig

    cfg = ServoConfig(feedforward=False, coast_s=0.05, latency_s=0.0)
    sv = Servo(cfg, (0.0, 0.0), frame_time_s=0.01, t0_s=0.005)

    def last_command():
        return sv.gimbal._pending[-1][1]

    z = None
    for k in range(30):
        t = 0.005 + 0.01 * k
        sv.gimbal.advance(t)
        meas = (3.0 * t + 0.1 * (-1) ** k, -2.0 * t) if k < 20 else None  # moving, with noise
        mode = sv.measure(t, meas)
        c = last_command()
        if k < 20:
            z = np.array(meas)
            assert mode == "track"
            np.testing.assert_array_equal(c.angle_deg, z)
            if k > 0:
                assert np.any(sv.filter.x_deg != z)  # the filter's estimate is not what is commanded ...
        elif mode == "coast":
            np.testing.assert_array_equal(c.angle_deg, z)  # ... and the last z is held, while the
            assert np.any(sv.filter.x_deg != z)  # filter's prediction moves on
        else:
            break
        np.testing.assert_array_equal(c.rate_deg_s, [0.0, 0.0])
    assert mode == "hold" and sv.filter.v_deg_s is None


def test_elevation_limit_stops_the_feed_forward():
    # el 80 at +10 deg/s: the reference reaches the 85 deg limit after 0.5 s; before the
    # fix the rate feed-forward kept driving the gimbal to ~94 deg (past the zenith)
    g = Gimbal((0.0, 80.0), max_rate_deg_s=20.0, max_accel_deg_s2=60.0, kp_per_s=2.0)
    g.command((0.0, 80.0), (0.0, 10.0), t_ref_s=0.0, issued_s=0.0)
    tr = Trace([], [], [], [])
    g.advance(8.0, trace=tr)
    el = tr.arrays()["angle_deg"][:, 1]
    assert el.max() <= 85.0
    assert el[-1] == pytest.approx(85.0, abs=1e-3) and abs(g.rate_deg_s[1]) < 1e-2  # at rest on the limit
    # the mirror image below the horizon, and a gimbal driven hard at the limit is clamped
    g = Gimbal((0.0, -84.0), max_rate_deg_s=200.0, max_accel_deg_s2=1e5, kp_per_s=500.0)
    g.command((0.0, -84.0), (0.0, -200.0), t_ref_s=0.0, issued_s=0.0)
    tr = Trace([], [], [], [])
    g.advance(1.0, trace=tr)
    assert tr.arrays()["angle_deg"][:, 1].min() >= -85.0
    Camera.look_at((0.0, 0.0, 0.0), direction(*g.angle_deg), (0.0, 0.0, 1.0))  # a pointing the renderer accepts (it raises at el 90)


# --- schema ------------------------------------------------------------------------------

BASE = {"sensor": {}, "laser": {}, "detector": {}, "atmosphere": {}, "target": {"model": "elf4"}}


@pytest.mark.parametrize("servo, flight, message", [
    ({"max_rate_deg_s": 0}, None, "servo.max_rate_deg_s: must be > 0, got 0"),
    ({"latency_s": -1}, None, "servo.latency_s: must be >= 0, got -1"),
    ({"gain": 1}, None, "servo.gain: unknown key"),
    ({"beta": 2.0}, None, "servo.beta: must be < 2, got 2.0"),
    ({"alpha": 0}, None, "servo.alpha: must be > 0, got 0"),
    ({}, {"kind": "hover", "follow_lag_s": 0.1}, "servo: cannot be combined with flight.follow_lag_s"),
    ({}, {"kind": "hover", "look_at_schedule": [[0, 0, 51, 50]]}, "servo: cannot be combined with flight.look_at_schedule"),
])
def test_servo_schema_errors_name_the_field(servo, flight, message):
    from sim.scenario import ScenarioError, scenario_from_dict

    data = {**BASE, "servo": servo}
    if flight:
        data["flight"] = flight
    with pytest.raises(ScenarioError, match="^<dict>: " + __import__("re").escape(message)):
        scenario_from_dict(data)


def test_servo_absent_leaves_the_dump_and_fingerprint_unchanged():
    from sim.scenario import scenario_from_dict
    from sim.simulate import store_record

    plain = scenario_from_dict(dict(BASE))
    assert "servo" not in plain.model_dump(mode="json")
    steered = scenario_from_dict({**BASE, "servo": {"tracker": "improved-meanshift"}})
    assert steered.model_dump(mode="json")["servo"]["tracker"] == "improved-meanshift"
    assert store_record(plain)["fingerprint"] != store_record(steered)["fingerprint"]
    # an existing scene's store fingerprint, pinned. It changed once, on purpose, when
    # `detector.gate_tracking = true` became `detector.gate_mode = "oracle-truth"` (the
    # frames are bit-identical; stores made before must be simulated again): was 021df88a20b09831
    from sim import catalog

    assert store_record(catalog.load("elf4_hover_100m"))["fingerprint"] == "9687766a1b6b0282"


def test_dataset_with_workers_refuses_a_servo_scene_before_writing(tmp_path, cli):
    from sim.dataset import make_dataset

    spec = tmp_path / "ds.toml"
    # seed 6 draws hover, hover, then the servo scene: nothing of the first two is written either
    spec.write_text('sequences = 3\nframes = 2\nseed = 6\nscenes = ["elf4_hover_100m", "elf4_weave_servo"]\n')
    with pytest.raises(ValueError, match=r"sequence 2 \(scene elf4_weave_servo\): servo: a closed-loop scene runs "
                                         r"in order in one process.*drop --workers/--scheduler"):
        make_dataset(spec, tmp_path / "out", workers=2, progress=False)
    assert not (tmp_path / "out").exists()
    r = cli("dataset", spec, "--out", tmp_path / "out", "--workers", "2", "--quiet")
    assert r.returncode == 2 and "scene elf4_weave_servo" in r.stderr and not (tmp_path / "out").exists()
