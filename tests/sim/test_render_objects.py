"""Rendering several objects: every surface returns light and occludes, the truth is the
primary target's alone (sim/render.py, "Several objects")."""
import math
from pathlib import Path

import numpy as np
import pytest

import sim
from sim import radiometry

pytest.importorskip("mitsuba")
from sim.backend import BackendError, set_variant  # noqa: E402

try:
    set_variant("llvm_ad_mono")
except BackendError as exc:  # pragma: no cover - depends on the machine
    pytest.skip(f"no Mitsuba LLVM backend: {exc}", allow_module_level=True)

from sim.render import Renderer  # noqa: E402
from sim.pose import pose_matrix  # noqa: E402

PLATE_100M = Path(__file__).resolve().parents[2] / "scenes" / "validation" / "plate_100m.toml"


def plates(primary_m: float, other: dict, **overrides) -> Renderer:
    """A ``primary_m`` plate (rho 0.3) facing the sensor at 100 m and one more plate."""
    return Renderer(sim.load_scenario(PLATE_100M, **{"render.spp": 4, "target.size_m": primary_m,
                                                     "objects": [{"target": {"model": "plate", **other}}], **overrides}))


def pixel_rays(r: Renderer) -> np.ndarray:
    yy, xx = np.mgrid[0:64, 0:64]
    return r.camera.ray_direction(np.stack([xx.ravel(), yy.ravel()], -1)).reshape(64, 64, 3)


def test_plate_behind_returns_by_the_lidar_equation_and_is_not_target():
    r = plates(0.5, {"size_m": 2.0, "reflectance": 0.5, "position_m": [0.0, 105.0, 50.0]})
    res = r.render(seed=1)
    cov = res.truth.coverage
    # truth: the primary's analytic area only, at its range
    assert cov.sum() == pytest.approx(0.25 / (100 * r.scenario.sensor.ifov_rad) ** 2, rel=0.01)
    assert np.nanmax(res.truth.range_map_m) < 100.01
    assert res.truth.size_body_m == pytest.approx([0.5, 0.5], rel=1e-4)
    box_w = np.linalg.norm(res.truth.corners_px[1] - res.truth.corners_px[0])
    assert box_w == pytest.approx(0.5 / (100 * r.scenario.sensor.ifov_rad), rel=0.02)  # the primary's box, not the union
    np.testing.assert_allclose(res.objects_center_px, [[31.5, 31.5]])
    assert res.objects_range_m == pytest.approx([105.0])
    # the plate behind: N_sig of a filled pixel at range 105 / d_y, incidence cos = d_y
    d = pixel_rays(r)
    scn = r.scenario
    rng = 105.0 / d[..., 1]
    expect = radiometry.lidar_signal_photons(
        intensity_j_per_sr=r.intensity_j_per_sr, range_m=rng, incidence_rad=np.arccos(d[..., 1]), reflectance=0.5,
        aperture_area_m2=scn.sensor.aperture_area_m2,
        pixel_solid_angle_sr=scn.sensor.pixel_solid_angle_sr,
        optics_transmission=scn.sensor.optics_transmission, wavelength_nm=scn.laser.wavelength_nm)
    xy = r.camera.project(np.array([[x, 105.0, z] for x in (-0.95, 0.95) for z in (-0.95, 0.95)]) + [0, 0, 50])[0]
    cols, rows = np.meshgrid(np.arange(64), np.arange(64))
    inside = (cols > xy[:, 0].min() + 1) & (cols < xy[:, 0].max() - 1) & (rows > xy[:, 1].min() + 1) & (rows < xy[:, 1].max() - 1)
    back = inside & (cov == 0)
    assert back.sum() > 500
    n_sig = res.signal_photons.sum(-1, dtype=np.float64)
    assert n_sig[back] / expect[back] == pytest.approx(np.ones(back.sum()), rel=0.03)
    # and it returns at its own range: 5 m behind the target
    k = np.argmax(res.signal_photons[back], axis=-1)
    r_peak = r.gate_start_m + (k + 0.5) * r.bin_width_m
    assert np.abs(r_peak - rng[back]).max() < 0.08
    # the target's own pixels: the plate of 0.3 at 100 m
    full = cov >= 1.0
    expect_t = expect * (0.3 / 0.5) * (rng / 100.0) ** 2  # same rays at 100 m: cos and beam unchanged
    assert n_sig[full] / expect_t[full] == pytest.approx(np.ones(full.sum()), rel=0.03)
    # background: the plate behind seen lit by the overcast dome, rho L_sky (no atmosphere)
    sky = radiometry.scenario_background_rate_hz(scn, r.sky.sky_radiance)
    assert res.background_rate_hz[back] == pytest.approx(np.full(back.sum(), 0.5 * sky), rel=1e-3)
    assert res.truth.visible


def test_distractor_in_front_occludes_the_target():
    r = plates(1.0, {"size_m": 0.5, "reflectance": 0.5, "position_m": [0.0, 95.0, 50.0]})
    res = r.render(seed=2)
    cov = res.truth.coverage
    hidden_m2 = (0.5 * 100 / 95) ** 2  # the distractor's shadow on the target's plane
    assert cov.sum() == pytest.approx((1.0 - hidden_m2) / (100 * r.scenario.sensor.ifov_rad) ** 2, rel=0.01)
    assert cov[32, 32] == 0 and cov[26:38, 26:38].max() < 1.0  # the centre is the distractor's
    assert np.isnan(res.truth.range_map_m[32, 32])
    k = np.argmax(res.signal_photons[32, 32])
    assert r.gate_start_m + (k + 0.5) * r.bin_width_m == pytest.approx(95.0, abs=0.08)
    # moved away, the distractor no longer hides anything (a rebuild, the same renderer)
    away = r.render(seed=2, object_poses=[pose_matrix((3.0, 95.0, 50.0))])
    assert away.truth.coverage.sum() == pytest.approx(1.0 / (100 * r.scenario.sensor.ifov_rad) ** 2, rel=0.01)
    assert away.objects_center_px[0, 0] > 64
    with pytest.raises(ValueError, match="object_poses"):
        r.render(seed=2, object_poses=[])


def test_multi_object_render_is_reproducible():
    r = plates(0.5, {"size_m": 0.5, "reflectance": 0.5, "position_m": [0.3, 97.0, 50.1]})
    a = r.render(seed=7)
    r.render(seed=8, object_poses=[pose_matrix((-0.3, 97.0, 50.0))])
    b = r.render(seed=7, object_poses=[pose_matrix((0.3, 97.0, 50.1))])
    np.testing.assert_array_equal(a.signal_photons, b.signal_photons)
    np.testing.assert_array_equal(a.truth.coverage, b.truth.coverage)
    np.testing.assert_array_equal(a.background_rate_hz, b.background_rate_hz)
    assert a.window_px[2] > 16  # the window covers both plates
    assert math.isclose(a.truth.range_m, 100.0)
