"""Laser power fields a user recognises (pulse_energy_j, average_power_w) and the bad
input of the new physics fields: one line naming the field, exit 2 at the CLI."""
import math

import pytest

from sim.scenario import ScenarioError, scenario_from_dict, with_overrides

GOOD = {"sensor": {}, "laser": {}, "detector": {}, "atmosphere": {}, "target": {"model": "plate"}}
TAU_S = 5e-9
K_GAUSS = math.sqrt(math.pi / (4 * math.log(2)))  # 1.0645


def scn(**laser):
    return scenario_from_dict({**GOOD, "laser": laser})


def test_pulse_energy_gives_the_peak_power_of_the_gaussian_pulse():
    s = scn(pulse_energy_j=0.5e-3)
    assert s.laser.peak_power_w == pytest.approx(0.5e-3 / (K_GAUSS * TAU_S), rel=1e-12)  # 93.9 kW
    assert s.laser.peak_power_w == pytest.approx(93_944, rel=1e-4)
    assert s.laser.pulse_energy_j == pytest.approx(0.5e-3, rel=1e-14)
    assert s.laser.average_power_w == pytest.approx(10.0, rel=1e-14)


def test_average_power_is_energy_times_repetition_rate():
    s = scn(average_power_w=10.0, repetition_hz=10_000.0, pulse_width_ns=2.0)
    assert s.laser.pulse_energy_j == pytest.approx(1e-3, rel=1e-14)
    assert s.laser.peak_power_w == pytest.approx(1e-3 / (K_GAUSS * 2e-9), rel=1e-12)


def test_the_dump_holds_the_canonical_peak_power_and_round_trips():
    s = scn(pulse_energy_j=2e-6)
    d = s.model_dump(mode="json")["laser"]
    assert "pulse_energy_j" not in d and "average_power_w" not in d
    again = scenario_from_dict({**GOOD, **{k: v for k, v in s.model_dump(mode="json").items() if k in GOOD}})
    assert again.laser.pulse_energy_j == s.laser.pulse_energy_j
    # the default scenario's laser dump is unchanged by the new fields
    assert list(scn().model_dump()["laser"]) == ["wavelength_nm", "peak_power_w", "pulse_width_ns", "repetition_hz",
                                                 "divergence_deg", "transmission", "profile"]


def test_an_override_replaces_the_power_given_before():
    s = with_overrides(scn(peak_power_w=10.0), **{"laser.pulse_energy_j": 1e-6})
    assert s.laser.pulse_energy_j == pytest.approx(1e-6, rel=1e-14)
    s = with_overrides(s, **{"laser.average_power_w": 0.2})
    assert s.laser.pulse_energy_j == pytest.approx(1e-5, rel=1e-14)


BAD = [
    ({"laser": {"pulse_energy_j": 1e-6, "peak_power_w": 10.0}},
     "laser.pulse_energy_j: give only one of laser.peak_power_w, laser.pulse_energy_j, laser.average_power_w (got peak_power_w and pulse_energy_j)"),
    ({"laser": {"average_power_w": 1.0, "pulse_energy_j": 1e-6}}, "laser.average_power_w: give only one of"),
    ({"laser": {"pulse_energy_j": -1e-6}}, "laser.pulse_energy_j: must be finite and > 0, got -1e-06"),
    ({"laser": {"average_power_w": "lots"}}, "laser.average_power_w: must be a number, got 'lots'"),
    ({"atmosphere": {"lidar_ratio_sr": -50}}, "atmosphere.lidar_ratio_sr: must be > 0, got -50"),
    ({"atmosphere": {"ground_albedo": 1.5}}, "atmosphere.ground_albedo: must be <= 1"),
    ({"atmosphere": {"sky_distribution": "perez"}}, "atmosphere.sky_distribution"),
    ({"sensor": {"focus_distance_m": 0}}, "sensor.focus_distance_m: must be > 0, got 0"),
    ({"sensor": {"filter_transmission": 0}}, "sensor.filter_transmission: must be > 0"),
]


@pytest.mark.parametrize("bad,message", BAD)
def test_bad_physics_fields_name_the_field(bad, message):
    with pytest.raises(ScenarioError, match="^<dict>: " + message.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.")):
        scenario_from_dict({**GOOD, **bad})


@pytest.mark.parametrize("section,body,message", [
    ("atmosphere", "lidar_ratio_sr = -50", "atmosphere.lidar_ratio_sr: must be > 0"),
    ("laser", "pulse_energy_j = 1e-6\npeak_power_w = 10.0", "laser.pulse_energy_j: give only one of"),
    ("sensor", "focus_distance_m = 0", "sensor.focus_distance_m: must be > 0"),
])
def test_cli_exits_2_naming_the_field(tmp_path, cli, section, body, message):
    sections = {"sensor": "", "laser": "", "detector": "", "atmosphere": "", section: body}
    text = "".join(f"[{k}]\n{v}\n" for k, v in sections.items()) + "[target]\nmodel = 'plate'\n"
    p = tmp_path / "bad.toml"
    p.write_text(text)
    out = tmp_path / "store"
    r = cli("simulate", p, "--out", out)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], r.stderr
    assert not out.exists()
