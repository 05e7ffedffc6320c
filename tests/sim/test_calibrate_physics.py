"""gmapd calibrate with the added physics on: the CIE sky in the look direction, the haze
backscatter counted as laser photons (it scales with the energy), and the several optima
that backscatter makes possible (reported; ``[bounds]`` picks one)."""
import math

import numpy as np
import pytest

from sim import backscatter as haze
from sim import calibrate as cal
from sim import catalog, radiometry
from sim.atmosphere import extinction_per_m
from sim.scenario import with_overrides


@pytest.fixture(scope="module")
def base():
    return catalog.load("elf4_hover_100m")   # sensor 50 m up, looking horizontally, overcast


def test_cie_horizon_is_three_sevenths_of_the_uniform_dome(base):
    """Looking at the horizon (el = 0) the CIE overcast sky is L_z / 3 = (3/7) E_h / pi; a
    vertical surface facing the sensor gets L_z (pi/6 + 4/9) + rho_g E_h / 2."""
    cie = with_overrides(base, **{"atmosphere.sky_distribution": "cie", "atmosphere.ground_albedo": 0.3})
    l_uni, lit_uni = cal.ambient_light(base)
    assert lit_uni == l_uni
    l, lit = cal.ambient_light(cie)
    e_h = math.pi * l_uni                          # the uniform dome carries E_h
    l_z = 9 * e_h / (7 * math.pi)
    assert l == pytest.approx(3 / 7 * l_uni, rel=1e-12)
    assert lit * math.pi == pytest.approx(l_z * (math.pi / 6 + 4 / 9) + 0.3 * e_h / 2, rel=1e-12)
    ratio = cal.pixel_background_rate_hz(cie, coverage=0.0) / cal.pixel_background_rate_hz(base, coverage=0.0)
    assert float(ratio) == pytest.approx(3 / 7, rel=1e-12)


def test_backscatter_is_counted_as_laser_photons(base):
    """With backscatter on a sky pixel's laser photons are the closed-form shell integral
    over the gate centred on the target; a pixel covered to c keeps the air in front and
    1 - c of the air behind; off, nothing is added (the earlier numbers exactly)."""
    on = with_overrides(base, **{"atmosphere.backscatter": True})
    r = 51.0
    g0 = r - on.detector.gate_width_m / 2
    g1 = g0 + on.detector.n_bins * on.detector.bin_width_m   # K whole TDC bins
    kw = dict(intensity_j_per_sr=radiometry.scenario_intensity_j_per_sr(on),
              extinction_per_m=extinction_per_m(3.0, 1064.0), lidar_ratio_sr=50.0,
              photons_per_exposure=radiometry.scenario_photons_per_exposure(on))
    front = haze.photons_per_shell(g0, r, **kw)
    behind = haze.photons_per_shell(r, g1, **kw)
    assert cal.calibration_gate_m(on, r) == pytest.approx((g0, g1), rel=1e-12)
    sky = cal.pixel_backscatter_photons(on, range_m=r, coverage=0.0)
    assert float(sky) == pytest.approx(front + behind, rel=1e-12)
    c = np.array([0.25, 1.0])
    got = cal.pixel_signal_photons(on, range_m=r, reflectance=0.5, coverage=c)
    plain = cal.pixel_signal_photons(base, range_m=r, reflectance=0.5, coverage=c)
    np.testing.assert_allclose(got - plain, front + (1 - c) * behind, rtol=1e-10)
    assert float(cal.pixel_backscatter_photons(base, range_m=r, coverage=0.0)) == 0.0
    e = dict(z=3.0, pulses=200, coverage=0.5, range_m=r, reflectance=0.48)
    assert cal._contrast(on, e, "c").sky_signal_photons == pytest.approx(front + behind, rel=1e-12)
    assert cal._contrast(base, e, "c").sky_signal_photons == 0.0


def test_haze_makes_two_optima_and_bounds_pick_one(base):
    """With backscatter the contrast rises with the energy, then falls once the haze fires
    every sky pixel: a stated contrast is met twice. The fit reports the other optimum;
    bounds below the haze-blinded branch leave one, inside them."""
    on = with_overrides(base, **{"atmosphere.backscatter": True, "detector.gate_mode": "oracle-truth"})
    e = dict(z=3.0, z_sigma=1.0, pulses=200, coverage=0.5, range_m=51.0, reflectance=0.48)
    c = cal._contrast(on, e, "contrast[0]")
    free = cal.fit(cal.Observations(on, ("pulse_energy_j",), contrasts=[c], source="test"))
    found = [free.values["pulse_energy_j"]] + [v["pulse_energy_j"] for v, _ in free.alternatives]
    assert min(found) < 1e-7 < 1e-6 < max(found)   # the bright-sky and the haze-blinded branch
    hi = 1e-6
    bound = cal.fit(cal.Observations(on, ("pulse_energy_j",), contrasts=[c], source="test",
                                     bounds={"pulse_energy_j": (1e-12, hi)}))
    assert not bound.alternatives and bound.values["pulse_energy_j"] < hi
    a = bound.values["pulse_energy_j"] / on.laser.pulse_energy_j
    z = cal.contrast_z(cal.calibration_detector(on, 2), 200, a * c.signal_photons, c.background_rate_hz,
                       c.sky_rate_hz, a * c.sky_signal_photons)
    assert z == pytest.approx(3.0, abs=1e-3)
