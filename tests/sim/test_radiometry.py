"""Closed-form radiometry and the Kim atmosphere against hand-worked values (docs/physics.md#lidar-equation, #atmosphere)."""
import math

import numpy as np
import pytest

from sim import atmosphere, radiometry
from sim.constants import photon_energy_j
from sim.scenario import LaserConfig, SensorConfig


def test_photon_energy_at_1064():
    assert photon_energy_j(1064.0) == pytest.approx(1.867e-19, rel=1e-3)
    assert radiometry.photon_energy_j(532.0) == pytest.approx(2 * photon_energy_j(1064.0), rel=1e-12)


def test_gaussian_pulse_energy_and_photons():
    las = LaserConfig(peak_power_w=10.0, pulse_width_ns=5.0)
    assert las.pulse_energy_j == pytest.approx(1.0645 * 10.0 * 5e-9, rel=1e-4)
    # 0.5 mJ at 90 % transmission: 0.45e-3 / 1.867e-19 = 2.41e15 photons
    n = radiometry.photons_per_pulse(0.5e-3, 0.9, 1064.0)
    assert n == pytest.approx(0.45e-3 / 1.86696e-19, rel=1e-4)


@pytest.mark.parametrize("v_km, sigma_per_km", [(3.0, 0.759), (4.0, 0.512), (10.0, 0.166)])
def test_kim_extinction_model_values(v_km, sigma_per_km):
    assert atmosphere.extinction_per_m(v_km, 1064.0) * 1000 == pytest.approx(sigma_per_km, rel=2e-3)


@pytest.mark.parametrize("v_km, q", [(100.0, 1.6), (50.0, 1.3), (20.0, 1.3), (6.0, 1.3), (3.0, 0.82),
                                     (1.0, 0.5), (0.8, 0.3), (0.5, 0.0), (0.2, 0.0)])
def test_kim_exponent_branches(v_km, q):
    assert atmosphere.kim_exponent(v_km) == pytest.approx(q, abs=1e-12)


def test_kim_at_550nm_is_koschmieder_and_inf_is_clear():
    # at 550 nm the wavelength factor is 1: sigma = 3.912 / V for every q
    for v in (0.3, 2.0, 30.0, 80.0):
        assert atmosphere.extinction_per_m(v, 550.0) == pytest.approx(3.912 / v / 1000, rel=1e-12)
    assert atmosphere.extinction_per_m(math.inf) == 0.0
    assert atmosphere.transmission(1000.0, math.inf) == 1.0


def test_transmission_one_way():
    sigma = 0.759e-3
    assert atmosphere.transmission(1000.0, 3.0) == pytest.approx(math.exp(-sigma * 1000), rel=2e-3)
    r = np.array([0.0, 100.0, 1000.0])
    t = atmosphere.transmission(r, 3.0)
    assert t.shape == (3,) and t[0] == 1.0 and np.all(np.diff(t) < 0)


def test_kim_rejects_non_positive_visibility():
    with pytest.raises(ValueError, match="visibility_km"):
        atmosphere.extinction_per_m(0.0)


def test_beam_solid_angle_tophat_and_gaussian():
    half = math.radians(0.9)
    assert radiometry.beam_solid_angle_sr(1.8) == pytest.approx(2 * math.pi * (1 - math.cos(half)), rel=1e-12)
    assert radiometry.beam_solid_angle_sr(1.8) == pytest.approx(math.pi * half**2, rel=1e-4)
    # gaussian exp(-2 theta^2 / theta_e^2), truncated at 2 theta_e: pi theta_e^2 / 2 (1 - e^-8)
    g = radiometry.beam_solid_angle_sr(1.8, "gaussian")
    assert g == pytest.approx(math.pi * half**2 / 2 * (1 - math.exp(-8)), rel=1e-4)
    with pytest.raises(ValueError, match="laser.profile"):
        radiometry.beam_solid_angle_sr(1.8, "donut")


def test_beam_profile():
    half = math.radians(0.9)
    assert radiometry.beam_profile(0.99 * half, 1.8) == 1.0
    assert radiometry.beam_profile(1.01 * half, 1.8) == 0.0
    assert radiometry.beam_profile(half, 1.8, "gaussian") == pytest.approx(math.exp(-2), rel=1e-12)
    assert radiometry.beam_profile(2.01 * half, 1.8, "gaussian") == 0.0


def test_radiant_intensity():
    i0 = radiometry.radiant_intensity_j_per_sr(0.5e-3, 0.9, 1.8)
    assert i0 == pytest.approx(0.45e-3 / (2 * math.pi * (1 - math.cos(math.radians(0.9)))), rel=1e-12)


def test_lidar_equation_hand_worked():
    # I = 1 J/sr, R = 100 m, normal incidence, rho = 0.5, A = 0.01 m^2, Omega = 1e-6 sr,
    # eta = 0.8, no atmosphere: E = 1e-4 J/m^2, L = 0.5e-4 / pi J m^-2 sr^-1,
    # energy = L A Omega eta = 1.2732e-13 J -> / 1.86696e-19 J = 6.8199e5 photons
    n = radiometry.lidar_signal_photons(intensity_j_per_sr=1.0, range_m=100.0, incidence_rad=0.0,
                                        reflectance=0.5, aperture_area_m2=0.01, pixel_solid_angle_sr=1e-6,
                                        optics_transmission=0.8, wavelength_nm=1064.0)
    assert n == pytest.approx(0.5e-4 / math.pi * 0.01 * 1e-6 * 0.8 / 1.86696e-19, rel=1e-4)
    assert n == pytest.approx(6.8199e5, rel=1e-3)
    kw = dict(intensity_j_per_sr=1.0, reflectance=0.5, aperture_area_m2=0.01, pixel_solid_angle_sr=1e-6,
              optics_transmission=0.8, wavelength_nm=1064.0)
    # 1/R^2, cosine law and T^2
    assert radiometry.lidar_signal_photons(range_m=1000.0, incidence_rad=0.0, **kw) == pytest.approx(n / 100)
    assert radiometry.lidar_signal_photons(range_m=100.0, incidence_rad=math.radians(60), **kw) == pytest.approx(n / 2)
    assert radiometry.lidar_signal_photons(range_m=100.0, incidence_rad=0.0, transmission_one_way=0.5,
                                           **kw) == pytest.approx(n / 4)


def test_pixel_solid_angle_is_ifov_squared():
    ifov = math.radians(1.8) / 64
    assert ifov == pytest.approx(0.4909e-3, rel=1e-3)
    assert SensorConfig(fov_deg=1.8, pixels=64).pixel_solid_angle_sr == pytest.approx(ifov**2, rel=1e-12)


def test_solar_irradiance_and_overcast_sky_2219_lux():
    # E = 2219 / 110 = 20.173 W/m^2; E_lambda = 0.632 * 20.173 / 1000 = 1.27492e-2 W m^-2 nm^-1
    e = radiometry.solar_spectral_irradiance(2219.0)
    assert e == pytest.approx(0.632 * 2219.0 / 110.0 / 1000.0, rel=1e-12)
    assert e == pytest.approx(1.27492e-2, rel=1e-4)
    sky = radiometry.sky_model(2219.0, "overcast")
    assert sky.sky_radiance == pytest.approx(e / math.pi, rel=1e-12)
    assert sky.sun_irradiance == 0.0


def test_clear_sky_splits_global_irradiance():
    sky = radiometry.sky_model(100_000.0, "clear", sun_elevation_deg=30.0)
    e = radiometry.solar_spectral_irradiance(100_000.0)
    assert sky.sky_radiance == pytest.approx(0.05)
    # global horizontal = sun * sin(elevation) + pi * L_sky
    assert sky.sun_irradiance * 0.5 + math.pi * 0.05 == pytest.approx(e, rel=1e-12)
    assert sky.sun_direction @ [0, 0, 1] == pytest.approx(0.5)
    assert sky.sun_direction @ [0, -1, 0] == pytest.approx(math.cos(math.radians(30)))  # azimuth 180: south
    dim = radiometry.sky_model(2219.0, "clear")  # too dim for a 0.05 sky: all diffuse, no sun
    assert dim.sky_radiance == pytest.approx(radiometry.solar_spectral_irradiance(2219.0) / math.pi)
    assert dim.sun_irradiance == pytest.approx(0.0, abs=1e-15)


def test_solar_model_only_at_1064():
    with pytest.raises(ValueError, match="wavelength_nm"):
        radiometry.solar_spectral_irradiance(2219.0, 1550.0)


def test_background_rate_hand_worked():
    # L = 1.27492e-2 / pi = 4.05822e-3 W m^-2 sr^-1 nm^-1 x 0.5 nm x pi 0.05^2 m^2
    # x (0.4909e-3)^2 sr x 0.8 / 1.86696e-19 J = 1.6457e7 photons/s
    l = 0.632 * 2219.0 / 110.0 / 1000.0 / math.pi
    rate = radiometry.background_rate_hz(l, filter_bandwidth_nm=0.5, aperture_area_m2=math.pi * 0.05**2,
                                         pixel_solid_angle_sr=(math.radians(1.8) / 64) ** 2,
                                         optics_transmission=0.8, wavelength_nm=1064.0)
    assert rate == pytest.approx(1.6457e7, rel=1e-3)
