"""Haze backscatter (sim.backscatter) against the single-scatter lidar equation: the
1/r^2 T^2 shape, the absolute level, the surfaces that hide the air behind them, and
its pile-up in the detector (docs/physics_added.md)."""
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad

import sim
from sim import backscatter as haze
from sim.atmosphere import extinction_per_m

SCENES = Path(__file__).resolve().parents[2] / "scenes" / "validation"


@pytest.mark.parametrize("sigma", [0.0, 0.759e-3, 0.05])
def test_shell_integral_is_exact(sigma):
    for r0, r1 in [(5.0, 5.02), (36.0, 51.0), (0.2, 3.0)]:
        want, _ = quad(lambda r: math.exp(-2 * sigma * r) / r**2, max(r0, 1.0), max(r1, 1.0), epsrel=1e-12)
        assert haze.shell_integral(r0, r1, sigma) == pytest.approx(want, rel=1e-9)


def test_backscatter_coefficient():
    assert haze.backscatter_coefficient(0.759e-3, 50.0) == pytest.approx(1.518e-5)
    with pytest.raises(ValueError, match="lidar_ratio_sr"):
        haze.backscatter_coefficient(1e-3, -50.0)


def _renderer(**overrides):
    pytest.importorskip("mitsuba")
    from sim.backend import BackendError, set_variant

    try:
        set_variant("llvm_ad_mono")
    except BackendError as exc:  # pragma: no cover
        pytest.skip(f"no Mitsuba LLVM backend: {exc}")
    from sim.render import Renderer

    base = {"render.spp": 4, "atmosphere.backscatter": True, "atmosphere.visibility_km": 3.0,
            "laser.pulse_energy_j": 0.5e-3, "detector.gate_start_m": 36.0, "detector.gate_width_m": 15.0,
            "target.position_m": [0.0, 40.0, 80.0]}  # the plate out of view (above the FOV), 50 m away
    return Renderer(sim.load_scenario(SCENES / "plate_100m.toml", **{**base, **overrides}))


def test_renderer_backscatter_matches_the_lidar_equation():
    r = _renderer()
    res = r.render(seed=2)  # nothing in view: pure haze
    bs = res.backscatter
    assert bs is not None and np.all(bs.overlap == 1.0) and len(bs.rows) == 0  # top-hat beam over the FOV
    scn = r.scenario
    sigma = extinction_per_m(3.0)
    dr = r.bin_width_m
    lo = 36.0 + np.arange(r.n_bins) * dr
    # by hand: N_k = I_0 beta Omega_pix A_rx eta_rx / (h nu) * integral_k T^2 / r^2 dr
    h_nu = 6.62607015e-34 * 299792458.0 / 1064e-9
    i0 = 0.5e-3 * 0.9 / (2 * math.pi * (1 - math.cos(math.radians(1.3))))
    k = i0 * (sigma / 50.0) * (math.radians(1.8) / 64) ** 2 * math.pi * 0.05**2 * 0.8 / h_nu
    want = k * haze.shell_integral(lo, lo + dr, sigma)
    inner = slice(10, r.n_bins - 10)  # away from the gate edges, where the pulse spreads it
    assert bs.profile[inner] == pytest.approx(want[inner], rel=2e-3)
    # shape: N(r) r^2 / T(r)^2 is flat
    rc = lo + dr / 2
    flat = bs.profile[inner] * rc[inner] ** 2 * np.exp(2 * sigma * rc[inner])
    assert flat.std() / flat.mean() < 1e-3
    # absolute level (the hand-worked 0.5 mJ example of docs/physics_added.md): ~55 photoelectrons per pulse per pixel in the gate
    pe = bs.per_pulse()[32, 32] * scn.detector.pde * scn.detector.fill_factor
    assert pe == pytest.approx(55.0, rel=0.05)
    assert pe == pytest.approx(k * haze.shell_integral(36.0, 51.0, sigma) * 0.21, rel=2e-3)


def test_a_surface_hides_the_air_behind_it():
    r = _renderer(**{"detector.gate_start_m": 90.0, "detector.gate_width_m": 20.0, "target.position_m": [0.0, 100.0, 50.0]})
    res = r.render(seed=2)
    bs = res.backscatter
    dense = bs.dense()
    full = np.argwhere(res.truth.coverage >= 1.0)
    sky = np.argwhere(res.truth.coverage == 0.0)
    y, x = full[len(full) // 2]
    ys, xs = sky[0]
    rc = 90.0 + (np.arange(r.n_bins) + 0.5) * r.bin_width_m
    front, behind = rc < 98.0, rc > 102.0  # plate at 100 m; the pulse reaches 5 sigma = 1.6 m
    assert dense[y, x][front] == pytest.approx(dense[ys, xs][front], rel=1e-4)
    assert dense[y, x][behind].sum() < 1e-6 * dense[ys, xs][behind].sum()
    assert dense[ys, xs][behind].sum() > 0


def test_pipeline_adds_backscatter_to_the_detector_flux_and_it_piles_up():
    pytest.importorskip("mitsuba")
    from sim.pipeline import FrameSimulator
    from sim.scenario import with_overrides

    scn = sim.load_scenario(SCENES / "plate_100m.toml", **{
        "render.spp": 4, "atmosphere.backscatter": True, "atmosphere.visibility_km": 3.0,
        "laser.pulse_energy_j": 2e-6, "detector.gate_start_m": 20.0, "detector.gate_width_m": 30.0,
        "detector.crosstalk_probability": 0.0, "detector.timing_jitter_ps": 0.0, "detector.pulses_per_frame": 2000,
        "target.position_m": [0.0, 48.0, 50.0], "target.size_m": 0.05})  # a 2 px plate inside the gate
    fs = FrameSimulator(scn)
    data, _ = fs.frame(0)
    res = fs.render(0).result
    det = fs.detector
    flux = res.signal_photons + res.backscatter.dense()
    prob, none = det.first_detection_law(flux, res.background_rate_hz)
    ok = ~det.dead & ~det.hot
    m = scn.detector.pulses_per_frame
    # detections per pixel: Binomial(M, 1 - P_none); the sum over the good pixels
    n, p = data["intensity"][ok].astype(float), 1.0 - none[ok]
    z = (n.sum() - m * p.sum()) / math.sqrt((m * p * (1 - p)).sum())
    assert abs(z) < 4
    # pile-up: the histogram over the sky pixels follows the first-photon law, chi-square
    hist = data["histogram"][ok].sum(axis=0).astype(float)
    expect = m * prob[ok].sum(axis=0)
    chi2 = ((hist - expect) ** 2 / expect).sum()
    assert chi2 < len(hist) + 5 * math.sqrt(2 * len(hist))
    # the flux falls as 1/r^2 but the first-photon law falls faster (pile-up at the gate start)
    n_k = det.efficiency * res.backscatter.profile
    k = 200  # 35 m, well before the plate
    assert (expect[0] / expect[k]) > (n_k[0] / n_k[k])
    assert data["backscatter_pe"][32, 32] == pytest.approx(det.efficiency * res.backscatter.per_pulse()[32, 32], rel=1e-5)
    assert with_overrides(scn, **{"atmosphere.backscatter": False}).model_dump()["atmosphere"].get("backscatter") is None


def test_gaussian_beam_overlap_is_the_profile_over_each_pixel():
    from sim import radiometry

    r = _renderer(**{"laser.profile": "gaussian", "laser.divergence_deg": 1.8})
    bs = r.render(seed=2).backscatter
    yy, xx = np.mgrid[0:64, 0:64]
    d = r.camera.ray_direction(np.stack([xx.ravel(), yy.ravel()], -1)).reshape(64, 64, 3)
    theta = np.arccos(np.clip(d @ r.camera.forward, -1, 1))
    f = radiometry.beam_profile(theta, 1.8, "gaussian")
    assert bs.overlap.max() <= 1.0 and bs.overlap[0, 0] < 0.2  # corners far out in the beam's wing
    assert bs.overlap == pytest.approx(f, rel=3e-3)  # smooth over a pixel: the centre's value
    dense = bs.dense()
    assert dense[0, 0] == pytest.approx(bs.overlap[0, 0] * bs.profile, rel=1e-6)
