"""The transient renderer against the closed-form lidar equation (docs/physics.md#lidar-equation).

Validation scenes live in scenes/validation/. Renderers are shared per configuration
(module-scoped cache) to pay Mitsuba's scene build and JIT compile once.
"""
import math
from pathlib import Path

import numpy as np
import pytest

import sim
from sim import radiometry
from sim.atmosphere import extinction_per_m
from sim.camera import Camera
from sim.pose import pose_matrix

pytest.importorskip("mitsuba")
from sim.backend import BackendError, set_variant  # noqa: E402

try:
    set_variant("llvm_ad_mono")
except BackendError as exc:  # pragma: no cover - depends on the machine
    pytest.skip(f"no Mitsuba LLVM backend: {exc}", allow_module_level=True)

from sim.render import Renderer, gaussian_kernel  # noqa: E402

SCENES = Path(__file__).resolve().parents[2] / "scenes" / "validation"
_CACHE: dict = {}


def renderer(scene: str, **overrides) -> Renderer:
    key = (scene, repr(sorted(overrides.items())))
    if key not in _CACHE:
        _CACHE[key] = Renderer(sim.load_scenario(SCENES / f"{scene}.toml", **overrides))
    return _CACHE[key]


@pytest.fixture(scope="module", autouse=True)
def _free_renderers():
    yield
    _CACHE.clear()


def plate(scene: str, reflectance: float = 0.3, tilt_deg: float = 0.0, **overrides) -> Renderer:
    """A plate renderer at spp 4 (fully covered pixels carry no sampling noise)."""
    return renderer(scene, **{"target.reflectance": reflectance, "target.orientation_deg": [tilt_deg, 0.0, 0.0],
                              "render.spp": 4, **overrides})


def closed_form(r: Renderer, res, *, normal, reflectance):
    """Per-pixel N_sig (H, W) from the lidar equation with each pixel's true range,
    incidence angle and beam-profile intensity."""
    scn = r.scenario
    cam = r.camera
    H = W = cam.pixels
    yy, xx = np.mgrid[0:H, 0:W]
    d = cam.ray_direction(np.stack([xx.ravel(), yy.ravel()], -1)).reshape(H, W, 3)
    cos_i = np.abs(d @ np.asarray(normal))
    theta_beam = np.arccos(np.clip(d @ cam.forward, -1, 1))
    las = scn.laser
    intensity = r.intensity_j_per_sr * radiometry.beam_profile(theta_beam, las.divergence_deg, las.profile)
    rng = res.truth.range_map_m.astype(float)
    t = np.exp(-extinction_per_m(scn.atmosphere.visibility_km) * rng)
    return radiometry.lidar_signal_photons(
        intensity_j_per_sr=intensity, range_m=rng, incidence_rad=np.arccos(cos_i), reflectance=reflectance,
        aperture_area_m2=scn.sensor.aperture_area_m2,
        pixel_solid_angle_sr=scn.sensor.pixel_solid_angle_sr,
        optics_transmission=scn.sensor.optics_transmission, wavelength_nm=las.wavelength_nm,
        transmission_one_way=t)


def plate_normal(yaw_deg: float) -> np.ndarray:
    return pose_matrix((0, 0, 0), (yaw_deg, 0, 0))[:3, :3] @ np.array([0.0, -1.0, 0.0])


@pytest.mark.parametrize("tilt_deg", [0.0, 40.0])
@pytest.mark.parametrize("reflectance", [0.3, 0.8])
@pytest.mark.parametrize("scene", ["plate_100m", "plate_1000m"])
def test_plate_matches_lidar_equation(scene, reflectance, tilt_deg):
    r = plate(scene, reflectance, tilt_deg)
    res = r.render(seed=1)
    full = res.truth.coverage >= 1.0
    assert full.sum() > 100  # the plate fills many pixels
    n_sig = res.signal_photons.sum(-1, dtype=np.float64)
    expect = closed_form(r, res, normal=plate_normal(tilt_deg), reflectance=reflectance)
    ratio = n_sig[full] / expect[full]
    assert ratio.mean() == pytest.approx(1.0, rel=0.03)
    assert np.all(np.abs(ratio - 1) < 0.03)
    # nothing returns from pixels the plate does not touch
    assert np.all(n_sig[res.truth.coverage == 0] == 0)


@pytest.mark.parametrize("tilt_deg", [0.0, 40.0])
@pytest.mark.parametrize("scene", ["plate_100m", "plate_1000m"])
def test_return_lies_in_the_bin_of_its_range(scene, tilt_deg):
    r = plate(scene, 0.3, tilt_deg)
    res = r.render(seed=2)
    full = res.truth.coverage >= 1.0
    det = r.scenario.detector
    sig = res.signal_photons[full].astype(np.float64)  # (n, K)
    k = np.arange(r.n_bins)
    centroid_bin = (sig * k).sum(-1) / sig.sum(-1)
    true_range = res.truth.range_map_m[full].astype(np.float64)
    # bin k spans [gate_start + k dR, gate_start + (k + 1) dR): centre at k + 0.5
    centroid_range = det.gate_start_m + (centroid_bin + 0.5) * r.bin_width_m
    assert np.abs(centroid_range - true_range).max() < 0.015  # 1.5 cm, a fifth of a 7.5 cm bin
    true_bin = np.floor((true_range - det.gate_start_m) / r.bin_width_m)
    frac = (true_range - det.gate_start_m) / r.bin_width_m - true_bin
    clear = (frac > 0.1) & (frac < 0.9)  # away from bin edges
    assert clear.sum() > 10
    assert np.all(np.argmax(sig, axis=-1)[clear] == true_bin[clear])
    if tilt_deg == 0:  # a plate facing the sensor: the pulse is the Gaussian, sigma = FWHM / 2.3548
        c = sig[0] / sig[0].sum()
        var = (c * (k - centroid_bin[0]) ** 2).sum()
        sigma_bins = r.scenario.laser.pulse_sigma_s / det.tdc_bin_s
        assert math.sqrt(var) == pytest.approx(math.hypot(sigma_bins, 1 / math.sqrt(12)), rel=0.02)


@pytest.mark.parametrize("range_m", [100.0, 1000.0])
def test_haze_attenuates_by_two_way_transmission(range_m):
    scene = "plate_100m" if range_m == 100 else "plate_1000m"
    clear = plate(scene).render(seed=3)
    hazy = plate(scene, **{"atmosphere.visibility_km": 3.0}).render(seed=3)
    ratio = hazy.signal_photons.sum(dtype=np.float64) / clear.signal_photons.sum(dtype=np.float64)
    assert ratio == pytest.approx(math.exp(-2 * extinction_per_m(3.0) * range_m), rel=0.01)


def test_haze_scene_file():
    r = renderer("plate_1000m_haze3km", **{"render.spp": 4})  # the scene file itself
    res = r.render(seed=0)
    full = res.truth.coverage >= 1.0
    ratio = res.signal_photons.sum(-1)[full] / closed_form(r, res, normal=plate_normal(0), reflectance=0.3)[full]
    assert ratio.mean() == pytest.approx(1.0, rel=0.03)


def test_gaussian_beam_profile():
    r = renderer("plate_100m", **{"laser.profile": "gaussian", "laser.divergence_deg": 1.8, "render.spp": 4})
    res = r.render(seed=4)
    full = res.truth.coverage >= 1.0
    expect = closed_form(r, res, normal=plate_normal(0), reflectance=0.3)
    ratio = res.signal_photons.sum(-1)[full] / expect[full]
    assert expect[full].max() / expect[full].min() > 1.3  # the profile varies across the plate
    assert np.abs(ratio - 1).max() < 0.03


def _subpixel_expectation(r, res, side_m):
    """(total N_sig for a pixel-filling plate at the plate's range, covered fraction)."""
    scn = r.scenario
    rng = res.truth.range_m
    n_full = radiometry.lidar_signal_photons(
        intensity_j_per_sr=r.intensity_j_per_sr, range_m=rng, incidence_rad=0.0,
        reflectance=scn.target.reflectance, aperture_area_m2=scn.sensor.aperture_area_m2,
        pixel_solid_angle_sr=scn.sensor.pixel_solid_angle_sr,
        optics_transmission=scn.sensor.optics_transmission, wavelength_nm=scn.laser.wavelength_nm)
    return n_full, side_m**2 / (rng * r.scenario.sensor.ifov_rad) ** 2


@pytest.mark.parametrize("where", ["corner", "centre"])
def test_subpixel_plate_returns_in_proportion_to_area(where):
    r = renderer("subpixel_plate_1000m")  # 8 x 8 window: 4096 spp, 64 x 64 truth rays per pixel
    pose = pose_matrix(r.scenario.target.position_m)
    if where == "centre":  # move the plate onto the centre of pixel (32, 32)
        depth = r.camera.to_camera(pose[:3, 3][None])[0, 2]
        pose[:3, 3] = r.camera.unproject([[32.0, 32.0]], depth)[0]
    res = r.render(pose, seed=5)
    n_full, frac = _subpixel_expectation(r, res, r.scenario.target.size_m)
    assert frac == pytest.approx(0.166, abs=0.002)  # 0.2 m on a 0.49 m pixel
    total = res.signal_photons.sum(dtype=np.float64)
    assert total / n_full == pytest.approx(frac, rel=0.05)
    assert res.truth.coverage.sum() == pytest.approx(frac, rel=0.03)
    if where == "corner":  # shared equally by the four pixels around (31.5, 31.5)
        per_px = res.signal_photons.sum(-1)[31:33, 31:33]
        assert per_px / per_px.sum() == pytest.approx(np.full((2, 2), 0.25), abs=0.02)
        assert res.truth.coverage[31:33, 31:33].sum() == pytest.approx(res.truth.coverage.sum())
    else:
        assert res.truth.mask.sum() == 1 and res.truth.mask[32, 32]
        assert res.signal_photons[32, 32].sum() == pytest.approx(total)


def test_sphere_total_return():
    """Lambertian sphere, co-located source and sensor: sum over the image of
    L * Omega_pix = (rho / pi) I * integral of cos(theta) / d^2 over the visible disc."""
    r = renderer("sphere_100m", **{"render.spp": 16})
    res = r.render(seed=6)
    scn = r.scenario
    a, rc = scn.target.size_m / 2, res.truth.range_m
    mu = np.linspace(0, 1, 20001)  # cos(theta) on the sphere; projected area dA = 2 pi a^2 mu dmu
    d = np.sqrt(rc**2 + a**2 - 2 * rc * a * mu)  # distance to the surface point
    integrand = mu * (2 * math.pi * a**2 * mu) / d**2 / d**2  # cos / d^2 irradiance, 1/d^2 solid angle
    solid = np.trapezoid(integrand, mu)
    expect = scn.target.reflectance / math.pi * r.intensity_j_per_sr * solid * r.photons_per_exposure \
        / scn.sensor.pixel_solid_angle_sr
    assert res.signal_photons.sum(dtype=np.float64) == pytest.approx(expect, rel=0.02)
    assert res.truth.coverage.sum() * (rc * r.scenario.sensor.ifov_rad) ** 2 == pytest.approx(math.pi * a**2, rel=0.02)


def test_sky_background_2219_lux_overcast():
    r = plate("plate_100m")
    res = r.render(seed=7)
    # docs/physics.md#background-light by hand: E_lambda = 0.632 * (2219 / 110) / 1000; L = E_lambda / pi;
    # rate = L * 0.5 nm * pi (0.05 m)^2 * (1.8 deg / 64)^2 * 0.8 / (h c / 1064 nm)
    l_sky = 0.632 * 2219.0 / 110.0 / 1000.0 / math.pi
    h_nu = 6.62607015e-34 * 299792458.0 / 1064e-9
    rate = l_sky * 0.5 * math.pi * 0.05**2 * (math.radians(1.8) / 64) ** 2 * 0.8 / h_nu
    sky = res.truth.coverage == 0
    assert sky.sum() > 1000
    assert res.background_rate_hz[sky] == pytest.approx(np.full(sky.sum(), rate), rel=0.03)
    assert res.background_rate_hz.dtype == np.float32 and res.background_rate_hz.shape == (64, 64)
    # a fully covered pixel sees the plate under the uniform dome: rho E_lambda / pi
    full = res.truth.coverage >= 1.0
    assert res.background_rate_hz[full] == pytest.approx(np.full(full.sum(), 0.3 * rate), rel=1e-3)


def test_clear_sky_sun_lights_target_side():
    sun = {"atmosphere.sky": "clear", "atmosphere.illuminance_lux": 100_000.0, "atmosphere.sun_elevation_deg": 30.0}
    # the plate faces south (-y); sun in the south (azimuth 180) lights it at cos = cos 30 deg,
    # sun in the north lights its back only
    front = plate("plate_100m", **sun, **{"atmosphere.sun_azimuth_deg": 180.0}).render(seed=8)
    back = plate("plate_100m", **sun, **{"atmosphere.sun_azimuth_deg": 0.0}).render(seed=8)
    sky = radiometry.sky_model(100_000.0, "clear", sun_elevation_deg=30.0)
    assert sky.sky_radiance == pytest.approx(0.05) and sky.sun_irradiance > 0
    k = front.background_rate_hz[0, 0] / sky.sky_radiance  # rate per unit radiance
    full = front.truth.coverage >= 1.0
    rho = 0.3
    assert front.background_rate_hz[full].mean() == pytest.approx(
        k * rho * (sky.sky_radiance + sky.sun_irradiance * math.cos(math.radians(30)) / math.pi), rel=1e-3)
    assert back.background_rate_hz[full].mean() == pytest.approx(k * rho * sky.sky_radiance, rel=1e-3)


def test_crop_matches_full_frame():
    r = renderer("plate_100m", **{"render.spp": 64})
    pose = pose_matrix((0.37, 100.0, 49.71), (25.0, 10.0, 30.0))  # off-centre, turned
    full = r.render(pose, seed=9, crop=False)
    crop = r.render(pose, seed=9, crop=True)
    assert full.window_px == (0, 0, 64, 64)
    assert crop.window_px[2] < 64
    a, b = full.signal_photons.sum(-1), crop.signal_photons.sum(-1)
    one_px = float(a.max())
    from scipy.ndimage import binary_erosion

    inside = binary_erosion(full.truth.coverage >= 1.0)  # pixels well inside the silhouette
    assert inside.sum() > 100
    assert b[inside] == pytest.approx(a[inside], rel=1e-4)  # same geometry, no sampling noise
    assert np.abs(a - b).max() < 0.15 * one_px  # partial pixels: within sampling noise
    assert b.sum() == pytest.approx(a.sum(), rel=0.005)
    # the time profiles agree bin by bin
    assert crop.signal_photons[inside] == pytest.approx(full.signal_photons[inside], rel=1e-3, abs=1e-3 * one_px)
    assert np.abs(full.truth.coverage - crop.truth.coverage).max() < 0.05
    assert crop.truth.coverage.sum() == pytest.approx(full.truth.coverage.sum(), rel=0.002)
    sky_rate = float(full.background_rate_hz[0, 0])  # the background mixes sky and target by coverage
    assert np.abs(crop.background_rate_hz - full.background_rate_hz).max() < 0.05 * sky_rate
    x0, y0, w, h = crop.window_px
    outside = np.ones((64, 64), bool)
    outside[y0:y0 + h, x0:x0 + w] = False
    assert crop.background_rate_hz[outside] == pytest.approx(np.full(outside.sum(), sky_rate), rel=1e-6)
    assert np.all(crop.signal_photons[outside] == 0)
    np.testing.assert_allclose(crop.truth.center_px, full.truth.center_px)


@pytest.mark.parametrize("offset_m", [(0.0, 0.0), (0.61, 0.0), (0.0, -0.83), (-1.07, 0.44)])
def test_projection_lands_where_mitsuba_renders(offset_m):
    """A 10 cm plate (2 px) at 100 m: the projected centre is the centroid of both the
    coverage image and the mitransient signal image; x grows east, y grows down."""
    r = renderer("plate_100m", **{"render.spp": 64, "target.size_m": 0.1})
    dx, dz = offset_m
    res = r.render(pose_matrix((dx, 100.0, 50.0 + dz)), seed=10)
    yy, xx = np.mgrid[0:64, 0:64]
    cx, cy = res.truth.center_px
    expect = (31.5 + dx / (100 * r.scenario.sensor.ifov_rad), 31.5 - dz / (100 * r.scenario.sensor.ifov_rad))
    assert (cx, cy) == pytest.approx(expect, abs=0.01)  # small-angle check of the camera model
    for img in (res.truth.coverage.astype(float), res.signal_photons.sum(-1).astype(float)):
        w = img / img.sum()
        assert (w * xx).sum() == pytest.approx(cx, abs=0.05)
        assert (w * yy).sum() == pytest.approx(cy, abs=0.05)


def test_corners_bound_the_rendered_silhouette():
    import cv2

    r = renderer("plate_100m", **{"render.spp": 16, "target.size_m": 0.6})
    res = r.render(pose_matrix((0.2, 100.0, 50.1), (0.0, 0.0, 27.0)), seed=11)  # rolled 27 deg in the image
    box = res.truth.corners_px.astype(np.float32)
    yy, xx = np.mgrid[0:64, 0:64]
    dist = np.array([cv2.pointPolygonTest(box, (float(x), float(y)), True) for x, y in zip(xx.ravel(), yy.ravel())]).reshape(64, 64)
    cov = res.truth.coverage
    assert np.all(cov[dist > 0.75] == 1.0)  # well inside the box: fully covered
    assert np.all(cov[dist < -0.75] == 0.0)  # well outside: empty
    assert cov.sum() == pytest.approx(cv2.contourArea(box), rel=0.01)
    (w, h) = sorted(np.linalg.norm(np.diff(np.vstack([box, box[:1]]), axis=0), axis=1)[:2])
    assert w == pytest.approx(0.6 / (100 * r.scenario.sensor.ifov_rad), rel=0.01)
    assert res.truth.size_body_m == pytest.approx([0.6, 0.6], rel=1e-4)
    assert res.truth.range_m == pytest.approx(math.dist((0.2, 100.0, 50.1), (0, 0, 50)))
    assert res.truth.visible


def test_moving_target_reuses_kernels():
    import drjit as dr

    r = renderer("plate_100m", **{"render.spp": 4, "target.size_m": 0.5})
    r.render(pose_matrix((0.0, 100.0, 50.0)), seed=0)
    dr.kernel_history()  # clear
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        for i in range(1, 3):
            res = r.render(pose_matrix((0.05 * i, 100.0, 50.0 - 0.07 * i), (5.0 * i, 0, 0)), seed=i)
            assert res.window_px[2] == 16
        launched = [k for k in dr.kernel_history() if "cache_hit" in k]
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    assert launched and all(k["cache_hit"] and not k["cache_disk"] for k in launched)


def test_out_of_view_target_renders_nothing():
    r = renderer("plate_100m", **{"render.spp": 4, "target.size_m": 0.5})
    res = r.render(pose_matrix((5.0, 100.0, 50.0)), seed=0)  # 100 px to the right
    assert res.window_px == (0, 0, 0, 0)
    assert res.signal_photons.shape == (64, 64, 400) and not res.signal_photons.any()
    assert not res.truth.visible and not res.truth.mask.any()
    assert res.truth.center_px[0] > 64


def test_gaussian_kernel_conserves_and_centres():
    k = gaussian_kernel(17.0)
    assert k.sum() == pytest.approx(1.0)
    m = len(k) // 2
    assert np.argmax(k) == m and (k * np.arange(-m, m + 1)).sum() == pytest.approx(0.0, abs=1e-12)
    assert math.sqrt((k * np.arange(-m, m + 1) ** 2).sum()) == pytest.approx(math.hypot(17.0, 1 / math.sqrt(12)), rel=1e-3)
    assert np.array_equal(gaussian_kernel(0.0), [1.0])


def test_camera_projection_round_trips(np_rng):
    scn = sim.load_scenario(SCENES / "plate_100m.toml", **{"sensor.look_at_m": [3.0, 100.0, 47.0]})
    cam = Camera.from_sensor(scn.sensor)
    pts = np.array([0.0, 0.0, 50.0]) + np_rng.normal(size=(50, 3)) * [2.0, 5.0, 2.0] + [0, 100, 0]
    xy, depth = cam.project(pts)
    np.testing.assert_allclose(cam.unproject(xy, depth), pts, atol=1e-9)
    rng = np.linalg.norm(pts - cam.position_m, axis=1)
    np.testing.assert_allclose([cam.point_at(q, r) for q, r in zip(xy, rng)], pts, atol=1e-9)
    np.testing.assert_allclose(cam.ray_direction(xy), (pts - cam.position_m) / rng[:, None], atol=1e-12)
    # the optical axis passes through the film's centre, (N - 1) / 2 = 31.5
    assert cam.project(np.array([3.0, 100.0, 47.0]))[0][0] == pytest.approx([31.5, 31.5], abs=1e-12)
    assert cam.centre_px == 31.5 and cam.axes @ [0, 0, 1.0] == pytest.approx(cam.forward)
    assert depth == pytest.approx(cam.to_camera(pts)[:, 2], abs=1e-12)


def _two_plates(motion=None):
    """Target of an opaque 0.5 m plate and, 0.6 m to its right, a translucent one (opacity
    0.25, a stand-in for a propeller's swept disc)."""
    from sim.targets import Part, Target, plate as plate_parts

    a = plate_parts(size_m=0.5, reflectance=0.4)[0]
    b = plate_parts(size_m=0.5, reflectance=0.4)[0]
    b = Part("disc", b.mesh.copy().apply_translation([0.6, 0.0, 0.0]), 0.4, opacity=0.25)
    return Target("two", (a, b), (True, False), motion=motion)


def test_translucent_part_and_target_motion():
    from sim.pose import transform

    motion = lambda t: [np.eye(4), transform(None, [0.0, 0.0, -1.0 * t])]  # the disc sinks at 1 m/s
    r = Renderer(sim.load_scenario(SCENES / "plate_100m.toml", **{"render.spp": 4}), _two_plates(motion))
    pose = pose_matrix((-0.3, 100.0, 50.0))
    res = r.render(pose, t_s=0.0, seed=0)
    cov = res.truth.coverage
    n_sig = res.signal_photons.sum(-1, dtype=np.float64)
    cols = np.arange(64)
    body = (cov >= 1.0) & (cols[None, :] < 31)
    disc = np.isclose(cov, 0.25) & (cols[None, :] > 32)
    assert body.sum() > 50 and disc.sum() > 50
    expect = closed_form(r, res, normal=plate_normal(0), reflectance=0.4)
    assert n_sig[body] / expect[body] == pytest.approx(np.ones(body.sum()), rel=0.03)
    assert n_sig[disc] / expect[disc] == pytest.approx(np.full(disc.sum(), 0.25), rel=0.03)
    sky = float(res.background_rate_hz[0, 0])
    assert res.background_rate_hz[disc] == pytest.approx(np.full(disc.sum(), sky * (0.25 * 0.4 + 0.75)), rel=1e-3)
    assert res.truth.size_body_m == pytest.approx([0.5, 0.5], rel=1e-4)
    assert res.truth.size_deployed_m == pytest.approx([1.1, 0.5], rel=1e-4)
    # 0.2 s later the disc is 0.2 m = 4.07 px lower; the body stays
    later = r.render(pose, t_s=0.2, seed=0)
    yy = np.mgrid[0:64, 0:64][0]

    def row_centroid(c, right):
        w = c * ((cols[None, :] > 32) if right else (cols[None, :] < 31))
        return (w * yy).sum() / w.sum()

    shift = row_centroid(later.truth.coverage, True) - row_centroid(cov, True)
    assert shift == pytest.approx(0.2 / (100 * r.scenario.sensor.ifov_rad), abs=0.05)
    assert row_centroid(later.truth.coverage, False) == pytest.approx(row_centroid(cov, False), abs=0.01)
    # explicit (Part, part-to-world) list, as Target.placed gives it
    again = r.render(pose, placed=r.target.placed(0.2, pose), seed=0)
    np.testing.assert_array_equal(again.truth.coverage, later.truth.coverage)
    with pytest.raises(ValueError, match="placed"):
        r.render(pose, placed=r.target.placed(0.2, pose)[:1])


def _window_sensor(r: Renderer, res):
    w = res.window_px[2]
    return r._sensor_ids[w], w


def test_single_bounce_film_equals_mitransient():
    """The own fine-grid film of the single-bounce kernel holds, bit for bit, what
    mitransient's transient_path (integrator.render into transient_hdr_film) holds."""
    import drjit as dr

    r = renderer("sphere_100m", **{"render.spp": 16})
    assert r.scenario.render.max_depth == 2
    res = r.render(seed=4)
    sid, w = _window_sensor(r, res)
    with dr.suspend_grad():
        _, ref = r.integrator.render(r.scene, r._sensors[sid], seed=4, spp=r.spp_for_window(w))
    ref = np.asarray(ref)[..., 0].reshape(-1)  # (rows, cols, fine bins, L) -> the light channel
    film = r._transient(sid, w, r._frame_inputs(sid, 4))
    dr.eval(film)
    film = np.asarray(film)
    assert ref.any() and np.array_equal(film, ref)
    # a deeper path (max_depth 3) goes through mitransient's own loop into the same film
    r3 = renderer("sphere_100m", **{"render.spp": 16, "render.max_depth": 3})
    res3 = r3.render(seed=4)
    sid3, w3 = _window_sensor(r3, res3)
    with dr.suspend_grad():
        _, ref3 = r3.integrator.render(r3.scene, r3._sensors[sid3], seed=4, spp=r3.spp_for_window(w3))
    film3 = r3._transient(sid3, w3, r3._frame_inputs(sid3, 4))
    dr.eval(film3)
    assert np.array_equal(np.asarray(film3), np.asarray(ref3)[..., 0].reshape(-1))


def test_pulse_matrix_equals_fft_convolution(np_rng):
    """The pulse as a banded matrix over the occupied fine bins = the FFT convolution
    ("same"), summed into TDC bins and cut to the gate, to float64 round-off."""
    from scipy.signal import fftconvolve

    r = renderer("plate_100m", **{"render.spp": 4})
    kf, ovs, m = r._fine_bins, r.time_oversample, r._margin_bins
    y = np.zeros((6, kf))
    y[0, kf // 2] = 1.0  # one fine bin
    y[1, :5] = 1.0  # at the low edge: the pulse runs off the grid
    y[2, -3:] = 2.0  # at the high edge
    y[3] = np_rng.random(kf)  # everywhere
    y[4, 700:760] = np_rng.random(60)  # a block
    ref = fftconvolve(y, r._kernel[None, :], mode="same", axes=-1).reshape(len(y), -1, ovs).sum(-1)[:, m:m + r.n_bins]
    got = r._fine_to_bins(y)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    assert not got[5].any()
    assert got[0].sum() == pytest.approx(1.0, rel=1e-12)  # a fine bin well inside the gate loses nothing


def test_frozen_window_kernels_replay_what_tracing_gives():
    """dr.freeze replays the window kernels: the same bytes as tracing every frame, over
    moving poses (rigid: the endpoints move), seeds, gates and windows, a clear sky
    (sun shadow rays), and blades that move relative to the body (vertex writes:
    those frames are traced); one recording per window size while nothing is written."""
    from sim.targets import from_config

    scn = sim.load_scenario(SCENES.parent / "elf4_hover_100m.toml",
                            **{"render.spp": 4, "atmosphere.sky": "clear", "detector.gate_mode": "fixed"})
    runs = {}
    for freeze in (True, False):
        r = Renderer(scn)
        r._freeze = freeze
        out = []
        for i in range(7):
            pose = pose_matrix((0.02 * i, 51.0 + 0.3 * i, 50.0 - 0.015 * i), (-90.0 + 3.0 * i, 1.0, -2.0 * i))
            res = r.render(pose, seed=i, gate_start_m=45.0 + 0.37 * i)
            out.append(res)
        again = r.render(pose, seed=6, gate_start_m=45.0 + 0.37 * 6)
        assert np.array_equal(again.signal_photons, out[-1].signal_photons)  # same seed, same bytes
        runs[freeze] = (r, out)
    r, frozen = runs[True]
    _, traced = runs[False]
    assert {res.window_px[2] for res in frozen} == {res.window_px[2] for res in traced}
    for a, b in zip(frozen, traced):
        assert a.window_px == b.window_px
        for x, y in [(a.signal_photons, b.signal_photons), (a.background_rate_hz, b.background_rate_hz),
                     (a.truth.coverage, b.truth.coverage), (a.truth.range_map_m, b.truth.range_map_m)]:
            np.testing.assert_array_equal(x, y)
    assert r._kernels and all(f.n_recordings <= 2 for f in r._kernels.values())
    # blades: every frame writes vertices; traced, same bytes
    blades = from_config(scn.target.model_copy(update={"propeller_blur": "blades"}))
    outs = []
    for freeze in (True, False):
        rb = Renderer(scn, blades)
        rb._freeze = freeze
        outs.append([rb.render(pose_matrix((0.0, 51.0, 50.0), (-90.0, 0.0, 0.0)), t_s=1e-3 * i, seed=i) for i in range(3)])
    for a, b in zip(*outs):
        np.testing.assert_array_equal(a.signal_photons, b.signal_photons)
        np.testing.assert_array_equal(a.truth.coverage, b.truth.coverage)
