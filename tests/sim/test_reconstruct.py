"""Reconstruction (sim/reconstruct.py): hand-worked values, Coates correction, matched
filter, range accuracy and false returns at the paper's operating point (docs/physics.md#reconstruction)."""
import math

import numpy as np
import pytest
from scipy.ndimage import correlate1d
from scipy.special import ndtr

from sim import reconstruct as rc
from sim.constants import C_M_PER_S
from sim.detector import Detector
from sim.scenario import DetectorConfig

PULSE_SIGMA_S = 5e-9 / 2.354820045  # 5 ns FWHM (scenario default)


def pulse_bins(n_bins, centre, sigma):
    """Bin-integrated Gaussian (bin k spans [k, k+1)); centre/sigma in bins, broadcastable."""
    k = np.arange(n_bins + 1)
    c = np.asarray(centre, float)[..., None]
    return np.diff(ndtr((k - c) / sigma), axis=-1)


def scene(det, pe, range_m, bg_events_per_gate):
    """Renderer-like inputs: ``pe`` signal photoelectrons per pulse (after PDE and fill)
    returning from ``range_m``, plus uniform background."""
    cfg = det.config
    eff = cfg.pde * cfg.fill_factor
    dt = cfg.tdc_bin_s
    centre = (2 * np.asarray(range_m) / C_M_PER_S - cfg.gate_start_s) / dt
    s = (np.asarray(pe)[..., None] / eff * pulse_bins(cfg.n_bins, centre, PULSE_SIGMA_S / dt)).astype(np.float32)
    b = np.full(det.shape, bg_events_per_gate / (eff * det.gate_s), np.float32)
    return s, b


def kw(cfg, **extra):
    return dict(pulses=cfg.pulses_per_frame, bin_width_s=cfg.tdc_bin_s, gate_start_s=cfg.gate_start_s,
                pulse_sigma_s=PULSE_SIGMA_S, jitter_sigma_s=cfg.timing_jitter_ps * 1e-12, **extra)


# ------------------------------------------------------------------ hand-worked values
def test_intensity_and_flux_by_hand():
    h = np.zeros((1, 3, 4), np.uint16)
    h[0, 0] = [1, 0, 2, 1]  # n = 4
    h[0, 1] = [5, 5, 0, 0]  # n = 10 = M
    n = rc.intensity(h)
    assert n.dtype == np.float32 and n.tolist() == [[4.0, 10.0, 0.0]]
    f = rc.flux_estimate(n, pulses=10)
    assert f[0, 0] == pytest.approx(-math.log(1 - 4 / 10))
    assert np.isinf(f[0, 1]) and f[0, 2] == 0
    with pytest.raises(ValueError, match="counts"):
        rc.flux_estimate(n, pulses=3)
    with pytest.raises(ValueError, match="pulses"):
        rc.flux_estimate(n, pulses=0)


def test_coates_by_hand():
    h = np.array([[5, 2, 3], [10, 0, 0]], np.uint16)  # M = 10
    n = rc.coates(h, pulses=10)
    # armed 10, 5, 3  ->  -ln(1 - 5/10), -ln(1 - 2/5), -ln(1 - 3/3) = inf
    assert n[0, 0] == pytest.approx(math.log(2)) and n[0, 1] == pytest.approx(-math.log(0.6))
    assert np.isinf(n[0, 2])
    assert np.isinf(n[1, 0]) and np.isnan(n[1, 1]) and np.isnan(n[1, 2])  # nothing armed after bin 0
    assert rc.armed_pulses(h, pulses=10).tolist() == [[10, 5, 3], [10, 0, 0]]
    with pytest.raises(ValueError, match="more detections than pulses"):
        rc.coates(h, pulses=8)


def test_bin_to_range_convention():
    # R = c (t0 + (k + 0.5) dt) / 2
    assert rc.bin_to_range(0, bin_width_s=1e-9, gate_start_s=2e-7) == pytest.approx(C_M_PER_S * (2e-7 + 0.5e-9) / 2)
    assert rc.bin_to_range(9.5, bin_width_s=1e-9, gate_start_s=0.0) == pytest.approx(C_M_PER_S * 10e-9 / 2)


def test_matched_filter_equals_direct_correlation(np_rng):
    x = np_rng.poisson(0.7, (5, 7, 123)).astype(np.float32)
    _, w = rc.pulse_kernel(bin_width_s=0.5e-9, pulse_sigma_s=PULSE_SIGMA_S, jitter_sigma_s=3e-10)
    got = rc.matched_filter(x, weights=w)
    want = correlate1d(x.astype(np.float64), w, axis=-1, mode="constant")
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="weights"):
        rc.matched_filter(x, weights=np.array([0.2, 0.8]))


# ------------------------------------------------------------------ Coates on simulated pile-up
def test_coates_recovers_flux_where_raw_histogram_is_biased():
    pulses = 20000
    cfg = DetectorConfig(gate_start_m=85.0, pulses_per_frame=pulses, timing_jitter_ps=0.0, crosstalk_probability=0.0,
                         hot_pixel_fraction=0.0, dead_pixel_fraction=0.0)
    det = Detector(cfg, 4, seed=1)
    s, b = scene(det, np.full((4, 4), 2.5), np.full((4, 4), 100.0), 0.5)
    truth = det.mean_events(s, b)[0, 0]
    hist = det.sample_histogram(s, b, np.random.default_rng(2)).sum((0, 1))  # 16 x 20000 pulses
    m_tot = 16 * pulses
    raw = hist / m_tot
    coates = rc.coates(hist, pulses=m_tot)
    biased = (raw < 0.8 * truth) & (truth > 0.1 * truth.max())  # raw low by > 20 %
    assert biased.sum() >= 8
    assert np.all(np.abs(coates[biased] / truth[biased] - 1) < 0.05)
    # and where there is no pile-up yet (before the return), raw and Coates agree
    early = np.arange(cfg.n_bins) < 100
    assert np.allclose(coates[early].mean(), truth[early].mean(), rtol=0.05)


# ------------------------------------------------------------------ range at the paper's operating point
def test_range_at_100m_with_paper_background():
    """64 x 64, M = 200, 0.75 background events per gate, detector defaults (gate moved to
    85-115 m; hot/dead pixels, 2 % crosstalk, 300 ps jitter). A 20 x 20 target at
    100 +- 0.5 m with 0.8-3 photoelectrons per pulse: range error below one TDC bin on
    >= 95 % of its live pixels. Noise-only pixels (not touching the target): false-return
    rate below false_alarm = 1e-3 (the documented Bonferroni bound)."""
    cfg = DetectorConfig(gate_start_m=85.0)
    det = Detector(cfg, 64, seed=0)
    bin_m = C_M_PER_S * cfg.tdc_bin_s / 2
    rng = np.random.default_rng(7)
    pe = np.zeros((64, 64))
    pe[22:42, 22:42] = np.linspace(0.8, 3.0, 400).reshape(20, 20)
    target = (pe > 0) & ~det.dead
    near = np.zeros((64, 64), bool)
    near[21:43, 21:43] = True  # target and its crosstalk neighbours
    noise_only = ~near
    errors, false, neighbour_returns = [], 0, 0
    for frame in range(3):
        truth = 100.0 + rng.uniform(-0.5, 0.5, (64, 64))
        s, b = scene(det, pe, truth, 0.75)
        hist = det.sample_histogram(s, b, rng)
        r = rc.detect_returns(hist, **kw(cfg))
        errors.append(np.abs(r.range_m - truth)[target] / bin_m)
        false += int(r.significant[noise_only].sum())
        neighbour_returns += int(r.significant[near & (pe == 0)].sum())
    err = np.concatenate(errors)
    assert np.isfinite(err).all()  # every target pixel returns
    assert np.mean(err < 1.0) >= 0.95
    rate = false / (3 * noise_only.sum())
    assert rate < 1e-3, rate
    # peak picking on the raw histogram fails here (pile-up and 4-bin pulse sigma)
    pk = rc.peak_range(hist, bin_width_s=cfg.tdc_bin_s, gate_start_s=cfg.gate_start_s)
    assert np.mean(np.abs(pk - truth)[target] < bin_m) < 0.5


def test_ml_range_attains_the_cramer_rao_bound():
    """0.45 pe per pulse, 0.75 background events per gate: the error spread of the
    default (ML) estimator is within 10 % of the Cramer-Rao bound of the first-photon
    model, and unbiased; the matched-filter peak alone (parabola) is > 10 % worse."""
    cfg = DetectorConfig(gate_start_m=85.0, timing_jitter_ps=0.0, crosstalk_probability=0.0, hot_pixel_fraction=0.0,
                         dead_pixel_fraction=0.0)
    det = Detector(cfg, 64, seed=0)
    dt = cfg.tdc_bin_s
    rng = np.random.default_rng(8)
    truth = 100.0 + rng.uniform(-0.5, 0.5, (64, 64))
    pe = 0.45
    s, b = scene(det, np.full((64, 64), pe), truth, 0.75)
    hist = det.sample_histogram(s, b, rng)
    bin_m = C_M_PER_S * dt / 2
    # Fisher information for the location: sum_k E[armed_k] (1 - q_k) / q_k (d lam_k / d tau)^2
    lam = det.mean_events(s, b)
    q = -np.expm1(-lam)
    armed = cfg.pulses_per_frame * np.exp(-(np.cumsum(lam, -1) - lam))
    sig = PULSE_SIGMA_S / dt
    c = (2 * truth / C_M_PER_S - cfg.gate_start_s) / dt
    zl = (np.arange(cfg.n_bins) - c[..., None]) / sig
    zh = zl + 1 / sig
    dlam = pe * (np.exp(-zl ** 2 / 2) - np.exp(-zh ** 2 / 2)) / (sig * math.sqrt(2 * math.pi))
    crb = np.sqrt(1 / (armed * (1 - q) / q * dlam ** 2).sum(-1)).mean()
    stds = {}
    for refine in ("ml", "parabola"):
        e = (rc.detect_returns(hist, **kw(cfg, refine=refine)).range_m - truth) / bin_m
        assert np.isfinite(e).mean() > 0.99
        e = e[np.isfinite(e)]
        stds[refine] = e.std()
        if refine == "ml":
            assert abs(e.mean()) < 3 * e.std() / math.sqrt(e.size)
    assert stds["ml"] == pytest.approx(crb, rel=0.10)
    assert stds["parabola"] > 1.10 * crb


def test_peak_picking_is_biased_under_pileup_and_ml_is_not():
    cfg = DetectorConfig(gate_start_m=85.0, crosstalk_probability=0.0, hot_pixel_fraction=0.0, dead_pixel_fraction=0.0)
    det = Detector(cfg, 32, seed=0)
    bin_m = C_M_PER_S * cfg.tdc_bin_s / 2
    rng = np.random.default_rng(9)
    truth = 100.0 + rng.uniform(-0.5, 0.5, (32, 32))
    s, b = scene(det, np.full((32, 32), 5.0), truth, 0.5)
    hist = det.sample_histogram(s, b, rng)
    pk = (rc.peak_range(hist, bin_width_s=cfg.tdc_bin_s, gate_start_s=cfg.gate_start_s) - truth) / bin_m
    ml = (rc.range_image(hist, **kw(cfg)) - truth) / bin_m
    assert np.nanmean(pk) < -2.0  # raw histogram peaks at the leading edge
    assert abs(np.nanmean(ml)) < 0.1
    assert np.isfinite(ml).all()


def test_false_returns_on_noise_only_frames_follow_false_alarm():
    cfg = DetectorConfig(gate_start_m=85.0, hot_pixel_fraction=0.02)
    det = Detector(cfg, 64, seed=3)
    s, b = scene(det, np.zeros((64, 64)), np.full((64, 64), 100.0), 1.0)
    rng = np.random.default_rng(10)
    rates = {1e-3: [], 0.3: []}
    for _ in range(3):
        hist = det.sample_histogram(s, b, rng)
        for fa in rates:
            r = rc.detect_returns(hist, **kw(cfg, false_alarm=fa))
            rates[fa].append(r.significant[~det.dead].mean())
            assert np.isnan(r.range_m[~r.significant]).all() and np.isfinite(r.range_m[r.significant]).all()
    assert np.mean(rates[1e-3]) < 1e-3
    assert np.mean(rates[0.3]) > 0.01  # the threshold is what controls the rate
    assert rc.intensity(hist)[det.dead].max() == 0


def test_reconstruction_rejects_bad_options():
    h = np.zeros((2, 2, 50), np.uint16)
    base = dict(pulses=10, bin_width_s=5e-10, gate_start_s=0.0, pulse_sigma_s=2e-9)
    for bad, msg in [(dict(pulses=0), "pulses"), (dict(refine="cubic"), "refine"), (dict(false_alarm=2.0), "false_alarm"),
                     (dict(pulse_sigma_s=-1.0), "pulse_sigma_s"), (dict(jitter_sigma_s=-1.0), "jitter_sigma_s"),
                     (dict(bin_width_s=0.0), "bin_width_s")]:
        with pytest.raises(ValueError, match=msg):
            rc.detect_returns(h, **{**base, **bad})
    with pytest.raises(ValueError, match="histogram"):
        rc.intensity(np.zeros((2, 2, 0)))
    r = rc.detect_returns(h, **base)  # empty frame: no returns, no warnings
    assert np.isnan(r.range_m).all() and not r.significant.any()
