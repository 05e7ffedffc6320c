"""Receiver optics (sim.optics): defocus disc and Airy pattern against their closed
forms, photons conserved, and the blur the renderer applies (docs/physics_added.md)."""
import math

import numpy as np
import pytest
from scipy.special import j0, j1

from sim import optics


def test_defocus_blur_of_the_issue_example():
    # 100 mm focused at infinity, target at 51 m: 0.1 / 51 = 1.96 mrad = 4.0 px of 0.4909 mrad
    b = optics.defocus_blur_rad(0.1, 51.0, math.inf)
    assert b == pytest.approx(1.9608e-3, rel=1e-4)
    assert b / (math.radians(1.8) / 64) == pytest.approx(3.994, rel=1e-3)
    assert optics.defocus_blur_rad(0.1, 200.0, 200.0) == 0.0
    assert optics.defocus_blur_rad(0.1, 100.0, 200.0) == pytest.approx(0.1 * (1 / 100 - 1 / 200))
    with pytest.raises(ValueError, match="focus_distance_m"):
        optics.defocus_blur_rad(0.1, 51.0, 0.0)


def test_airy_first_zero():
    assert optics.airy_first_zero_rad(1064.0, 0.1) == pytest.approx(1.21967 * 1064e-9 / 0.1, rel=1e-5)
    assert optics.airy_pattern(0.0, 1.0) == pytest.approx(1.0)
    assert optics.airy_pattern(1.0, 1.0) == pytest.approx(0.0, abs=1e-20)


@pytest.mark.parametrize("b_px", [3.0, 4.0, 8.0])
def test_kernel_conserves_photons_and_has_the_disc_variance(b_px):
    k = optics.psf_kernel(b_px)
    assert k.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.allclose(k, k.T) and np.allclose(k, k[::-1])
    r = k.shape[0] // 2
    d = np.arange(-r, r + 1)
    # disc variance per axis b^2/16, plus the pixel triangle's sampled spread E[f (1 - f)]
    # over the disc, -> 1/6 for a disc much wider than a pixel
    var = (k.sum(axis=0) * d**2).sum()
    assert var == pytest.approx(b_px**2 / 16 + 1 / 6, rel=0.01)


def test_sharp_kernel_is_a_delta():
    assert optics.psf_kernel(0.0).shape == (1, 1)
    assert optics.psf_kernel(0.01, 0.01).shape == (1, 1)  # below the fine grid: no blur


def test_airy_encircled_energy_within_the_first_zero():
    u, p = optics._fine_psf(0.0, 2.0, 16)  # Airy of first-zero radius 2 px alone
    rr = np.hypot(u[None, :], u[:, None])
    v1, vt = optics.AIRY_FIRST_ZERO_V, optics.AIRY_FIRST_ZERO_V * optics.AIRY_TRUNCATION

    def ee(v):  # Rayleigh: encircled energy 1 - J0^2 - J1^2
        return 1 - j0(v) ** 2 - j1(v) ** 2

    assert p[rr <= 2.0].sum() == pytest.approx(ee(v1) / ee(vt), rel=0.01)  # 0.838 / 0.979


def test_blur_cube_conserves_photons_away_from_the_edges():
    rng = np.random.default_rng(3)
    s = np.zeros((32, 32, 5), np.float32)
    s[10:20, 12:22, 1:4] = rng.random((10, 10, 3))
    out = optics.blur_cube(s, np.full(5, 4.0), 0.0)
    assert out.dtype == np.float32 and out.min() >= 0
    assert out.sum(dtype=np.float64) == pytest.approx(s.sum(dtype=np.float64), rel=1e-6)
    assert not out[..., 0].any() and not out[..., 4].any()
    edge = np.zeros((8, 8, 1), np.float32)
    edge[0, 0, 0] = 1.0  # blurred past the array's edge: lost
    assert optics.blur_cube(edge, np.full(1, 4.0)).sum() < 0.5


def test_renderer_blur_widens_the_plate_by_the_kernel_variance():
    pytest.importorskip("mitsuba")
    from pathlib import Path

    import sim
    from sim.backend import BackendError, set_variant

    try:
        set_variant("llvm_ad_mono")
    except BackendError as exc:  # pragma: no cover
        pytest.skip(f"no Mitsuba LLVM backend: {exc}")
    from sim.render import Renderer

    scene = Path(__file__).resolve().parents[2] / "scenes" / "validation" / "plate_100m.toml"
    sharp = Renderer(sim.load_scenario(scene, **{"render.spp": 4})).render(seed=1)
    blur = Renderer(sim.load_scenario(scene, **{"render.spp": 4, "sensor.focus_distance_m": math.inf})).render(seed=1)
    a, b = sharp.signal_photons.sum(axis=-1, dtype=np.float64), blur.signal_photons.sum(axis=-1, dtype=np.float64)
    assert b.sum() == pytest.approx(a.sum(), rel=1e-6)  # photons conserved (plate well inside)

    def var_x(img):
        x = np.arange(img.shape[1])
        w = img.sum(axis=0)
        m = (w * x).sum() / w.sum()
        return (w * (x - m) ** 2).sum() / w.sum()

    b_px = 0.1 / 100.0 / (math.radians(1.8) / 64)  # 2.04 px at 100 m
    # variances add under convolution; the kernel's is b^2/16 + E[f (1 - f)] (-> 1/6)
    k = optics.psf_kernel(round(b_px, 6))
    r = k.shape[0] // 2
    var_k = (k.sum(axis=0) * np.arange(-r, r + 1) ** 2).sum()
    assert var_k == pytest.approx(b_px**2 / 16 + 1 / 6, rel=0.03)
    assert var_x(b) - var_x(a) == pytest.approx(var_k, rel=0.03)
