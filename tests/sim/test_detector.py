"""Gm-APD detector (sim/detector.py): both sampling modes against an independent
per-pulse Bernoulli reference written here, the first-photon law, jitter, gate edges,
crosstalk, defects, determinism and input validation (docs/physics.md#gm-apd-detector)."""
import math

import numpy as np
import pytest
from scipy.special import ndtr
from scipy.stats import chi2_contingency, chisquare

import sim
from sim.constants import C_M_PER_S
from sim.detector import Detector, Events, events_to_histogram, jitter_kernel
from sim.scenario import DetectorConfig, scenario_from_dict

DT_PS = 500.0
BIN_M = C_M_PER_S * DT_PS * 1e-12 / 2


def config(n_bins=48, **kw):
    """A defect-free, crosstalk-free detector with exactly ``n_bins`` TDC bins."""
    base = dict(tdc_bin_ps=DT_PS, gate_start_m=0.0, gate_width_m=n_bins * BIN_M, hot_pixel_fraction=0.0,
                dead_pixel_fraction=0.0, crosstalk_probability=0.0)
    base.update(kw)
    cfg = DetectorConfig(**base)
    assert cfg.n_bins == n_bins
    return cfg


def gauss_bins(n_bins, centre, sigma):
    """Fraction of a Gaussian pulse (centre, sigma in bins; bin k spans [k, k+1)) per bin."""
    return np.diff(ndtr((np.arange(n_bins + 1) - centre) / sigma))


def inputs(det, shape, signal_pe, bg_events_per_gate, centre=20.0, sigma=3.0):
    """Renderer-like inputs giving ``signal_pe`` photoelectrons per pulse (after PDE and
    fill) and ``bg_events_per_gate`` background events per gate (before DCR)."""
    k = det.n_bins
    eff = det.config.pde * det.config.fill_factor
    s = np.broadcast_to(np.asarray(signal_pe, float)[..., None] * gauss_bins(k, centre, sigma) / eff, (*shape, k))
    b = np.broadcast_to(np.asarray(bg_events_per_gate, float) / (eff * k * DT_PS * 1e-12), shape)
    return np.ascontiguousarray(s, np.float32), np.ascontiguousarray(b, np.float32)


def mean_events_by_hand(cfg, s, b):
    """N_k = pde fill (S_k + B dt) + DCR dt, written out independently of the module."""
    dt = cfg.tdc_bin_ps * 1e-12
    eff = cfg.pde * cfg.fill_factor
    return eff * (s.astype(np.float64) + b[..., None].astype(np.float64) * dt) + cfg.dark_count_rate_hz * dt


# ------------------------------------------------------------------ the reference
def reference_times(n_mean, *, pulses, rng, jitter_sigma_bins=0.0, crosstalk=0.0, chunk=400):
    """Straightforward per-pulse simulation: recorded TDC bin of every (pulse, pixel), -1 if none.

    Each bin of each pixel of each pulse holds a primary event with probability
    1 - exp(-N_k) (Bernoulli); the avalanche is the first such bin. Crosstalk: one coin per
    pulse, source pixel and direction; a coin fires the target in the source's avalanche
    bin unless it fired earlier; iterated to the fixed point (cascades). Jitter: the bin
    moves by the difference of two Poisson(s^2 / 2) draws (a discrete Gaussian of
    variance s^2); outside the gate the detection is lost.
    """
    h, w, k = n_mean.shape
    q = -np.expm1(-n_mean)
    rec = np.full((pulses, h, w), -1, np.int64)
    for m0 in range(0, pulses, chunk):
        c = min(chunk, pulses - m0)
        hit = rng.random((c, h, w, k)) < q
        t = np.where(hit.any(-1), hit.argmax(-1), k)
        if crosstalk > 0:
            coin = rng.random((4, c, h, w)) < crosstalk  # up, down, left, right of the source
            while True:
                new = t.copy()
                new[:, :-1, :] = np.minimum(new[:, :-1, :], np.where(coin[0][:, 1:, :], t[:, 1:, :], k))
                new[:, 1:, :] = np.minimum(new[:, 1:, :], np.where(coin[1][:, :-1, :], t[:, :-1, :], k))
                new[:, :, :-1] = np.minimum(new[:, :, :-1], np.where(coin[2][:, :, 1:], t[:, :, 1:], k))
                new[:, :, 1:] = np.minimum(new[:, :, 1:], np.where(coin[3][:, :, :-1], t[:, :, :-1], k))
                if np.array_equal(new, t):
                    break
                t = new
        fired = t < k
        if jitter_sigma_bins > 0:
            lam = jitter_sigma_bins ** 2 / 2
            tj = t + rng.poisson(lam, t.shape) - rng.poisson(lam, t.shape)
        else:
            tj = t
        rec[m0:m0 + c] = np.where(fired & (tj >= 0) & (tj < k), tj, -1)
    return rec


def times_to_hist(rec, k):
    """(M, H, W) recorded bins -> (H, W, K) histogram."""
    m, h, w = rec.shape
    pix = np.broadcast_to(np.arange(h * w).reshape(h, w), rec.shape)
    ok = rec >= 0
    return np.bincount(pix[ok] * k + rec[ok], minlength=h * w * k).reshape(h, w, k)


def events_to_times(ev: Events):
    rec = np.full((ev.pulses, *ev.shape), -1, np.int64)
    rec[ev.pulse, ev.row, ev.col] = ev.tdc_bin
    return rec


# ------------------------------------------------------------------ statistics helpers
def with_none(hist_pooled, n_trials):
    """Append the 'no detection' category to pooled bin counts."""
    return np.append(hist_pooled, n_trials - hist_pooled.sum())


def merge_columns(table, min_count=10):
    """Merge adjacent columns left to right until every row of each column holds >= min_count."""
    cols, acc = [], np.zeros(table.shape[0])
    for col in table.T:
        acc = acc + col
        if acc.min() >= min_count:
            cols.append(acc)
            acc = np.zeros(table.shape[0])
    if acc.sum():
        if cols:
            cols[-1] = cols[-1] + acc
        else:
            cols.append(acc)
    return np.array(cols).T


def two_sample_p(a, b):
    """p-value that two count vectors come from the same categorical law."""
    t = merge_columns(np.vstack([a, b]).astype(float))
    if t.shape[1] < 2:
        return 1.0
    return chi2_contingency(t, correction=False)[1]


def gof_p(counts, probs):
    """Goodness of fit of counts to category probabilities (merged to >= 10 expected)."""
    exp = probs / probs.sum() * counts.sum()
    t = merge_columns(np.vstack([exp, counts]))
    return chisquare(t[1], t[0]).pvalue


# ------------------------------------------------------------------ 1. both modes vs the reference
REGIMES = {
    "low-flux": dict(signal_pe=0.1, bg=0.05),
    "pile-up": dict(signal_pe=3.0, bg=0.2),
    "strong-background": dict(signal_pe=0.5, bg=1.5),
}


@pytest.mark.parametrize("regime", list(REGIMES))
def test_modes_match_per_pulse_reference(regime):
    pulses, shape = 2000, (4, 4)
    cfg = config(timing_jitter_ps=DT_PS, pulses_per_frame=pulses)  # jitter sigma = 1 bin
    det = Detector(cfg, shape, seed=1)
    s, b = inputs(det, shape, REGIMES[regime]["signal_pe"], REGIMES[regime]["bg"])
    n_trials = pulses * shape[0] * shape[1]
    k = cfg.n_bins

    ref = with_none(times_to_hist(reference_times(mean_events_by_hand(cfg, s, b), pulses=pulses, jitter_sigma_bins=1.0,
                                                  rng=np.random.default_rng(10)), k).sum((0, 1)), n_trials)
    hist = with_none(det.sample_histogram(s, b, np.random.default_rng(11)).sum((0, 1)), n_trials)
    ev = with_none(det.sample_events(s, b, np.random.default_rng(12)).to_histogram().sum((0, 1)), n_trials)

    assert two_sample_p(ref, hist) > 1e-3
    assert two_sample_p(ref, ev) > 1e-3
    assert two_sample_p(hist, ev) > 1e-3
    prob, none = det.first_detection_law(s, b)
    law = np.append(prob[0, 0], none[0, 0])
    assert gof_p(hist, law) > 1e-3
    assert gof_p(ev, law) > 1e-3
    if regime == "pile-up":
        # the test has power: jitter applied to N_k (not to the detections) is rejected
        # (by a 10x larger sample: the two laws differ by ~1 % per bin)
        d, w = jitter_kernel(1.0)
        n = mean_events_by_hand(cfg, s, b)[0, 0]
        nj = np.convolve(n, w)[d.size // 2: d.size // 2 + k]
        lam = np.cumsum(nj)
        wrong = np.exp(-(lam - nj)) * -np.expm1(-nj)
        big = Detector(config(timing_jitter_ps=DT_PS, pulses_per_frame=10 * pulses), shape, seed=1)
        sample = with_none(big.sample_histogram(s, b, np.random.default_rng(13)).sum((0, 1)), 10 * n_trials)
        assert gof_p(sample, law) > 1e-3
        assert gof_p(sample, np.append(wrong, 1 - wrong.sum())) < 1e-9


# ------------------------------------------------------------------ 2. detection probability
@pytest.mark.parametrize("mode", ["histogram", "events"])
def test_detection_probability_is_one_minus_exp_sum_n(mode):
    pulses = 4000
    cfg = config(pulses_per_frame=pulses, timing_jitter_ps=0.0)
    det = Detector(cfg, (8, 8), seed=2)
    levels = np.array([0.0, 0.02, 0.1, 0.3, 0.7, 1.5, 3.0, 6.0])  # signal pe per pulse, one per row
    s, b = inputs(det, (8, 8), np.repeat(levels[:, None], 8, 1), np.linspace(0.05, 1.2, 8)[None, :].repeat(8, 0))
    p_true = 1 - np.exp(-mean_events_by_hand(cfg, s, b).sum(-1))
    rng = np.random.default_rng(20)
    hist = det.sample_histogram(s, b, rng) if mode == "histogram" else det.sample_events(s, b, rng).to_histogram()
    p_hat = hist.sum(-1) / pulses
    # pooled per signal level (8 pixels each): within 3 standard errors
    for r in range(8):
        var = (p_true[r] * (1 - p_true[r])).sum() / pulses
        assert abs(p_hat[r].sum() - p_true[r].sum()) < 3 * math.sqrt(var) + 1e-12, (r, p_hat[r], p_true[r])


@pytest.mark.parametrize("mode", ["histogram", "events"])
def test_gate_edges_lose_jittered_detections(mode):
    """A return at the gate start loses the detections jittered before the gate, as the law says."""
    pulses = 20000
    cfg = config(n_bins=24, pulses_per_frame=pulses, timing_jitter_ps=2 * DT_PS, dark_count_rate_hz=0.0)
    det = Detector(cfg, (2, 2), seed=3)
    s, _ = inputs(det, (2, 2), 0.5, 0.0, centre=1.0, sigma=1.0)
    b = np.zeros((2, 2), np.float32)
    rng = np.random.default_rng(30)
    hist = det.sample_histogram(s, b, rng) if mode == "histogram" else det.sample_events(s, b, rng).to_histogram()
    p_law = 1 - det.first_detection_law(s, b)[1]
    p_fire = 1 - np.exp(-mean_events_by_hand(cfg, s, b).sum(-1))
    assert (p_fire - p_law).min() > 0.05  # a sizeable part is lost
    n = hist.sum() / pulses / 4
    assert abs(n - p_law.mean()) < 3 * math.sqrt(p_law.mean() * (1 - p_law.mean()) / pulses / 4)


# ------------------------------------------------------------------ 3. timing jitter
@pytest.mark.parametrize("mode", ["histogram", "events"])
def test_timing_spread_adds_pulse_and_jitter_in_quadrature(mode):
    pulses, dt_ps = 20000, 100.0
    sigma_pulse_ps, sigma_jitter_ps = 400.0, 600.0
    k = 200
    cfg = DetectorConfig(tdc_bin_ps=dt_ps, gate_start_m=0.0, gate_width_m=k * C_M_PER_S * dt_ps * 1e-12 / 2,
                         timing_jitter_ps=sigma_jitter_ps, pulses_per_frame=pulses, dark_count_rate_hz=0.0,
                         hot_pixel_fraction=0.0, dead_pixel_fraction=0.0, crosstalk_probability=0.0)
    det = Detector(cfg, (4, 4), seed=4)
    eff = cfg.pde * cfg.fill_factor
    s = np.broadcast_to(0.05 / eff * gauss_bins(k, 100.0, sigma_pulse_ps / dt_ps), (4, 4, k)).astype(np.float32)
    b = np.zeros((4, 4), np.float32)
    rng = np.random.default_rng(40)
    hist = det.sample_histogram(s, b, rng) if mode == "histogram" else det.sample_events(s, b, rng).to_histogram()
    counts = hist.sum((0, 1)).astype(float)
    t = (np.arange(k) + 0.5) * dt_ps
    mean = (counts * t).sum() / counts.sum()
    var = (counts * (t - mean) ** 2).sum() / counts.sum() - dt_ps ** 2 / 12  # Sheppard's correction
    expected = math.hypot(sigma_pulse_ps, sigma_jitter_ps)
    assert math.sqrt(var) == pytest.approx(expected, rel=0.05)  # without jitter: 400 ps, 45 % off


def test_jitter_kernel_is_a_discrete_gaussian_of_variance_s2(np_rng):
    for s in (0.2, 0.6, 1.0, 2.5):
        d, w = jitter_kernel(s)
        assert w.sum() == pytest.approx(1.0) and np.allclose(w, w[::-1])
        assert (w * d ** 2).sum() == pytest.approx(s * s, rel=1e-6)
        x = np_rng.poisson(s * s / 2, 400_000) - np_rng.poisson(s * s / 2, 400_000)
        counts = np.array([(x == di).sum() for di in d])
        assert gof_p(counts, w) > 1e-3
        if s >= 2.5:  # close to the sampled Gaussian
            g = np.exp(-0.5 * (d / s) ** 2)
            assert np.abs(w - g / g.sum()).max() < 0.005
    assert jitter_kernel(0.0)[1].tolist() == [1.0]


# ------------------------------------------------------------------ 4. crosstalk
def _bright_centre(p_xt, pulses, jitter_ps=0.0, n=5):
    cfg = config(pulses_per_frame=pulses, crosstalk_probability=p_xt, timing_jitter_ps=jitter_ps)
    det = Detector(cfg, (n, n), seed=5)
    pe = np.zeros((n, n))
    pe[n // 2, n // 2] = 3.0
    s, b = inputs(det, (n, n), pe, 0.3)
    return cfg, det, s, b


CLASSES = {"centre": [(2, 2)], "neighbour": [(1, 2), (3, 2), (2, 1), (2, 3)],
           "diagonal": [(1, 1), (1, 3), (3, 1), (3, 3)], "far": [(0, 0), (0, 4), (4, 0), (4, 4)]}


def _pooled(hist, cls, pulses):
    return with_none(sum(hist[p] for p in CLASSES[cls]), pulses * len(CLASSES[cls]))


def test_events_crosstalk_matches_per_pulse_reference():
    pulses, p_xt = 8000, 0.2
    cfg, det, s, b = _bright_centre(p_xt, pulses)
    k = cfg.n_bins
    ref_t = reference_times(mean_events_by_hand(cfg, s, b), pulses=pulses, crosstalk=p_xt, rng=np.random.default_rng(50))
    ev = det.sample_events(s, b, np.random.default_rng(51))
    ev_t = events_to_times(ev)
    ref_h, ev_h = times_to_hist(ref_t, k), ev.to_histogram()
    for cls in CLASSES:
        assert two_sample_p(_pooled(ref_h, cls, pulses), _pooled(ev_h, cls, pulses)) > 1e-3, cls
    # crosstalk is per pulse: the centre and a neighbour fire in the same bin far more often
    # than independence allows, equally often in both
    def coincidences(t):
        c = t[:, 2, 2]
        return sum(int(((t[:, r, q] == c) & (c >= 0)).sum()) for r, q in CLASSES["neighbour"])
    n_ref, n_ev = coincidences(ref_t), coincidences(ev_t)
    n = 4 * pulses
    p_pool = (n_ref + n_ev) / (2 * n)
    assert abs(n_ref - n_ev) / n < 4 * math.sqrt(2 * p_pool * (1 - p_pool) / n)
    # expected ~ p_xt * P(centre fires) = 0.2 * 0.95 per pair and pulse (plus chance and reverse crosstalk)
    assert n_ev / n == pytest.approx(p_xt * (1 - math.exp(-mean_events_by_hand(cfg, s, b)[2, 2].sum())), rel=0.15)
    # one detection per pixel per pulse, sorted, small integer types
    key = (ev.pulse.astype(np.int64) * 25 + ev.row * 5 + ev.col)
    assert np.all(np.diff(key) > 0)
    assert ev.pulse.dtype == np.uint32 and ev.row.dtype == np.uint16 and ev.tdc_bin.dtype == np.uint32
    assert np.array_equal(events_to_histogram(ev), ev_h) and ev_h.sum() == len(ev)


def test_histogram_crosstalk_approximation_small_p():
    """p_xt = 0.02: histogram mode (independent sources) agrees with exact events mode
    (with jitter), and the neighbours' excess follows the first-order law
    1 - S_v prod_u (1 - p F_u) (without jitter, so that no detection leaves the gate)."""
    pulses, p_xt = 20000, 0.02
    cfg, det, s, b = _bright_centre(p_xt, pulses, jitter_ps=300.0)
    hist = det.sample_histogram(s, b, np.random.default_rng(60))
    ev = det.sample_events(s, b, np.random.default_rng(61)).to_histogram()
    for cls in CLASSES:
        assert two_sample_p(_pooled(hist, cls, pulses), _pooled(ev, cls, pulses)) > 1e-3, cls
    cfg, det, s, b = _bright_centre(p_xt, pulses)
    hist = det.sample_histogram(s, b, np.random.default_rng(62))
    ev = det.sample_events(s, b, np.random.default_rng(63)).to_histogram()
    n = mean_events_by_hand(cfg, s, b)
    f_centre = 1 - math.exp(-n[2, 2].sum())
    s_nbr = math.exp(-n[1, 2].sum())
    # neighbour (1, 2) of the centre also touches (0, 2), (1, 1), (1, 3): background sources
    f_bg = 1 - math.exp(-n[0, 2].sum())
    p_first_order = 1 - s_nbr * (1 - p_xt * f_centre) * (1 - p_xt * f_bg) ** 3
    for h in (hist, ev):
        got = sum(h[p].sum() for p in CLASSES["neighbour"]) / (4 * pulses)
        assert abs(got - p_first_order) < 3 * math.sqrt(p_first_order * (1 - p_first_order) / (4 * pulses))
    assert p_first_order - (1 - s_nbr) > 0.01  # crosstalk is visible


def test_histogram_crosstalk_tree_approximation_holds_at_strong_crosstalk():
    """p_xt = 0.2: cascades matter (the first-order law is off by > 0.03), and histogram
    mode (tree approximation, cascades included) still matches exact events mode in every
    pixel class (chi-square on the pooled histograms; the neglected 4-cycles are O(p^4))."""
    pulses, p_xt = 20000, 0.2
    cfg, det, s, b = _bright_centre(p_xt, pulses)
    hist = det.sample_histogram(s, b, np.random.default_rng(70))
    ev = det.sample_events(s, b, np.random.default_rng(71)).to_histogram()
    for cls in CLASSES:
        assert two_sample_p(_pooled(hist, cls, pulses), _pooled(ev, cls, pulses)) > 1e-3, cls
    n = mean_events_by_hand(cfg, s, b)
    f_centre, f_bg = 1 - math.exp(-n[2, 2].sum()), 1 - math.exp(-n[0, 2].sum())
    first_order = 1 - math.exp(-n[1, 2].sum()) * (1 - p_xt * f_centre) * (1 - p_xt * f_bg) ** 3
    got = sum(ev[p].sum() for p in CLASSES["neighbour"]) / (4 * pulses)
    assert got - first_order > 0.03


# ------------------------------------------------------------------ 5. defects, determinism
def test_defect_map_fixed_by_seed_and_applied_every_frame():
    cfg = DetectorConfig(hot_pixel_fraction=0.05, dead_pixel_fraction=0.02, hot_pixel_rate_hz=5e6, gate_start_m=85.0,
                         crosstalk_probability=0.0)
    det = Detector(cfg, 64, seed=7)
    same = Detector(cfg, 64, seed=7)
    other = Detector(cfg, 64, seed=8)
    assert np.array_equal(det.hot, same.hot) and np.array_equal(det.dead, same.dead)
    assert not np.array_equal(det.hot, other.hot)
    n = 64 * 64
    for frac, mask in ((0.05, det.hot), (0.02, det.dead)):
        assert abs(mask.sum() - frac * n) < 4 * math.sqrt(n * frac)
    assert not (det.hot & det.dead).any()
    s, b = inputs(det, (64, 64), 0.0, 0.2, centre=200.0, sigma=4.0)
    p_hot = 1 - math.exp(-mean_events_by_hand(cfg, s, b)[0, 0].sum() + cfg.dark_count_rate_hz * det.gate_s
                         - 5e6 * det.gate_s)
    for i in range(3):
        for h in (det.sample_histogram(s, b, np.random.default_rng(i)),
                  det.sample_events(s, b, np.random.default_rng(100 + i)).to_histogram()):
            n_det = h.sum(-1)
            assert n_det[det.dead].max() == 0
            # hot pixels fire at their raised rate (pooled over hot pixels, 3 SE)
            got = n_det[det.hot].mean() / cfg.pulses_per_frame
            assert abs(got - p_hot) < 3 * math.sqrt(p_hot * (1 - p_hot) / (cfg.pulses_per_frame * det.hot.sum()))
    assert det.dcr_hz[det.hot].min() == 5e6 and det.dcr_hz[det.dead].max() == 0


def test_dead_pixels_are_not_fired_by_crosstalk():
    cfg = config(pulses_per_frame=2000, crosstalk_probability=0.2, dead_pixel_fraction=0.3)
    det = Detector(cfg, (8, 8), seed=9)
    assert det.dead.any()
    s, b = inputs(det, (8, 8), 5.0, 1.0)
    assert det.sample_histogram(s, b, np.random.default_rng(1)).sum(-1)[det.dead].max() == 0
    assert det.sample_events(s, b, np.random.default_rng(1)).to_histogram().sum(-1)[det.dead].max() == 0


def test_events_mode_in_pulse_chunks(monkeypatch):
    """Events mode works through the pulses in chunks; the chunking changes nothing in law."""
    import sim.detector as detector_module

    monkeypatch.setattr(detector_module, "_PULSE_CHUNK_ELEMS", 7 * 16)  # 7 pulses per chunk
    pulses = 3000
    cfg = config(pulses_per_frame=pulses, timing_jitter_ps=DT_PS, crosstalk_probability=0.05)
    det = Detector(cfg, (4, 4), seed=1)
    s, b = inputs(det, (4, 4), 2.0, 0.5)
    ev = det.sample_events(s, b, np.random.default_rng(80))
    assert ev.pulse.min() == 0 and ev.pulse.max() == pulses - 1
    assert np.all(np.diff(ev.pulse.astype(np.int64) * 16 + ev.row * 4 + ev.col) > 0)
    monkeypatch.undo()
    whole = det.sample_events(s, b, np.random.default_rng(81))
    assert two_sample_p(with_none(ev.to_histogram().sum((0, 1)), 16 * pulses),
                        with_none(whole.to_histogram().sum((0, 1)), 16 * pulses)) > 1e-3


@pytest.mark.parametrize("mode", ["histogram", "events"])
def test_same_seed_same_bytes(mode):
    cfg = DetectorConfig(gate_start_m=85.0, mode=mode)
    det = Detector(cfg, 16, seed=3)
    s, b = inputs(det, (16, 16), np.linspace(0, 2, 256).reshape(16, 16), 0.7, centre=200.0, sigma=4.2)
    a = det.sample(s, b, np.random.default_rng(5))
    again = Detector(cfg, 16, seed=3).sample(s, b, np.random.default_rng(5))
    other = det.sample(s, b, np.random.default_rng(6))
    assert a.histogram.tobytes() == again.histogram.tobytes()
    assert a.histogram.tobytes() != other.histogram.tobytes()
    if mode == "events":
        assert a.events.tdc_bin.tobytes() == again.events.tdc_bin.tobytes()
        assert np.array_equal(a.events.to_histogram(), a.histogram)
    else:
        assert a.events is None
    assert a.histogram.dtype == np.uint8  # M = 200 <= 255: the narrowest dtype that holds M (histogram_dtype)
    # inputs are not modified
    s2, b2 = inputs(det, (16, 16), np.linspace(0, 2, 256).reshape(16, 16), 0.7, centre=200.0, sigma=4.2)
    assert np.array_equal(s, s2) and np.array_equal(b, b2)


# ------------------------------------------------------------------ 6. truth helpers
def test_expected_flux_truth():
    cfg = DetectorConfig(gate_start_m=85.0, hot_pixel_fraction=0.05, dead_pixel_fraction=0.05)
    det = Detector(cfg, 16, seed=11)
    s, b = inputs(det, (16, 16), np.linspace(0, 2, 256).reshape(16, 16), 0.7, centre=200.0, sigma=4.2)
    eff = cfg.pde * cfg.fill_factor
    sig = det.expected_signal_pe(s)
    bg = det.expected_background_pe(b)
    assert sig.dtype == np.float32 and bg.dtype == np.float32
    live = ~det.dead
    np.testing.assert_allclose(sig[live], (eff * s.sum(-1, dtype=np.float64))[live], rtol=1e-5)
    np.testing.assert_allclose(sig[live], np.linspace(0, 2, 256).reshape(16, 16)[live], rtol=1e-4, atol=1e-6)
    gate = cfg.n_bins * cfg.tdc_bin_s
    dcr = np.where(det.hot, cfg.hot_pixel_rate_hz, cfg.dark_count_rate_hz)
    np.testing.assert_allclose(bg[live], ((eff * b + dcr) * gate)[live], rtol=1e-5)
    assert sig[det.dead].max(initial=0) == 0 and bg[det.dead].max(initial=0) == 0
    # consistent with the detector's own law: sum_k N_k = signal_pe + background_pe
    np.testing.assert_allclose(det.mean_events(s, b).sum(-1), sig + bg, rtol=1e-4, atol=1e-7)


# ------------------------------------------------------------------ 7. validation
GOOD = {"sensor": {}, "laser": {}, "detector": {}, "atmosphere": {}, "target": {"model": "plate"}}


@pytest.mark.parametrize("field, value, message", [
    ("pde", 1.5, "detector.pde"),
    ("pde", 0.0, "detector.pde"),
    ("fill_factor", 1.2, "detector.fill_factor"),
    ("dark_count_rate_hz", -1.0, "detector.dark_count_rate_hz"),
    ("hot_pixel_rate_hz", -5.0, "detector.hot_pixel_rate_hz"),
    ("hot_pixel_fraction", 1.5, "detector.hot_pixel_fraction"),
    ("gate_width_m", 0.01, "detector.gate_width_m"),
    ("timing_jitter_ps", -1.0, "detector.timing_jitter_ps"),
    ("tdc_bin_ps", 0.0, "detector.tdc_bin_ps"),
    ("crosstalk_probability", -0.1, "detector.crosstalk_probability"),
    ("pulses_per_frame", 0, "detector.pulses_per_frame"),
])
def test_impossible_parameters_name_the_field(field, value, message):
    data = {k: dict(v) for k, v in GOOD.items()}
    data["detector"] = {field: value}
    with pytest.raises(sim.ScenarioError, match=message):
        scenario_from_dict(data)


def test_bad_arrays_are_rejected_naming_the_argument():
    det = Detector(config(), (4, 4), seed=0)
    s, b = inputs(det, (4, 4), 1.0, 0.5)
    rng = np.random.default_rng(0)
    bad = s.copy()
    bad[1, 1, 3] = -1e-3
    cases = [
        ((bad, b), "signal_photons: must be >= 0"),
        ((np.where(np.isclose(s, s.max()), np.nan, s), b), "signal_photons"),
        ((np.where(np.isclose(s, s.max()), np.inf, s), b), "signal_photons: must be finite"),
        ((s[:, :, :-1], b), r"signal_photons: expected shape \(4, 4, 48\)"),
        ((s, b[:3]), r"background_rate_hz: expected shape \(4, 4\)"),
        ((s, -b), "background_rate_hz: must be finite and >= 0"),
        ((s, np.full_like(b, np.nan)), "background_rate_hz"),
    ]
    for args, msg in cases:
        for fn in (det.sample_histogram, det.sample_events):
            with pytest.raises(ValueError, match=msg):
                fn(*args, rng)
    with pytest.raises(TypeError, match="rng"):
        det.sample_histogram(s, b, 42)
    with pytest.raises(ValueError, match="pixels"):
        Detector(config(), (0, 4), seed=0)
    with pytest.raises(ValueError, match="seed"):
        Detector(config(), 4, seed=-1)
    with pytest.raises(TypeError, match="config"):
        Detector({"pde": 0.3}, 4, seed=0)


# ------------------------------------------------------------------ spinning propellers: blade states
RPM, F_REP = 5500.0, 20_000.0
N_STATES = 36  # phase bins of 5 deg of blade angle over the 180 deg pattern period


def blade_cover(psi_deg):
    """Blade coverage of the test pixel at blade angle psi: the pixel's footprint lies
    under a blade while psi mod 180 is in [40, 70) deg (both edges on the 5 deg phase grid)."""
    p = np.mod(psi_deg, 180.0)
    return ((p >= 40.0) & (p < 70.0)).astype(float)


def blade_frames(det, body_pe, blade_pe, bg, frames, rng):
    """Per frame: a random rotor phase, the per-pulse blade coverage (pulse by pulse, the
    blade angle stepping 8.25 deg per pulse at 5500 rpm and 20 kHz) and the detector's
    SignalStates for the same frame (one state per 5 deg phase bin that a pulse falls in)."""
    from sim.blade_states import SignalStates, blade_schedule

    period = 60.0 / (2 * RPM)
    shape = det.shape
    s_body, b = inputs(det, shape, body_pe, bg)
    s_blade, _ = inputs(det, shape, blade_pe, bg, centre=14.0)
    out = []
    for _ in range(frames):
        t_mid = rng.uniform(0, 10 * period)
        t = t_mid + (np.arange(det.pulses) - (det.pulses - 1) / 2) / F_REP
        cover = blade_cover(360.0 * RPM / 60.0 * t)  # (M,) per pulse
        sched = blade_schedule(period, t_mid, det.pulses, F_REP, N_STATES)
        c_state = blade_cover(360.0 * RPM / 60.0 * sched.times_s)
        sig = (s_body[None] + c_state[:, None, None, None] * s_blade[None]).astype(np.float32)
        states = SignalStates(sig, np.broadcast_to(b, sig.shape[:3]).astype(np.float32), sched.pulse_state)
        out.append((cover, states, s_body, s_blade, b))
    return out


def per_pulse_reference(cfg, frame, rng):
    """Independent per-pulse reference of one frame: each pulse its own blade coverage,
    Bernoulli primaries per bin, the first one recorded (reference_times, one pulse at a time
    grouped by coverage). Returns the (H, W, K) histogram."""
    cover, _, s_body, s_blade, b = frame
    k = cfg.n_bins
    hist = 0
    for c in np.unique(cover):
        n = mean_events_by_hand(cfg, (s_body + c * s_blade).astype(np.float32), b)
        hist = hist + times_to_hist(reference_times(n, pulses=int((cover == c).sum()), rng=rng), k)
    return hist


@pytest.mark.parametrize("flux", ["low", "high"])
@pytest.mark.parametrize("mode", ["histogram", "events"])
def test_blade_states_match_per_pulse_reference(flux, mode):
    """Each pulse sees one blade angle: the detector's blade-state sampling matches a
    pulse-by-pulse reference (chi-square, fixed seeds) at low flux, where the law of the
    time-averaged flux agrees to first order, and at high flux, where the time-averaged
    flux's law is rejected (it overstates the detections)."""
    body_pe, blade_pe = (0.02, 0.05) if flux == "low" else (0.3, 20.0)
    pulses, shape, frames = 200, (2, 2), 40
    cfg = config(pulses_per_frame=pulses, mode=mode)
    det = Detector(cfg, shape, seed=1)
    rng = np.random.default_rng(20)
    data = blade_frames(det, body_pe, blade_pe, 0.05, frames, rng)
    ref = sum(per_pulse_reference(cfg, f, rng) for f in data)
    mix = sum(det.sample(None, None, np.random.default_rng(100 + i), states=f[1]).histogram.astype(np.int64)
              for i, f in enumerate(data))
    avg_law = 0.0
    avg = 0
    for i, (cover, states, s_body, s_blade, b) in enumerate(data):
        s_avg = (s_body + cover.mean() * s_blade).astype(np.float32)  # the time-averaged surface
        avg = avg + det.sample(s_avg, b, np.random.default_rng(200 + i)).histogram.astype(np.int64)
        avg_law = avg_law + det.first_detection_law(s_avg, b)[0][0, 0]
    n_trials = pulses * frames * shape[0] * shape[1]
    ref_c, mix_c, avg_c = (with_none(h.sum((0, 1)), n_trials) for h in (ref, mix, avg))
    assert two_sample_p(ref_c, mix_c) > 1e-3
    mix_law = sum(det.states_law(f[1])[0][0, 0] for f in data) / frames
    assert gof_p(mix_c, np.append(mix_law, 1 - mix_law.sum())) > 1e-3
    if flux == "low":
        assert two_sample_p(ref_c, avg_c) > 1e-3
        assert abs(avg_law.sum() / frames - mix_law.sum()) < 0.01 * mix_law.sum()
    else:
        assert two_sample_p(ref_c, avg_c) < 1e-9
        assert avg_c[:-1].sum() > 1.2 * ref_c[:-1].sum()  # the time average overstates the detections
        assert avg_law.sum() / frames > 1.2 * mix_law.sum()


def test_blade_states_without_spread_are_the_plain_sampler():
    """One state covering every pulse draws the same bytes as the plain sampler."""
    from sim.blade_states import SignalStates

    for mode in ("histogram", "events"):
        cfg = config(pulses_per_frame=300, mode=mode, timing_jitter_ps=DT_PS, crosstalk_probability=0.05)
        det = Detector(cfg, (5, 5), seed=3)
        s, b = inputs(det, (5, 5), 2.0, 0.3)
        plain = det.sample(s, b, np.random.default_rng(7)).histogram
        st = SignalStates(s[None], b[None], np.zeros(300, np.int64))
        one = det.sample(None, None, np.random.default_rng(7), states=st).histogram
        assert np.array_equal(plain, one)


def test_blade_states_bad_input_names_the_field():
    from sim.blade_states import SignalStates

    det = Detector(config(pulses_per_frame=10), (2, 2), seed=0)
    s, b = inputs(det, (2, 2), 1.0, 0.1)
    with pytest.raises(ValueError, match="states.pulse_state"):
        det.sample_states(SignalStates(s[None], b[None], np.zeros(9, np.int64)), np.random.default_rng(0))
    with pytest.raises(ValueError, match="states"):
        det.sample_states(SignalStates(s[None], b[None], np.full(10, 1)), np.random.default_rng(0))


def test_histogram_dtype_is_the_narrowest_that_holds_m():
    from sim.detector import histogram_dtype

    assert [histogram_dtype(m) for m in (1, 255, 256, 65535, 65536)] == [np.uint8, np.uint8, np.uint16, np.uint16,
                                                                           np.uint32]
    # every pulse detected in one bin: M counts, no wrap-around at the dtype's edge
    for m in (255, 256):
        cfg = config(n_bins=4, pulses_per_frame=m, timing_jitter_ps=0.0, dark_count_rate_hz=0.0)
        det = Detector(cfg, 1, seed=0)
        s = np.zeros((1, 1, 4), np.float32)
        s[..., 1] = 1e3  # certain detection in bin 1
        h = det.sample(s, np.zeros((1, 1), np.float32), np.random.default_rng(0)).histogram
        assert h.dtype == histogram_dtype(m) and h[0, 0].tolist() == [0, m, 0, 0]


@pytest.mark.parametrize("jitter_ps", [0.0, 300.0, 1000.0, 3000.0])  # 3 ns: a gate narrower than 2 x the jitter reach
def test_background_only_pixels_follow_the_first_photon_law(jitter_ps):
    """Pixels without signal (the bulk of a frame, drawn by the background-only sampler:
    a truncated geometric, jitter, gate edges) against the exact jittered first-photon law
    (:meth:`Detector.first_detection_law`): chi-square per pixel over the bins and "none",
    at rates from 0.01 to 6 events per gate (incl. a hot pixel's)."""
    pulses, k = 100000, 40  # a 3 % error in the rate gives p < 1e-6
    cfg = config(n_bins=k, pulses_per_frame=pulses, timing_jitter_ps=jitter_ps, hot_pixel_fraction=0.2,
                 hot_pixel_rate_hz=5e7)
    det = Detector(cfg, (3, 4), seed=6)
    assert det.hot.any()
    s, b = inputs(det, (3, 4), 0.0, np.geomspace(0.01, 6.0, 12).reshape(3, 4))
    hist = det.sample_histogram(s, b, np.random.default_rng(60)).astype(np.int64)
    prob, none = det.first_detection_law(s, b)
    pvals = [gof_p(with_none(hist[i, j], pulses), np.append(prob[i, j], none[i, j]))
             for i in range(3) for j in range(4)]
    # 12 independent tests: the smallest p-value of 12 uniform ones is < 1e-3 with probability 1.2 %
    assert min(pvals) > 1e-3, pvals


def test_edge_law_is_the_jittered_first_photon_law_split_at_the_interior():
    """Detector._edge_law (the background-only sampler's closed form) against the jittered
    law computed by convolution (first_detection_law): interior mass, each edge bin and
    the lost mass, per detection, to rounding."""
    k = 40
    cfg = config(n_bins=k, timing_jitter_ps=600.0, dark_count_rate_hz=0.0)
    det = Detector(cfg, (1, 5), seed=0)
    half = det._jitter_half
    rates = np.array([1e-5, 0.003, 0.05, 0.4, 3.0])  # events per bin
    s = np.zeros((1, 5, k), np.float32)
    b = (rates / (cfg.pde * cfg.fill_factor * cfg.tdc_bin_ps * 1e-12)).reshape(1, 5)
    prob, none = det.first_detection_law(s, b)
    n = det._law(s, b).n_const
    m_int, cdf = det._edge_law(n)
    p_fire = -np.expm1(-n * k)
    prob = prob[0] / p_fire[:, None]
    np.testing.assert_allclose(m_int, prob[:, half:k - half].sum(1), rtol=1e-9, atol=1e-13)
    edges = np.concatenate([prob[:, :half], prob[:, k - half:], (1 - prob.sum(1))[:, None]], 1)
    np.testing.assert_allclose(np.diff(cdf, prepend=0, axis=1) * (1 - m_int)[:, None], edges, rtol=1e-7, atol=1e-12)
