"""Validation before any output: non-finite numbers, geometry that cannot render and work
beyond this machine are rejected at load, naming the field; at the command line exit 2,
one ``error:`` line and no store."""
import math
import types
import typing

import pytest

import sim
from sim import scenario as S
from sim import workload
from sim.flight import FlightConfig
from sim.scenario import scenario_from_dict
from tests.conftest import run_cli

GOOD = {"sensor": {}, "laser": {}, "detector": {}, "atmosphere": {}, "target": {"model": "plate"}}
SECTIONS = {"sensor": S.SensorConfig, "laser": S.LaserConfig, "detector": S.DetectorConfig,
            "atmosphere": S.AtmosphereConfig, "target": S.TargetConfig, "render": S.RenderConfig,
            "servo": S.ServoConfig}


def make(**sections):
    d = {k: dict(v) for k, v in GOOD.items()}
    d.update(sections)
    return d


def _float_fields(model):
    """(name, kind, length) of every float field of ``model``: kind 'scalar' or 'vector'
    (a fixed tuple of floats, length its size)."""
    out = []
    for name, info in model.model_fields.items():
        ann = info.annotation
        args = [a for a in typing.get_args(ann) if a is not type(None)] if isinstance(ann, types.UnionType) or typing.get_origin(ann) is typing.Union else [ann]
        for a in args:
            if typing.get_origin(a) is typing.Annotated:
                a = typing.get_args(a)[0]
            if a is float:
                out.append((name, "scalar", 1))
            elif typing.get_origin(a) is tuple and typing.get_args(a) and all(x is float for x in typing.get_args(a)):
                out.append((name, "vector", len(typing.get_args(a))))
    return out


CASES = []
for sec, model in SECTIONS.items():
    for name, kind, n in _float_fields(model):
        for bad in (math.nan, math.inf, -math.inf):
            if (sec, name) == ("atmosphere", "visibility_km") and bad == math.inf:
                continue  # inf: no extinction (documented)
            value = bad if kind == "scalar" else tuple(bad if i == n - 1 else 1.0 for i in range(n))
            field = f"{sec}.{name}" + ("" if kind == "scalar" else f"[{n - 1}]")
            CASES.append((sec, name, value, field))


def test_every_float_field_is_covered():
    names = {(sec, name) for sec, name, _, _ in CASES}
    assert ("detector", "gate_width_m") in names and ("laser", "peak_power_w") in names
    assert ("sensor", "position_m") in names and ("sensor", "look_at_m") in names and ("target", "position_m") in names
    assert len(names) >= 45


@pytest.mark.parametrize("sec,name,value,field", CASES, ids=[f"{c[3]}={c[2]}" for c in CASES])
def test_non_finite_numbers_are_rejected_naming_the_field(sec, name, value, field):
    d = make()
    base = {"tracker": "range-gated"} if sec == "servo" else dict(d.get(sec, {}))
    d[sec] = {**base, name: value}
    with pytest.raises(sim.ScenarioError) as exc:
        scenario_from_dict(d)
    msg = str(exc.value)
    assert f"{field}: " in msg, msg
    if "must be a finite number" not in msg:  # nan fails a bound first: "must be > 0, got nan"
        assert "nan" in msg or "inf" in msg, msg


def test_visibility_inf_means_no_extinction_but_nan_is_rejected():
    assert scenario_from_dict(make(atmosphere={"visibility_km": math.inf})).atmosphere.visibility_km == math.inf
    with pytest.raises(sim.ScenarioError, match=r"atmosphere\.visibility_km: .*nan"):
        scenario_from_dict(make(atmosphere={"visibility_km": math.nan}))


FLIGHT_BAD = [
    ({"kind": "hover", "position_m": [0.0, math.nan, 50.0]}, "flight.position_m[1]"),
    ({"kind": "waypoints", "speed_m_s": 3.0, "waypoints_m": [[0.0, 51.0, 50.0], [0.0, math.inf, 50.0]]}, "flight.waypoints_m[1][1]"),
    ({"kind": "waypoints", "speed_m_s": math.inf, "waypoints_m": [[0.0, 51.0, 50.0], [0.0, 60.0, 50.0]]}, "flight.speed_m_s"),
    ({"kind": "hover", "wobble_deg": [0.0, -math.inf, 0.0]}, "flight.wobble_deg[1]"),
    ({"kind": "hover", "look_at_schedule": [[0.0, 0.0, 51.0, math.nan]]}, "flight.look_at_schedule[0][3]"),
    ({"kind": "hover", "wander_hz": math.nan}, "flight.wander_hz"),
]


@pytest.mark.parametrize("flight,field", FLIGHT_BAD, ids=[f for _, f in FLIGHT_BAD])
def test_non_finite_flight_values_are_rejected(flight, field):
    with pytest.raises(sim.ScenarioError) as exc:
        scenario_from_dict(make(flight=flight))
    assert f"{field}: " in str(exc.value), str(exc.value)


def test_non_finite_object_position_is_rejected():
    obj = {"name": "bird", "target": {"model": "sphere", "position_m": [1.0, 60.0, math.nan]}}
    with pytest.raises(sim.ScenarioError, match=r"objects\[0\]\.target\.position_m\[2\]: must be a finite number, got nan"):
        scenario_from_dict(make(objects=[obj]))


def test_flight_config_rejects_non_finite_by_itself():
    with pytest.raises(ValueError, match="finite"):
        FlightConfig(kind="hover", position_m=(0.0, 1.0, math.inf))


GEOMETRY_BAD = [
    (make(sensor={"position_m": [0.0, 51.0, 50.0], "look_at_m": [0.0, 100.0, 50.0]}),
     "target.position_m: the target is 0 m from the sensor (sensor.position_m); it must stay at least 1 m away"),
    (make(target={"model": "plate", "position_m": [0.0, 51.5, 50.0]}, sensor={"position_m": [0.0, 51.0, 50.0], "look_at_m": [0.0, 100.0, 50.0]}),
     "target.position_m: the target is 0.5 m from the sensor"),
    (make(target={"model": "plate", "position_m": [0.0, -51.0, 50.0]}),
     "target.position_m: the target is behind the sensor (sensor.position_m, looking at sensor.look_at_m) in every frame"),
    (make(target={"model": "plate", "position_m": [0.0, 200.0, 50.0]}),
     "detector.gate_width_m: the gate ends at 70 m (gate_start_m + gate_width_m), before the target (target.position_m) comes nearer than 200 m"),
    (make(target={"model": "plate", "position_m": [0.0, 20.0, 50.0]}),
     "detector.gate_start_m: the gate starts at 40 m, beyond the target (target.position_m), which is never farther than 20 m"),
    (make(flight={"kind": "waypoints", "speed_m_s": 2.0, "waypoints_m": [[0.0, 200.0, 50.0], [0.0, 210.0, 50.0]]}),
     "detector.gate_width_m: the gate ends at 70 m (gate_start_m + gate_width_m), before the target (flight.waypoints_m) comes nearer than 200 m"),
    (make(flight={"kind": "hover", "position_m": [0.0, -60.0, 50.0]}),
     "flight.position_m: the target is behind the sensor"),
    (make(flight={"kind": "recede", "speed_m_s": 5.0, "start_range_m": 0.5, "end_range_m": 60.0}),
     "flight.end_range_m: the target is 0.5"),
]


@pytest.mark.parametrize("data,message", GEOMETRY_BAD, ids=[m.split(":")[0] + str(i) for i, (_, m) in enumerate(GEOMETRY_BAD)])
def test_geometry_that_cannot_render_is_rejected_at_load(data, message):
    with pytest.raises(sim.ScenarioError) as exc:
        scenario_from_dict(data)
    assert message in str(exc.value), str(exc.value)
    assert "look_at_m: must differ" not in str(exc.value)


GEOMETRY_GOOD = [
    make(),  # the paper's geometry
    make(target={"model": "plate", "position_m": [0.0, 200.0, 50.0]}, detector={"gate_tracking": True}),
    make(target={"model": "plate", "position_m": [0.0, 200.0, 50.0]}, detector={"gate_start_m": 180.0}),
    make(target={"model": "plate", "position_m": [0.0, 73.0, 50.0]}),  # just beyond the gate end, its returns reach in
    # the target flies out of the gate and back: in it at some frames
    make(flight={"kind": "waypoints", "speed_m_s": 10.0, "waypoints_m": [[0.0, 51.0, 50.0], [0.0, 150.0, 50.0]]}, run={"frames": 2000}),
    # behind at first, then in front (the pointing follows a schedule)
    make(target={"model": "plate", "position_m": [0.0, 51.0, 50.0]},
         flight={"kind": "hover", "look_at_schedule": [[0.0, 0.0, -51.0, 50.0], [0.5, 0.0, 51.0, 50.0]]}, run={"frames": 100}),
]


@pytest.mark.parametrize("data", GEOMETRY_GOOD)
def test_renderable_geometry_is_accepted(data):
    scenario_from_dict(data)


def test_stored_scenarios_are_read_without_the_geometry_checks():
    bad = make(target={"model": "plate", "position_m": [0.0, 200.0, 50.0]})
    assert scenario_from_dict(bad, geometry=False).target.position_m == (0.0, 200.0, 50.0)


def test_the_run_estimate_grows_with_the_work():
    scn = scenario_from_dict(make())
    t = workload.frame_seconds(scn)
    assert workload.frame_seconds(S.with_overrides(scn, **{"sensor.pixels": 128})) > 3 * t
    assert workload.frame_seconds(S.with_overrides(scn, **{"render.spp": 1024})) > t
    one = S.with_overrides(scn, **{"run.frames": 1000})
    assert workload.check([one]) == pytest.approx(1000 * t)
    assert workload.check([one], workers=2) == pytest.approx(500 * t)
    long = S.with_overrides(scn, **{"run.frames": 1_000_000})
    with pytest.raises(ValueError, match=r"1000000 frames of 64 x 64 pixels at 64 spp would take about \d+ days here.*--yes"):
        workload.check([long])
    assert workload.check([long], yes=True) > 86400
    assert workload.human_seconds(90) == "1.5 min" and workload.human_seconds(5 * 86400) == "5 days"


def test_a_frame_beyond_memory_is_refused_even_with_yes():
    huge = scenario_from_dict(make(sensor={"pixels": 1024}, detector={"gate_width_m": 7000.0, "gate_start_m": 1.0}))
    if workload.memory_bytes() is None or workload.frame_bytes(huge) < workload.memory_bytes() / 2:
        pytest.skip("this machine holds a 1024 x 1024 x 46667-bin histogram")
    with pytest.raises(ValueError, match=r"one frame's histogram \(1024 x 1024 pixels x \d+ bins\) needs .* GiB"):
        workload.check([huge], yes=True)


# --- at the command line: exit 2, one line, nothing written --------------------------------

def _one_error_line(r, *needles):
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


CLI_BAD = [
    ("[detector]\ngate_width_m = inf\n", "detector.gate_width_m: must be a finite number, got inf"),
    ("[laser]\npeak_power_w = inf\n", "laser.peak_power_w: must be a finite number, got inf"),
    ("[target]\nposition_m = [0.0, nan, 50.0]\n", "target.position_m[1]: must be a finite number, got nan"),
    ("[target]\nposition_m = [0.0, 51.0, -inf]\n", "target.position_m[2]: must be a finite number, got -inf"),
    ("[sensor]\nposition_m = [0.0, 51.0, 50.0]\nlook_at_m = [0.0, 100.0, 50.0]\n", "target.position_m: the target is 0 m from the sensor"),
    ("[target]\nposition_m = [0.0, -51.0, 50.0]\n", "target.position_m: the target is behind the sensor"),
    ("[target]\nposition_m = [0.0, 300.0, 50.0]\n", "detector.gate_width_m: the gate ends at 70 m"),
    ("[run]\nframes = 5000000\n", "would take about"),
]


def _scene(tmp_path, body: str):
    sections = {"sensor": "", "laser": "", "detector": "", "atmosphere": "", "target": "model = 'plate'\n", "run": ""}
    head = None
    for line in body.splitlines(keepends=True):
        if line.startswith("[") and line.strip().endswith("]") and "," not in line:
            head = line.strip()[1:-1]
        else:
            sections[head] = line + sections[head]
    p = tmp_path / "scene.toml"
    p.write_text("".join(f"[{k}]\n{v}" for k, v in sections.items()))
    return p


@pytest.mark.parametrize("body,message", CLI_BAD, ids=[m.split(":")[0] + str(i) for i, (_, m) in enumerate(CLI_BAD)])
def test_simulate_rejects_before_writing(tmp_path, body, message):
    out = tmp_path / "store"
    r = run_cli("simulate", _scene(tmp_path, body), "--out", out, "--quiet")
    _one_error_line(r, message)
    assert not out.exists()


def test_a_long_run_names_its_duration_and_asks_for_yes(tmp_path):
    r = run_cli("simulate", _scene(tmp_path, ""), "--frames", "100000", "--out", tmp_path / "store")
    line = _one_error_line(r, "100000 frames of 64 x 64 pixels at 64 spp would take about", "--yes")
    assert " h " in line or " days " in line
    assert not (tmp_path / "store").exists()


def test_out_under_a_regular_file_is_named(tmp_path):
    f = tmp_path / "notes.txt"
    f.write_text("mine")
    scene = _scene(tmp_path, "")
    for args in (("simulate", scene, "--out", f / "store"),
                 ("simulate", scene, "--out", f),
                 ("bench", "--suite", "smoke", "--out", f / "o"),
                 ("view", tmp_path / "nostore", "--out", f / "v.png"),
                 ("export", tmp_path / "nostore", "--out", f / "e"),
                 ("figures", "--out", tmp_path, "--data", f)):
        r = run_cli(*args)
        _one_error_line(r, f"{f} is a file, not a directory")
    assert f.read_text() == "mine"
