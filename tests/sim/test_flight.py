"""Flights: speeds honoured, coordinated bank, hover wobble, seeding, sensor geometry,
frame timing, and errors that name the field."""
import math

import numpy as np
import pytest

from sim import flight as F
from sim.flight import FlightConfig, Trajectory
from sim.camera import Camera
from sim.pose import rotation_ypr, ypr_from_rotation
from sim.scenario import ScenarioError, SensorConfig, scenario_from_dict

BASE = {"sensor": {}, "laser": {}, "detector": {"gate_tracking": True}, "atmosphere": {}, "target": {"model": "elf4"}}  # gate follows: any range
SENSOR = SensorConfig()
IFOV = math.radians(1.8) / 64


def pixel_to_world(sensor, px, range_m):
    return Camera.from_sensor(sensor).point_at(px, range_m)


def world_to_pixel(sensor, points):
    return Camera.from_sensor(sensor).project(points)


def scn(flight=None, **sections):
    d = {**BASE, **sections}
    if flight is not None:
        d["flight"] = flight
    return scenario_from_dict(d)


def traj(seed=0, **flight):
    return F.trajectory(scn(flight), seed=seed)


def _distance_per_second(tr, t0, t1, dt=1e-3):
    t = np.arange(t0, t1 + dt / 2, dt)
    p = tr.sample(t)["position_m"]
    return np.linalg.norm(np.diff(p, axis=0), axis=1).sum() / (t[-1] - t[0])


WAYPOINTS = [[0, 60, 50], [20, 70, 55], [35, 55, 52], [10, 45, 50], [-15, 60, 58]]


def test_waypoint_flight_honours_a_constant_speed():
    tr = traj(kind="waypoints", waypoints_m=WAYPOINTS, speed_m_s=5.0)
    L = tr._path.S[-1]
    for t0 in np.arange(0.0, L / 5.0 - 1.0, 1.7):  # one-second windows along the curvy path
        assert _distance_per_second(tr, t0, t0 + 1.0) == pytest.approx(5.0, rel=0.01)
    s = tr.sample(np.linspace(0.1, L / 5 - 0.1, 50))
    assert np.linalg.norm(s["velocity_m_s"], axis=1) == pytest.approx(5.0, rel=1e-9)
    # passes through every waypoint, then holds at the last
    at = tr.sample(tr._path.T)["position_m"]
    assert at == pytest.approx(np.array(WAYPOINTS, float), abs=1e-3)
    end = tr.sample([L / 5 + 3, L / 5 + 10])
    assert end["position_m"] == pytest.approx(np.array([WAYPOINTS[-1]] * 2, float), abs=1e-3)
    assert np.all(end["velocity_m_s"] == 0)


def test_waypoint_flight_honours_per_segment_speeds():
    speeds = [2.0, 8.0, 4.0, 6.0]
    tr = traj(kind="waypoints", waypoints_m=WAYPOINTS, segment_speeds_m_s=speeds)
    T = tr._path.T
    for k, v in enumerate(speeds):
        mid = (T[k] + T[k + 1]) / 2
        w = min(0.5, (T[k + 1] - T[k]) / 2 - 0.01)
        assert _distance_per_second(tr, mid - w, mid + w) == pytest.approx(v, rel=0.01)


def test_heading_and_forward_tilt_follow_the_velocity():
    tr = traj(kind="waypoints", waypoints_m=[[0, 51, 50], [50, 51, 50]], speed_m_s=10.0)
    p = tr.pose(1.0)
    assert p.yaw_deg == pytest.approx(-90.0)  # flying east, nose east
    # multirotor: tan(pitch) = -k v^2 / g with k = 0.025 /m: 14.3 deg nose down
    assert p.pitch_deg == pytest.approx(-math.degrees(math.atan(0.025 * 100 / F.G_M_S2)), abs=1e-6)
    assert p.roll_deg == pytest.approx(0.0, abs=1e-9)
    nose = p.rotation @ [0, 1, 0]
    assert nose[0] > 0.9 and nose[2] < 0  # east and down
    # stopping keeps the last heading
    assert tr.pose(100.0).yaw_deg == pytest.approx(-90.0)


def test_follow_pointing_looks_where_the_target_was():
    tr = traj(kind="turn", speed_m_s=4.0, radius_m=10.0, position_m=(0, 60, 50), yaw_deg=-90.0, follow_lag_s=0.25)
    for t in (0.1, 1.0, 3.7):
        assert tr.look_at(t) == pytest.approx(tr.sample([max(t - 0.25, 0)])["position_m"][0], abs=1e-9)
    with pytest.raises(ScenarioError, match="flight.follow_lag_s: not used by flight kind 'recede'"):
        traj(kind="recede", speed_m_s=10.0, follow_lag_s=0.1)


def test_held_heading_flies_sideways_and_tilts_along_the_velocity():
    # nose held east (yaw -90, side view for a sensor looking north) while flying north
    tr = traj(kind="waypoints", waypoints_m=[[0, 51, 50], [0, 91, 50]], speed_m_s=10.0, yaw_deg=-90.0)
    p = tr.pose(1.0)
    assert p.yaw_deg == pytest.approx(-90.0)
    # the drag tilt now goes to roll (velocity along the body's left-right axis), not pitch
    tilt = math.degrees(math.atan(0.025 * 100 / F.G_M_S2))
    assert abs(p.roll_deg) == pytest.approx(tilt, abs=1e-6)
    assert p.pitch_deg == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("direction, sign", [("left", -1), ("right", +1)])
@pytest.mark.parametrize("attitude", ["multirotor", "fixed-wing"])
def test_turn_bank_is_coordinated(direction, sign, attitude):
    v, r = 8.0, 25.0
    tr = traj(kind="turn", speed_m_s=v, radius_m=r, direction=direction, attitude=attitude, position_m=(0, 80, 50),
              yaw_deg=0.0)
    s = tr.sample(np.linspace(1.0, 30.0, 40))
    bank = math.degrees(math.atan(v * v / (F.G_M_S2 * r)))  # 14.6 deg
    assert s["roll_deg"] == pytest.approx(sign * bank * np.ones(40), abs=1e-6)  # right bank = right wing down
    assert np.linalg.norm(s["acceleration_m_s2"], axis=1) == pytest.approx(v * v / r)
    # a circle of radius r: centre 25 m to the side of the start
    c = np.array([0 + sign * r, 80.0])
    assert np.linalg.norm(s["position_m"][:, :2] - c, axis=1) == pytest.approx(r)
    assert _distance_per_second(tr, 3.0, 4.0) == pytest.approx(v, rel=1e-3)


def test_alternate_turns_bank_both_ways_and_continue():
    v, r = 5.0, 10.0
    tr = traj(kind="turn", speed_m_s=v, radius_m=r, direction="alternate", turn_angle_deg=90, straight_m=10.0,
              yaw_deg=0.0, position_m=(0, 80, 50))
    cycle = (10.0 + r * math.pi / 2) / v
    t = np.arange(0.0, 4 * cycle, 0.01)
    s = tr.sample(t)
    bank = math.degrees(math.atan(v * v / (F.G_M_S2 * r)))
    assert s["roll_deg"].min() == pytest.approx(-bank) and s["roll_deg"].max() == pytest.approx(bank)
    # continuous path, constant speed, and after left + right the heading is back to north
    step = np.linalg.norm(np.diff(s["position_m"], axis=0), axis=1)
    assert step == pytest.approx(v * 0.01, rel=1e-3)
    assert tr.pose(2 * cycle + 0.5).yaw_deg == pytest.approx(0.0, abs=1e-6)
    assert tr.pose(cycle + 0.5).yaw_deg == pytest.approx(90.0, abs=1e-6)


def test_hover_sine_wobble_has_the_configured_amplitude():
    tr = traj(kind="hover", position_m=(0, 51, 50), yaw_deg=-90, wobble_deg=(3.0, 2.0, 1.5), wobble="sine",
              wobble_hz=0.5)
    s = tr.sample(np.arange(0, 20, 0.005))
    assert np.max(np.abs(s["yaw_deg"] + 90)) == pytest.approx(3.0, rel=1e-3)
    assert np.max(np.abs(s["pitch_deg"])) == pytest.approx(2.0, rel=1e-3)
    assert np.max(np.abs(s["roll_deg"])) == pytest.approx(1.5, rel=1e-3)
    assert s["position_m"] == pytest.approx(np.array([[0, 51, 50]] * len(s["yaw_deg"]), float))


def test_hover_noise_wobble_and_wander_have_the_configured_rms():
    tr = traj(kind="hover", yaw_deg=90, wobble_deg=(4.0, 2.0, 2.0), wobble_hz=0.5, wander_m=0.3, wander_hz=0.2)
    s = tr.sample(np.arange(0, 4000, 0.05))
    # "noise": the RMS of a sinusoid of the amplitude, A / sqrt 2
    assert np.sqrt(np.mean((s["yaw_deg"] - 90) ** 2)) == pytest.approx(4.0 / math.sqrt(2), rel=0.1)
    dz = s["position_m"][:, 2] - 50.0
    assert np.sqrt(np.mean(dz ** 2)) == pytest.approx(0.3 / math.sqrt(2), rel=0.1)
    assert np.max(np.abs(s["position_m"][:, 1] - 51.0)) < 1.0  # drift stays small


def test_same_seed_same_flight():
    kw = dict(kind="hover", wobble_deg=(2.0, 1.0, 1.0), wander_m=0.2)
    t = np.linspace(0, 30, 301)
    a, b, c = (traj(seed=s, **kw).sample(t) for s in (7, 7, 8))
    for k in a:
        assert np.array_equal(a[k], b[k])
    assert not np.allclose(a["roll_deg"], c["roll_deg"])
    # the flight is a function of time: order and batching do not matter
    tr = traj(seed=7, **kw)
    rev = tr.sample(t[::-1])
    assert rev["roll_deg"][::-1] == pytest.approx(a["roll_deg"], rel=1e-12, abs=1e-12)
    batch = tr.poses(t[100:130])
    alone = traj(seed=7, **kw).pose(t[123])
    assert np.array_equal(batch[23].matrix, alone.matrix)  # bit-identical, whatever the split


def test_pixel_geometry_round_trips_and_matches_the_ifov():
    c = (SENSOR.pixels - 1) / 2
    p = pixel_to_world(SENSOR, (c, c), 51.0)
    assert p == pytest.approx([0.0, 51.0, 50.0])  # the optical axis hits look_at
    right = pixel_to_world(SENSOR, (c + 1, c), 51.0)
    assert right[0] > 0 and np.linalg.norm(right - p) == pytest.approx(51 * IFOV, rel=1e-3)  # 2.5 cm, east
    below = pixel_to_world(SENSOR, (c, c + 1), 51.0)
    assert below[2] < 50  # rows grow downwards
    pts = np.array([pixel_to_world(SENSOR, q, 300.0) for q in [(0, 0), (63, 0), (10.25, 40.5), (-3, 70)]])
    px, _ = world_to_pixel(SENSOR, pts)
    assert px == pytest.approx(np.array([(0, 0), (63, 0), (10.25, 40.5), (-3, 70)], float), abs=1e-9)
    # the image edges are -0.5 and N - 0.5: exactly the field of view
    e0, e1 = (pixel_to_world(SENSOR, (x, c), 1.0) - np.array(SENSOR.position_m) for x in (-0.5, 63.5))
    assert math.degrees(math.acos(e0 @ e1)) == pytest.approx(1.8, rel=1e-9)


def test_drift_reaches_the_edge_of_the_field_at_the_right_time():
    v, R = 2.0, 60.0
    tr = traj(kind="drift", end_px=(63.5, 31.5), range_m=R, speed_m_s=v)
    p0 = tr.pose(0.0)
    assert world_to_pixel(SENSOR, p0.position_m[None])[0][0] == pytest.approx([31.5, 31.5], abs=1e-9)
    assert p0.range_m == pytest.approx(R)
    p_edge = pixel_to_world(SENSOR, (63.5, 31.5), R)
    t_edge = np.linalg.norm(p_edge - p0.position_m) / v  # 32 px x 2.9 cm / 2 m/s = 0.47 s
    assert world_to_pixel(SENSOR, tr.pose(t_edge).position_m[None])[0][0] == pytest.approx([63.5, 31.5], abs=1e-6)
    assert world_to_pixel(SENSOR, tr.pose(2 * t_edge).position_m[None])[0][0, 0] > 64  # and out
    # drifting right = east, side-on (the chord between two points at 60 m is 0.45 deg off east)
    assert tr.pose(0.2).yaw_deg == pytest.approx(-90.45, abs=0.01)


@pytest.mark.parametrize("kind, r0, r1", [("approach", 1500.0, 100.0), ("recede", 100.0, 1500.0),
                                          ("recede", 700.0, 1200.0)])
def test_approach_and_recede_along_the_line_of_sight(kind, r0, r1):
    v = 10.0
    tr = traj(kind=kind, speed_m_s=v, start_range_m=r0, end_range_m=r1, los_px=(20.0, 40.0))
    T = abs(r1 - r0) / v
    ts = np.linspace(0, T, 7)
    poses = tr.poses(ts)
    assert [p.range_m for p in poses] == pytest.approx(list(r0 + np.sign(r1 - r0) * v * ts), rel=1e-9)
    px, _ = world_to_pixel(SENSOR, np.array([p.position_m for p in poses]))
    assert px == pytest.approx(np.array([[20.0, 40.0]] * 7), abs=1e-6)
    assert tr.pose(T + 50).range_m == pytest.approx(r1)  # holds at the end


def test_default_approach_recede_ranges_span_100_m_to_1500_m():
    assert FlightConfig(kind="approach", speed_m_s=10).ranges_m == (1500.0, 100.0)
    assert FlightConfig(kind="recede", speed_m_s=10).ranges_m == (100.0, 1500.0)


def test_frame_mid_times():
    s = scn({"kind": "hover"}, detector={"pulses_per_frame": 200}, run={"frames": 4})
    assert s.frame_time_s == pytest.approx(0.01)
    assert F.frame_times(s) == pytest.approx([0.005, 0.015, 0.025, 0.035])
    assert F.frame_times(s, 2, start=10) == pytest.approx([0.105, 0.115])


def test_no_flight_is_static_at_the_target_pose():
    s = scn(target={"model": "elf4", "position_m": [1, 60, 52], "orientation_deg": [-90, 5, 2]})
    assert s.flight is None
    p = F.trajectory(s).pose(3.0)
    assert p.position_m == pytest.approx([1, 60, 52]) and (p.yaw_deg, p.pitch_deg, p.roll_deg) == (-90, 5, 2)
    assert p.matrix[:3, :3] == pytest.approx(rotation_ypr(-90, 5, 2))
    assert ypr_from_rotation(p.rotation) == pytest.approx((-90, 5, 2))


def test_hover_defaults_to_the_target_position_and_yaw():
    s = scn({"kind": "hover"}, target={"model": "elf4", "position_m": [2, 70, 55], "orientation_deg": [90, 0, 0]})
    p = F.trajectory(s).pose(1.0)
    assert p.position_m == pytest.approx([2, 70, 55]) and p.yaw_deg == pytest.approx(90.0)


def test_pointing_schedule_and_function():
    tr = traj(kind="hover", look_at_schedule=[(0.0, 0, 51, 50), (10.0, 10, 51, 50)])
    assert tr.look_at(5.0) == pytest.approx([5, 51, 50])
    assert tr.look_at(-1.0) == pytest.approx([0, 51, 50]) and tr.look_at(20.0) == pytest.approx([10, 51, 50])
    assert tr.pose(2.5).look_at_m == pytest.approx([2.5, 51, 50])
    fn = Trajectory(None, sensor=SENSOR, look_at_fn=lambda t: (t, 100.0, 50.0))
    assert fn.pose(3.0).look_at_m == pytest.approx([3.0, 100.0, 50.0])


def test_fixed_wing_pitch_is_the_flight_path_angle():
    tr = traj(kind="waypoints", waypoints_m=[[0, 100, 50], [100, 100, 60]], speed_m_s=15.0, attitude="fixed-wing")
    assert tr.pose(2.0).pitch_deg == pytest.approx(math.degrees(math.atan2(10, 100)), abs=1e-6)
    up = traj(kind="waypoints", waypoints_m=[[0, 100, 50], [100, 100, 60]], speed_m_s=15.0, attitude="upright",
              yaw_deg=None)
    assert up.pose(2.0).pitch_deg == 0 and up.pose(2.0).yaw_deg == 0


BAD = [
    ({"kind": "turn", "speed_m_s": -1, "radius_m": 5}, "flight.speed_m_s: must be > 0, got -1"),
    ({"kind": "turn", "speed_m_s": 0, "radius_m": 5}, "flight.speed_m_s: must be > 0, got 0"),
    ({"kind": "turn", "speed_m_s": 5}, "flight.radius_m: required for flight kind 'turn'"),
    ({"kind": "turn", "speed_m_s": 5, "radius_m": -2}, "flight.radius_m: must be > 0"),
    ({"kind": "hover", "speed_m_s": 5}, "flight.speed_m_s: not used by flight kind 'hover'"),
    ({"kind": "glide"}, "flight.kind: input should be"),
    ({"speed_m_s": 5}, "flight.kind: required field is missing"),
    ({"kind": "hover", "altitude": 3}, "flight.altitude: unknown key"),
    ({"kind": "hover", "wobble_deg": [1, -1, 0]}, "flight.wobble_deg: amplitudes must be >= 0"),
    ({"kind": "hover", "wobble_hz": 0}, "flight.wobble_hz: must be > 0"),
    ({"kind": "hover", "wobble": "jitter"}, "flight.wobble"),
    ({"kind": "waypoints", "waypoints_m": [[0, 0, 0]], "speed_m_s": 1}, "flight.waypoints_m: needs at least 2"),
    ({"kind": "waypoints", "waypoints_m": [[0, 0, 0], [0, 0, 0]], "speed_m_s": 1}, "flight.waypoints_m: waypoint 1 repeats"),
    ({"kind": "waypoints", "waypoints_m": [[0, 0, 0], [1, 0]], "speed_m_s": 1}, "flight.waypoints_m[1]"),
    ({"kind": "waypoints", "waypoints_m": [[0, 0, 0], [1, 0, 0]]}, "flight.speed_m_s: give exactly one of"),
    ({"kind": "waypoints", "waypoints_m": [[0, 0, 0], [1, 0, 0]], "segment_speeds_m_s": [1, 2]},
     "flight.segment_speeds_m_s: needs one speed per leg (1), got 2"),
    ({"kind": "waypoints", "waypoints_m": [[0, 0, 0], [1, 0, 0]], "segment_speeds_m_s": [-1]},
     "flight.segment_speeds_m_s[0]: must be > 0"),
    ({"kind": "drift", "speed_m_s": 1}, "flight.end_px: required for flight kind 'drift'"),
    ({"kind": "approach", "speed_m_s": 1, "start_range_m": 100, "end_range_m": 900},
     "flight.end_range_m: an approach must end nearer"),
    ({"kind": "recede", "speed_m_s": 1, "start_range_m": 1600}, "flight.end_range_m: a recede must end farther"),
    ({"kind": "hover", "look_at_schedule": [[1, 0, 51, 50], [1, 0, 52, 50]]}, "flight.look_at_schedule: needs"),
]


@pytest.mark.parametrize("flight, message", BAD)
def test_bad_flight_names_the_field(flight, message):
    with pytest.raises(ScenarioError) as exc:
        scn(flight)
    assert message in str(exc.value)


def test_bad_target_fields_name_the_field():
    for target, msg in [({"model": "elf4", "propeller_rpm": -5}, "target.propeller_rpm: must be >= 0"),
                        ({"model": "elf4", "body_reflectance": 1.5}, "target.body_reflectance: must be <= 1"),
                        ({"model": "elf4", "propeller_blur": "smear"}, "target.propeller_blur")]:
        with pytest.raises(ScenarioError, match=msg):
            scenario_from_dict({**BASE, "target": target})


def test_flight_survives_a_round_trip_through_the_scenario():
    from sim.scenario import with_overrides

    s = scn({"kind": "waypoints", "waypoints_m": WAYPOINTS, "speed_m_s": 5.0})
    s2 = with_overrides(s, **{"flight.speed_m_s": 3.0})
    assert s2.flight.speed_m_s == 3.0 and s2.flight.waypoints_m == s.flight.waypoints_m
