"""Scenario schema: defaults, and every malformed input names its field."""
import math

import pytest

import sim
from sim.scenario import scenario_from_dict

GOOD = {"sensor": {}, "laser": {}, "detector": {}, "atmosphere": {}, "target": {"model": "plate"}}


def make(**sections):
    d = {k: dict(v) for k, v in GOOD.items()}
    for k, v in sections.items():
        if v is None:
            d.pop(k)
        else:
            d[k] = v
    return d


def test_defaults_are_the_papers_system():
    scn = scenario_from_dict(make())
    assert scn.sensor.fov_deg == 1.8 and scn.sensor.pixels == 64
    assert scn.sensor.ifov_rad == pytest.approx(math.radians(1.8) / 64)
    assert scn.sensor.ifov_rad == pytest.approx(0.4909e-3, rel=1e-3)
    assert scn.sensor.ifov_deg == pytest.approx(1.8 / 64, rel=1e-15)
    assert scn.sensor.pixel_solid_angle_sr == pytest.approx((math.radians(1.8) / 64) ** 2, rel=1e-12)
    assert scn.laser.wavelength_nm == 1064 and scn.laser.repetition_hz == 20e3
    assert scn.detector.bin_width_m == pytest.approx(0.0749481145, rel=1e-9)  # c * 500 ps / 2
    assert scn.detector.n_bins == 400 == round(scn.detector.gate_width_m / scn.detector.bin_width_m)
    # E_p = 1.0645 P tau (docs/physics.md#laser-pulse)
    assert scn.laser.peak_power_w == 10.0
    assert scn.laser.pulse_energy_j == pytest.approx(1.0645 * 10 * 5e-9, rel=1e-4)
    assert scn.frame_time_s == pytest.approx(200 / 20e3)


BAD = [
    (make(laser=None), "laser: required section is missing"),
    (make(laser={"pulse_width_ns": -5}), "laser.pulse_width_ns: must be > 0, got -5"),
    (make(laser={"peak_power_w": 0}), "laser.peak_power_w: must be > 0"),
    (make(sensor={"fov_deg": 120}), "sensor.fov_deg: must be < 90"),
    (make(sensor={"fov_deg": "wide"}), "sensor.fov_deg"),
    (make(sensor={"pixels": 64.5}), "sensor.pixels"),
    (make(detector={"pde": 1.5}), "detector.pde: must be <= 1"),
    (make(detector={"dark_count_rate_hz": -1}), "detector.dark_count_rate_hz: must be >= 0"),
    (make(detector={"timing_jitter_ps": -3}), "detector.timing_jitter_ps: must be >= 0"),
    (make(detector={"gate_width_m": 0.01}), "detector.gate_width_m: gate shorter than one TDC bin"),
    (make(detector={"gate_width_m": -10}), "detector.gate_width_m: must be > 0"),
    (make(detector={"gate_start_m": 7480}), "detector.gate_width_m: gate ends at"),
    (make(target={"model": "ufo"}), "target.model: unknown target model 'ufo'"),
    (make(target={}), "target.model: give exactly one of"),
    (make(target={"mesh": "/nonexistent/drone.stl"}), "target.mesh: file does not exist"),
    (make(target={"model": "plate", "colour": "red"}), "target.colour: unknown key"),
    (make(target={"model": "elf4", "width_m": 3.0}), "target.width_m: only used by models building, tree-line, got model 'elf4'"),
    (make(target={"model": "plate", "height_m": 2.0}), "target.height_m: only used by models building, tree-line, got model 'plate'"),
    (make(target={"model": "building", "layout_seed": 1}), "target.layout_seed: only used by model tree-line, got model 'building'"),
    (make(atmosphere={"sky": "stormy"}), "atmosphere.sky"),
    (make(atmosphere={"visibility_km": 0}), "atmosphere.visibility_km: must be > 0"),
    (make(sensor={"look_at_m": [0, 0, 50]}), "sensor.look_at_m: must differ from position_m"),
    (make(run={"frames": 0}), "run.frames: must be >= 1"),
    (make(bogus={}), "bogus: unknown key"),
]


@pytest.mark.parametrize("data,message", BAD, ids=[m.split(":")[0] + str(i) for i, (_, m) in enumerate(BAD)])
def test_malformed_scenarios_name_the_field(data, message):
    with pytest.raises(sim.ScenarioError) as exc:
        scenario_from_dict(data)
    assert message in str(exc.value)


def test_toml_file_errors(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("[sensor\nfov_deg = 1.8\n")
    with pytest.raises(sim.ScenarioError, match="TOML syntax error"):
        sim.load_scenario(p)
    with pytest.raises(sim.ScenarioError, match="does not exist"):
        sim.load_scenario(tmp_path / "missing.toml")


def test_relative_mesh_path_resolves_against_scenario_dir(tmp_path, scene_file):
    p = scene_file("s.toml", """
        [target]
        mesh = "box.stl"
    """)
    scn = sim.load_scenario(p)
    assert scn.target.mesh == tmp_path / "box.stl"
    assert scn.name == "s"


def test_cli_exits_2_with_one_line(tmp_path, cli):
    p = tmp_path / "bad.toml"
    p.write_text("[sensor]\n[laser]\npulse_width_ns = -5\n[detector]\n[atmosphere]\n[target]\nmodel = 'plate'\n")
    out = tmp_path / "store"
    r = cli("simulate", p, "--out", out)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "laser.pulse_width_ns: must be > 0" in lines[0]
    assert "Traceback" not in r.stderr
    assert not out.exists()
    r = cli("inspect", tmp_path / "nothing-here")
    assert r.returncode == 2 and r.stderr.startswith("error: ") and "does not exist" in r.stderr
