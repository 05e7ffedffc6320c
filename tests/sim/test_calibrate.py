"""gmapd calibrate: maximum-likelihood recovery of pulse energy and background scale from
counts the real detector sampler draws, the pull statistic, the file formats, bad input."""
import math

import numpy as np
import pytest
from scipy import stats

from sim import calibrate as cal
from sim import catalog
from sim.detector import Detector

TRUE_E_SCALE = 2.7       # true pulse energy = 2.7 x the scene's (53 nJ -> 144 nJ)
TRUE_B_SCALE = 0.6       # true background = 0.6 x the scene's (2219 lux -> 1331 lux)
PULSES = 200


@pytest.fixture(scope="module")
def scn():
    # no crosstalk: the calibration law is per pixel (the sampler is then exact per pixel)
    s = catalog.load("elf4_hover_100m")
    return s.model_copy(update={"detector": s.detector.model_copy(update={"crosstalk_probability": 0.0})})


def _pixels(scn, coverage, range_m=100.0, rho=0.55):
    s = cal.pixel_signal_photons(scn, range_m=range_m, reflectance=rho, coverage=coverage)
    b = cal.pixel_background_rate_hz(scn, range_m=range_m, reflectance=rho, coverage=coverage)
    return s, b


def _draw(scn, s, b, seed):
    """Detection counts per pixel from the detector's own histogram sampler (defect-free),
    the signal in the centre bin as the calibration model puts it."""
    det = cal.calibration_detector(scn, s.size)
    cube = np.zeros((1, s.size, det.n_bins))
    cube[0, :, det.n_bins // 2] = TRUE_E_SCALE * s
    hist = det.sample_histogram(cube, TRUE_B_SCALE * b[None, :], np.random.default_rng(seed))
    return hist.sum(axis=-1)[0].astype(float)


def _observations(scn, seed, n_target=40, n_sky=200):
    cov = np.linspace(0.05, 1.0, n_target)
    s, b = _pixels(scn, cov)
    n_t = _draw(scn, s, b, seed)
    sky_b = cal.pixel_background_rate_hz(scn, coverage=np.zeros(n_sky))
    n_s = _draw(scn, np.zeros(n_sky), sky_b, seed + 10_000)
    return cal.Observations(scn, ("pulse_energy_j", "background_scale"), [
        cal.PixelSet("target", n_t, np.full(n_target, PULSES), s, b),
        cal.PixelSet("sky", n_s, np.full(n_sky, PULSES), np.zeros(n_sky), sky_b)], source="test")


def test_detection_probability_is_the_first_photon_law(scn):
    """Without jitter, 1 - exp(-(eta S + (eta B + DCR) K dt)) exactly; with 300 ps jitter
    only the background jittered out of the gate's two ends is lost (< 1e-3 relative)."""
    s = np.array([0.0, 1.0, 10.0])
    b = np.array([1e6, 5e6, 2e7])
    sharp = scn.model_copy(update={"detector": scn.detector.model_copy(update={"timing_jitter_ps": 0.0})})
    det = cal.calibration_detector(sharp, 3)
    closed = 1 - np.exp(-(det.efficiency * s + (det.efficiency * b + scn.detector.dark_count_rate_hz) * det.gate_s))
    np.testing.assert_allclose(cal.detection_probability(det, s, b), closed, rtol=1e-12)
    jittered = cal.detection_probability(cal.calibration_detector(scn, 3), s, b)
    assert np.all(jittered < closed) and np.all(jittered > closed * (1 - 1e-3))


def test_recovers_energy_and_background_within_uncertainty(scn):
    obs = _observations(scn, seed=7)
    f = cal.fit(obs)
    e_true = TRUE_E_SCALE * scn.laser.pulse_energy_j
    assert f.converged
    for name, true in (("pulse_energy_j", e_true), ("background_scale", TRUE_B_SCALE)):
        pull = (math.log(f.values[name]) - math.log(true)) / f.log_sigma[name]
        assert abs(pull) < 3.5, (name, f.values[name], true, f.log_sigma[name])
        assert 0 < f.log_sigma[name] < 0.2  # the data do constrain it


def test_pulls_are_standard_normal(scn):
    """Over 24 fixed seeds the pulls (log fit - log true) / sigma of both parameters are
    N(0, 1): sum of squares ~ chi2(48), mean within 3 standard errors of 0."""
    pulls = []
    for seed in range(24):
        f = cal.fit(_observations(scn, seed=100 + seed, n_target=20, n_sky=100))
        pulls.append([(math.log(f.values["pulse_energy_j"]) - math.log(TRUE_E_SCALE * scn.laser.pulse_energy_j))
                      / f.log_sigma["pulse_energy_j"],
                      (math.log(f.values["background_scale"]) - math.log(TRUE_B_SCALE)) / f.log_sigma["background_scale"]])
    pulls = np.array(pulls)
    chi2 = float((pulls ** 2).sum())
    p = stats.chi2.sf(chi2, pulls.size)
    assert 1e-3 < p < 1 - 1e-3, (chi2, pulls.size)
    assert np.all(np.abs(pulls.mean(axis=0)) < 3 / math.sqrt(len(pulls))), pulls.mean(axis=0)


def test_a_wrong_background_is_detected(scn):
    """Holding the background at the scene's (1.0, true 0.6) biases the energy: the fit must
    move, a check that the background really enters the likelihood."""
    obs = _observations(scn, seed=3)
    held = cal.Observations(scn, ("pulse_energy_j",), obs.pixels, source="test")
    both, one = cal.fit(obs), cal.fit(held)
    assert abs(math.log(one.values["pulse_energy_j"] / both.values["pulse_energy_j"])) > 3 * both.log_sigma["pulse_energy_j"]


def test_stated_contrast_is_met(scn):
    """A stated contrast with z_sigma small returns the energy whose contrast is that z."""
    e = dict(z=8.0, z_sigma=0.01, pulses=1000, coverage=0.35, range_m=789.0, reflectance=0.55)
    c = cal._contrast(scn, e, "contrast[0]")
    obs = cal.Observations(scn, ("pulse_energy_j",), contrasts=[c], source="test")
    f = cal.fit(obs)
    a = f.values["pulse_energy_j"] / scn.laser.pulse_energy_j
    z = cal.contrast_z(cal.calibration_detector(scn, 2), 1000, a * c.signal_photons, c.background_rate_hz, c.sky_rate_hz)
    assert z == pytest.approx(8.0, abs=0.01)


def test_cli_fits_a_frame_and_mask_and_writes_a_fragment(scn, tmp_path, cli):
    """A measured frame (.npy) + mask (.png) through `gmapd calibrate`: the fragment's
    values load as a scenario and match the library fit."""
    import cv2

    H = W = 16
    cov = np.zeros((H, W))
    cov[6:10, 5:11] = 1.0
    cov[5, 5:11] = 0.5
    s, b = _pixels(scn, cov.ravel(), range_m=60.0)
    sky = cov.ravel() == 0
    b[sky] = cal.pixel_background_rate_hz(scn, coverage=np.zeros(int(sky.sum())))
    counts = _draw(scn, s, b, seed=11).reshape(H, W)
    np.save(tmp_path / "frame.npy", counts)
    cv2.imwrite(str(tmp_path / "mask.png"), np.round(cov * 255).astype(np.uint8))
    (tmp_path / "obs.toml").write_text(
        'scenario = "elf4_hover_100m"\nfit = ["pulse_energy_j", "background_scale"]\n'
        f'[[frame]]\nintensity = "frame.npy"\nmask = "mask.png"\npulses = {PULSES}\nrange_m = 60.0\nreflectance = 0.55\n')
    r = cli("calibrate", tmp_path / "obs.toml", "--out", tmp_path / "frag.toml")
    assert r.returncode == 0, r.stderr
    assert "pulse_energy_j" in r.stdout and "+-" in r.stdout
    import tomllib

    frag = tomllib.loads((tmp_path / "frag.toml").read_text())
    e = frag["laser"]["pulse_energy_j"]
    lib = cal.fit(cal.load_observations(tmp_path / "obs.toml"))
    assert e == pytest.approx(lib.values["pulse_energy_j"], rel=1e-3)
    assert abs(math.log(e / (TRUE_E_SCALE * scn.laser.pulse_energy_j))) < 4 * lib.log_sigma["pulse_energy_j"]
    merged = catalog.load("elf4_hover_100m").model_dump(mode="json")
    merged["laser"] = {k: v for k, v in merged["laser"].items() if k != "peak_power_w"} | frag["laser"]
    merged["atmosphere"] |= frag["atmosphere"]
    from sim.scenario import Scenario

    assert Scenario.model_validate(merged).laser.pulse_energy_j == pytest.approx(e)


@pytest.mark.parametrize("body, field", [
    ('[[counts]]\ndetections = [3, 4]\npulses = 10\ncoverage = [0.0, 0.0]\nrange_m = 50\nreflectance = 0.5\n',
     "counts[0].coverage"),
    ('[[sky]]\ndetections = [3, 4]\npulses = 10\n', "counts: no target pixels"),
    ('[[sky]]\ndetections = [30, 4]\npulses = 10\n', "sky[0].detections"),
    ('[[contrast]]\nz = 5\ncoverage = 0.3\nrange_m = -4\nreflectance = 0.5\n', "contrast[0].range_m"),
    ('fit = ["pulse_energy_j"]\n[bounds]\npulse_energy_j = [1e-6, 1e-9]\n[[contrast]]\nz = 5\ncoverage = 0.3\nrange_m = 40\nreflectance = 0.5\n',
     "bounds.pulse_energy_j"),
])
def test_bad_observations_exit_2_naming_the_field(tmp_path, cli, body, field):
    (tmp_path / "obs.toml").write_text('scenario = "elf4_hover_100m"\n' + body)
    r = cli("calibrate", tmp_path / "obs.toml", "--out", tmp_path / "frag.toml")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and field in lines[0], r.stderr
    assert not (tmp_path / "frag.toml").exists()
