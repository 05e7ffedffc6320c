"""CIE skies and the ground (sim.sky, atmosphere.sky_distribution = "cie") against their
closed forms, and the background the renderer then sees per pixel direction (docs/physics_added.md)."""
import math
from pathlib import Path

import numpy as np
import pytest

import sim
from sim import radiometry, sky
from sim.pose import pose_matrix

SCENES = Path(__file__).resolve().parents[2] / "scenes" / "validation"


def _hemisphere(n_mu=160, n_phi=640):
    mu, w = np.polynomial.legendre.leggauss(n_mu)
    mu, w = 0.5 * (mu + 1), 0.5 * w
    phi = (np.arange(n_phi) + 0.5) / n_phi * 2 * math.pi
    sz = np.sqrt(1 - mu**2)
    d = np.stack([sz[:, None] * np.cos(phi), sz[:, None] * np.sin(phi), np.broadcast_to(mu[:, None], (n_mu, n_phi))], -1)
    return d, w[:, None] * np.full(n_phi, 2 * math.pi / n_phi)[None, :]


@pytest.mark.parametrize("s", [0.0, 0.6, math.pi / 2, 2.2, math.pi])
def test_overcast_tilted_irradiance_closed_form(s):
    d, dw = _hemisphere()
    n = np.array([math.sin(s), 0.0, math.cos(s)])
    num = (sky.overcast_relative(d[..., 2]) * np.maximum(d @ n, 0) * dw).sum()
    assert sky.overcast_tilted_irradiance(math.cos(s), 1.0) == pytest.approx(num, rel=1e-5, abs=1e-9)
    special = {0.0: 7 * math.pi / 9, math.pi / 2: math.pi / 6 + 4 / 9, math.pi: 0.0}
    if s in special:
        assert sky.overcast_tilted_irradiance(math.cos(s), 1.0) == pytest.approx(special[s], abs=1e-12)


def _scn(**over):
    return sim.load_scenario(SCENES / "plate_100m.toml", **{"atmosphere.sky_distribution": "cie", **over})


def test_overcast_levels_and_horizon_a_third_of_the_zenith():
    dist = sky.scenario_sky_distribution(_scn())
    e_h = radiometry.solar_spectral_irradiance(2219.0)
    assert dist.kind == "overcast" and dist.zenith_radiance == pytest.approx(9 * e_h / (7 * math.pi))
    assert dist.sky_radiance(0.0, 0.0) / dist.sky_radiance(1.0, 0.0) == pytest.approx(1 / 3)
    assert dist.sky_radiance(0.0, 0.0) == pytest.approx(3 / 7 * e_h / math.pi)  # 0.43 of the uniform dome
    d, dw = _hemisphere()
    assert (dist.sky_radiance(d[..., 2], 0.0) * d[..., 2] * dw).sum() == pytest.approx(e_h, rel=1e-6)


def test_clear_sky_gives_the_diffuse_horizontal_irradiance():
    scn = _scn(**{"atmosphere.sky": "clear", "atmosphere.illuminance_lux": 100_000.0,
                  "atmosphere.sun_elevation_deg": 30.0})
    dist = sky.scenario_sky_distribution(scn)
    base = radiometry.scenario_sky(scn)
    assert dist.kind == "clear" and dist.diffuse_horizontal == pytest.approx(math.pi * base.sky_radiance)
    d, dw = _hemisphere()
    sun = dist.sun_direction
    l = dist.sky_radiance(d[..., 2], np.clip(d @ sun, -1, 1))
    assert (l * d[..., 2] * dw).sum() == pytest.approx(dist.diffuse_horizontal, rel=1e-3)
    # CIE clear: brightest near the sun, darkest ~90 deg from it; L(zenith) = L_z
    assert dist.sky_radiance(1.0, sun[2]) == pytest.approx(dist.zenith_radiance, rel=1e-12)


def _render(scn, seed=3):
    pytest.importorskip("mitsuba")
    from sim.backend import BackendError, set_variant

    try:
        set_variant("llvm_ad_mono")
    except BackendError as exc:  # pragma: no cover
        pytest.skip(f"no Mitsuba LLVM backend: {exc}")
    from sim.render import Renderer

    r = Renderer(scn)
    return r, r.render(seed=seed)


def test_background_depends_on_the_pixel_elevation():
    # the sensor looks 10 deg up: every pixel sees the sky at its own elevation
    up = math.tan(math.radians(10.0)) * 100.0
    r, res = _render(_scn(**{"render.spp": 4, "sensor.look_at_m": [0.0, 100.0, 50.0 + up],
                             "target.position_m": [0.0, 100.0, 50.0 + up]}))
    dist = r.sky_distribution
    yy, xx = np.mgrid[0:64, 0:64]
    d = r.camera.ray_direction(np.stack([xx.ravel(), yy.ravel()], -1)).reshape(64, 64, 3)
    want = radiometry.scenario_background_rate_hz(r.scenario, dist.sky_radiance(d[..., 2], 0.0))
    sky_px = res.truth.coverage == 0
    assert res.background_rate_hz[sky_px] == pytest.approx(want[sky_px], rel=1e-3)
    # top row brighter than bottom row, by the CIE gradient (1 + 2 sin el)
    assert res.background_rate_hz[0].mean() > res.background_rate_hz[-1].mean()


def test_pixels_below_the_horizon_see_the_ground():
    down = math.tan(math.radians(10.0)) * 100.0
    r, res = _render(_scn(**{"render.spp": 4, "sensor.look_at_m": [0.0, 100.0, 50.0 - down],
                             "target.position_m": [0.0, 100.0, 50.0 - down]}))
    e_h = radiometry.solar_spectral_irradiance(2219.0)
    want = radiometry.scenario_background_rate_hz(r.scenario, 0.3 * e_h / math.pi)  # V = inf: no airlight
    sky_px = res.truth.coverage == 0
    assert res.background_rate_hz[sky_px] == pytest.approx(np.full(sky_px.sum(), want), rel=1e-6)


@pytest.mark.parametrize("pitch_deg", [-40.0, 40.0])
def test_a_tilted_plate_is_lit_by_the_sky_above_and_the_ground_below(pitch_deg):
    r, res = _render(_scn(**{"render.spp": 4, "target.orientation_deg": [0.0, pitch_deg, 0.0]}))
    n = pose_matrix((0, 0, 0), (0.0, pitch_deg, 0.0))[:3, :3] @ np.array([0.0, -1.0, 0.0])
    cos_s = float(n[2])
    e_h = radiometry.solar_spectral_irradiance(2219.0)
    lz = 9 * e_h / (7 * math.pi)
    e = sky.overcast_tilted_irradiance(cos_s, lz) + 0.3 * e_h * (1 - cos_s) / 2
    want = radiometry.scenario_background_rate_hz(r.scenario, 0.3 / math.pi * e)
    full = res.truth.coverage >= 1.0
    assert full.sum() > 50
    assert res.background_rate_hz[full] == pytest.approx(np.full(full.sum(), want), rel=1e-4)
