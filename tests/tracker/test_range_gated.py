"""``range-gated``: drawn Gm-APD histograms whose answer is known (fixed seeds).

Frames are drawn from the detector law of docs/physics.md#first-photon-law: per pixel and bin the mean primary
events ``N_k = b / K + s * pulse_k`` (background ``b`` per gate spread uniformly, signal
``s`` per pulse times a bin-integrated Gaussian pulse of ``SIGMA_BINS`` at a known bin),
first-photon probabilities ``P_k = exp(-sum_{j<k} N_j) (1 - exp(-N_k))`` and the frame
histogram ``Multinomial(M; P_1..P_K, P_none)``; the intensity is its sum over bins.
"""
from functools import lru_cache

import numpy as np
import pytest
from scipy.special import ndtr

import tracker
from sim.frame import Frame
from sim.reconstruct import armed_pulses
from tracker import synthetic
from tracker.base import FrameView, as_frame, box_geometry
from tracker.range_gated import (GatedHistogram, RangeGatedTracker, effective_counts, gate_maps,
                                 poisson_sf, poisson_z)
from tracker.size import size_from_extent

IFOV = 1.8 / 64
BIN_M = 0.075  # 500 ps TDC bins
K = 200  # bins in the gate (15 m)
M = 1000  # pulses per frame
SIGMA_BINS = 4.0  # pulse + jitter sigma (the default 5 ns FWHM pulse: 4.3 bins)
K_TARGET = 100.0  # the target's bin
SHAPE = (32, 32)


def draw_frame(rng, signal, *, bg=1.0, k_target=K_TARGET, gate_start_m=700.0, index=0,
               n_bins=K, pulses=M, clutter=None):
    """One frame: ``signal`` (H, W) primary events per pulse, ``bg`` background events per
    gate; ``clutter`` optional (flux (H, W), bin) of a second surface."""
    H, W = signal.shape
    edges = np.arange(n_bins + 1) - (k_target + 0.5)
    pulse = np.diff(ndtr(edges / SIGMA_BINS))
    b = np.asarray(bg, dtype=np.float64)
    N = (b[..., None] if b.ndim == 2 else b) / n_bins + signal[..., None] * pulse
    if clutter is not None:
        flux, k_c = clutter
        N = N + flux[..., None] * np.diff(ndtr((np.arange(n_bins + 1) - (k_c + 0.5)) / SIGMA_BINS))
    before = np.cumsum(N, -1) - N
    P = np.exp(-before) * -np.expm1(-N)
    pv = np.concatenate([P, np.exp(-N.sum(-1, keepdims=True))], -1).reshape(-1, n_bins + 1)
    pv /= pv.sum(-1, keepdims=True)
    hist = rng.multinomial(pulses, pv)[:, :n_bins].reshape(H, W, n_bins).astype(np.uint16)
    return Frame(index=index, time_s=0.05 * index, intensity=hist.sum(-1).astype(np.float32),
                 range_m=np.full((H, W), np.nan, np.float32), signal_photons=signal.astype(np.float32),
                 background_pe=np.full((H, W), bg, np.float32), histogram=hist, truth=None,
                 ifov_deg=IFOV, pulses=pulses, gate_start_m=gate_start_m, bin_width_m=BIN_M)


@lru_cache(maxsize=None)
def moving(seed, n, flux0, flux1=None, *, size=(2.0, 2.0), start=(10.0, 12.0), vel=(0.5, 0.25),
           kind="rectangle", bg=1.0, gate_start_m=700.0, shape=SHAPE):
    """A target of ``size`` px moving ``vel`` px/frame, flux per covered pixel ``flux0``
    fading linearly to ``flux1``: list of (frame, true centre)."""
    rng = np.random.default_rng(seed)
    flux1 = flux0 if flux1 is None else flux1
    out = []
    for i in range(n):
        c = (start[0] + vel[0] * i, start[1] + vel[1] * i)
        flux = flux0 + (flux1 - flux0) * i / max(n - 1, 1)
        cov = synthetic.coverage(shape, c, size, 0.0, kind=kind)
        out.append((draw_frame(rng, flux * cov, bg=bg, index=i, gate_start_m=gate_start_m), np.array(c)))
    return tuple(out)


def track(name, seq, **params):
    """States and CLE per frame (NaN where lost), started without a box."""
    t = tracker.create(name, **params)
    states = [t.init(seq[0][0])] + [t.update(f) for f, _ in seq[1:]]
    cle = np.array([np.nan if s.lost else float(np.hypot(*(s.center_px - c)))
                    for s, (_, c) in zip(states, seq)])
    return states, cle


# ------------------------------------------------------------------------- building blocks

def test_gate_maps_background_is_unbiased_under_pile_up(np_rng):
    """Noise only, 1 event per gate and pulse (63 % of pulses fire): the armed-exposure
    background matches the counts both early in the gate and late, where pile-up has
    removed ~half of the pulses; a flat background (n * width / K) is off by +-30 %."""
    f = draw_frame(np_rng, np.zeros(SHAPE))
    for a in (10, 160):
        G, mu0, _ = gate_maps(f.histogram, M, a, a + 21, 20)
        assert G.sum() / mu0.sum() == pytest.approx(1.0, abs=0.03)
        flat = f.intensity * 21 / K
        assert abs(G.sum() / flat.sum() - 1.0) > 0.2
    # the exposure of the matrix product is sim.reconstruct's armed-pulse sum
    h = f.histogram[:4, :4]
    armed = armed_pulses(h, pulses=M)
    G, mu0, var0 = gate_maps(h, M, 50, 71, 0)
    cnt = h.astype(float)
    c_out = cnt.sum(-1) - cnt[..., 50:71].sum(-1)
    a_out = armed.sum(-1) - armed[..., 50:71].sum(-1)
    np.testing.assert_allclose(mu0, (c_out + 1) / (a_out + 1) * armed[..., 50:71].sum(-1), rtol=1e-9)
    np.testing.assert_array_equal(G, cnt[..., 50:71].sum(-1))
    np.testing.assert_allclose(var0, mu0 ** 2 / (c_out + 1), rtol=1e-9)


def test_effective_counts_discount_an_uncertain_background():
    """One frame, well-known background: f ~ 1; accumulated steady state: f = 1 + lambda;
    a background estimated from 2 counts: f ~ 0 (no significance from it)."""
    one = np.ones((3, 3))
    n1, m1, _, _ = effective_counts(50 * one, 50 * one, 50 * one, 50 * one * 50 / 1e6)
    assert m1[1, 1] == pytest.approx(50, rel=1e-3)
    lam = 0.8
    n1, m1, _, _ = effective_counts(50 * one / (1 - lam), 50 * one / (1 - lam), 50 * one / (1 - lam ** 2),
                                    0 * one)
    assert m1[1, 1] / (50 / (1 - lam)) == pytest.approx(1 + lam)
    n1, m1, n3, m3 = effective_counts(950 * one, 600 * one, 600 * one, 600 ** 2 / 3 * one)
    assert m1[1, 1] < 3 and poisson_sf(n1[1, 1], m1[1, 1]) > 0.1 and poisson_sf(n3[1, 1], m3[1, 1]) > 1e-3


def test_poisson_helpers():
    assert poisson_sf(0, 3.0) == 1.0 and poisson_sf(5, 0.0) == 0.0
    assert poisson_sf(3, 1.0) == pytest.approx(1 - np.exp(-1) * (1 + 1 + 0.5))
    z = poisson_z([0.0, 5.0, 50.0], [5.0, 5.0, 25.0])
    assert z[0] < 0 and z[1] == 0 and z[2] == pytest.approx(np.sqrt(2 * (50 * np.log(2) - 25)))
    assert poisson_z(1.0, 0.0) == -np.inf


def test_histogram_is_used_only_when_it_is_this_frames(np_rng):
    f = draw_frame(np_rng, np.zeros(SHAPE))

    def view(intensity=f.intensity, pulses=M, histogram=f.histogram):
        return FrameView(intensity, f.range_m, IFOV, pulses, histogram=histogram,
                         gate_start_m=f.gate_start_m, bin_width_m=f.bin_width_m)

    assert GatedHistogram.from_frame(as_frame(f), 100) is not None
    assert GatedHistogram.from_frame(view(), 100) is not None
    assert GatedHistogram.from_frame(view(), K + 1) is None  # too few bins
    assert GatedHistogram.from_frame(view(pulses=None), 100) is None  # M unknown
    assert GatedHistogram.from_frame(view(intensity=f.intensity + 1), 100) is None  # not its sum
    assert GatedHistogram.from_frame(view(histogram=None), 100) is None  # no histogram


# ------------------------------------------------------------------------- tracking claims

@pytest.mark.parametrize("seed", [1, 2, 3])
def test_weak_target_buried_in_the_intensity_image(seed):
    """2 x 2 px at 0.05 events/pulse per pixel under 1 background event per gate: ~+1
    sigma per pixel in the intensity image (+18 counts on ~630 +- 15), ~5 sigma over 3 x 3
    pixels in the gate. improved-meanshift never finds it; range-gated acquires it from
    nothing within 3 frames and keeps it."""
    seq = moving(seed, 30, 0.05)
    _, cle_ims = track("improved-meanshift", seq)
    assert np.isnan(cle_ims).mean() >= 0.9 or np.nanmean(cle_ims) > 3.0
    states, cle = track("range-gated", seq)
    lost = np.flatnonzero(np.isnan(cle))
    assert lost.size <= 3 and (lost.size == 0 or lost.max() < 3)  # only while acquiring
    assert np.nanmean(cle) < 1.0 and np.nanmax(cle) < 2.0
    # an unresolved target gets no size (its box is the pixel extent, not a measurement),
    # but its range comes from the histogram: 700 m gate start + 100.5 bins of 7.5 cm
    assert all(s.size_m is None for s in states if not s.lost)
    t = tracker.create("range-gated")
    t.init(seq[0][0])
    ranges = []
    for f, _ in seq[1:]:
        t.update(f)
        ranges.append(t.rf.range_m)
    # the filtered range: the pulse sigma is 4 bins;
    # their mean over the last 10 frames within 0.1 m (1.3 bins; 0.066 m on seed 2)
    assert np.mean(ranges[-10:]) == pytest.approx(700.0 + (K_TARGET + 0.5) * BIN_M, abs=0.1)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_first_box_restricts_the_first_search(seed):
    """A box around the weak target: acquired by frame 1 (fewer places to look, so a
    smaller look-elsewhere factor) and followed; a box on empty sky: nothing."""
    seq = moving(seed, 10, 0.05)
    f, c = seq[0]
    t = RangeGatedTracker()
    states = [t.init(f, box=(c[0] - 2, c[1] - 2, 4, 4))] + [t.update(fr) for fr, _ in seq[1:]]
    for s, (_, cc) in list(zip(states, seq))[1:]:
        assert not s.lost and np.hypot(*(s.center_px - cc)) < 1.0
    assert RangeGatedTracker().init(f, box=(25, 25, 4, 4)).lost


@pytest.mark.parametrize("seed", [1, 2])
def test_fading_target_needs_the_accumulation(seed):
    """The target fades from 0.08 to 0.015 events/pulse: single frames stop detecting it
    (decay=0: 17 and 21 of 39 frames without a detection, coasted on the filter, or lost
    after 5 misses), the motion-compensated accumulation detects it in all but 2."""
    seq = moving(seed, 40, 0.08, 0.015)
    states, cle = track("range-gated", seq)
    assert np.isnan(cle).sum() <= 1 and np.nanmean(cle) < 1.0
    assert sum(s.lost or s.score == 0 for s in states[1:]) <= 3
    states0, cle0 = track("range-gated", seq, decay=0.0)
    assert sum(s.lost or s.score == 0 for s in states0[1:]) >= 12
    _, cle0 = track("range-gated", seq, decay=0.0, max_misses_unresolved=5)
    assert np.isnan(cle0).sum() >= 5
    assert np.isnan(track("improved-meanshift", seq)[1]).all()


@lru_cache(maxsize=None)
def resolved_sequence():
    """12 x 8 px ellipse at 51 m, 0.5 events/pulse per covered pixel, 0.05 background per
    gate: the paper's easy case. Range image NaN everywhere (the tracker measures the range
    from the histogram)."""
    return moving(7, 16, 0.5, size=(12.0, 8.0), start=(10.0, 15.0), vel=(0.75, 0.1), kind="ellipse",
                  bg=0.05, gate_start_m=51.0 - (K_TARGET + 0.5) * BIN_M)


def test_easy_resolved_target_both_track_equally_well():
    seq = resolved_sequence()
    _, cle_ims = track("improved-meanshift", seq)
    states, cle = track("range-gated", seq)
    assert not np.isnan(cle_ims).any() and not np.isnan(cle).any()
    assert cle_ims.mean() < 1.0 and cle.mean() < 1.0
    assert abs(cle.mean() - cle_ims.mean()) < 0.3


def test_size_from_the_histogram_range_is_eq28():
    seq = resolved_sequence()
    t = RangeGatedTracker()
    states = [t.init(seq[0][0])] + [t.update(f) for f, _ in seq[1:]]
    L = 51.0
    assert t.rf.range_m == pytest.approx(L, abs=0.3)
    for s in states:
        assert not s.lost and s.size_m is not None
        _, w, h, _ = box_geometry(s.corners_px)
        np.testing.assert_allclose(s.size_m, size_from_extent(w, h, L, IFOV), rtol=0.01)
    W = size_from_extent(12.0, 8.0, L, IFOV)  # the drawn ellipse's extent at 51 m
    sizes = np.array([s.size_m for s in states[1:]])
    np.testing.assert_allclose(np.median(sizes, axis=0), W, rtol=0.15)


# ------------------------------------------------------------------------- robustness

def test_noise_only_histograms_never_give_a_target():
    """Background only, 0.01 .. 3 events per gate, hot pixels, dead pixels, a saturated
    pixel: 40 frames, no false alarm, no exception."""
    rng = np.random.default_rng(5)
    t = RangeGatedTracker()
    frames = []
    for bg in (0.01, 0.3, 1.0, 3.0):
        bgmap = np.full(SHAPE, bg)
        bgmap[3, 5] = bgmap[20, 9] = 30.0  # hot pixels
        for i in range(10):
            f = draw_frame(rng, np.zeros(SHAPE), bg=bgmap, index=i)
            f.histogram[7, 7] = 0  # dead pixel
            f.histogram[9, 2] = 0
            f.histogram[9, 2, 0] = M  # fires on every pulse in the first bin
            f.intensity = f.histogram.sum(-1).astype(np.float32)
            frames.append(f)
    assert t.init(frames[0]).lost
    for f in frames[1:]:
        s = t.update(f)
        assert s.lost and s.center_px is None and s.corners_px is None and s.size_m is None


def _odd_histogram_frames():
    rng = np.random.default_rng(3)
    z = np.zeros(SHAPE)
    out = [draw_frame(rng, z, bg=0.0)]  # no detection at all
    f = draw_frame(rng, z)
    f.histogram[:] = 0
    f.histogram[..., 0] = M  # every pixel fires on every pulse in the first bin
    f.intensity = f.histogram.sum(-1).astype(np.float32)
    out.append(f)
    f = draw_frame(rng, z, n_bins=122)  # the fewest bins a gate accepts
    out.append(f)
    f = draw_frame(rng, np.zeros((1, 1)))
    out.append(f)
    f = draw_frame(rng, z)
    f.histogram = f.histogram.astype(np.float32)
    f.histogram[0, 0, 0] = np.nan  # unusable: falls back to the intensity
    out.append(f)
    f = draw_frame(rng, z)
    f.gate_start_m = float("nan")
    out.append(f)
    f = draw_frame(rng, z)
    f.pulses = 0
    out.append(f)
    f = draw_frame(rng, 0.5 * synthetic.coverage(SHAPE, (0.0, 0.0), (3.0, 3.0)))  # in a corner
    out.append(f)
    f = draw_frame(rng, 0.5 * synthetic.coverage(SHAPE, (16.0, 16.0), (30.0, 30.0)))  # fills the frame
    out.append(f)
    return out


@pytest.mark.filterwarnings("error")
def test_odd_histograms_never_raise_or_warn():
    frames = _odd_histogram_frames()
    for i, first in enumerate(frames):
        t = RangeGatedTracker()
        t.init(first)
        for f in frames[i + 1:] + frames[:i + 1]:
            s = t.update(f)
            assert s.lost == (s.center_px is None)


def test_without_a_usable_histogram_it_is_improved_meanshift():
    seq = resolved_sequence()
    frames = [FrameView(f.intensity, np.full(SHAPE, 51.0, np.float32), IFOV, M) for f, _ in seq]
    a, b = tracker.create("improved-meanshift"), tracker.create("range-gated")
    for i, f in enumerate(frames):
        sa, sb = (a.init(f), b.init(f)) if i == 0 else (a.update(f), b.update(f))
        assert sa.lost == sb.lost
        np.testing.assert_array_equal(sa.center_px, sb.center_px)
        np.testing.assert_array_equal(sa.size_m, sb.size_m)


def test_mixed_histogram_and_intensity_only_frames_keep_one_track():
    seq = resolved_sequence()
    t = RangeGatedTracker()
    for i, (f, c) in enumerate(seq):
        frame = FrameView(f.intensity, None, IFOV, M) if i % 3 == 1 else f
        s = t.init(frame) if i == 0 else t.update(frame)
        assert not s.lost and np.hypot(*(s.center_px - c)) < 1.0


def test_target_leaves_the_field_of_view_and_returns():
    """1.5 px/frame to the right out of the 32 px frame and back: lost while away (after
    at most max_misses coasted frames), re-acquired and followed when back."""
    rng = np.random.default_rng(11)
    xs = list(np.arange(16.0, 44.0, 1.5)) + list(np.arange(44.0, 14.0, -1.5))
    t = RangeGatedTracker()
    states = []
    for i, x in enumerate(xs):
        cov = synthetic.coverage(SHAPE, (x, 15.0), (3.0, 3.0), kind="rectangle")
        f = draw_frame(rng, 0.08 * cov, index=i)
        states.append((t.init(f) if i == 0 else t.update(f), x, bool(cov.any())))
    absent = [i for i, (_, _, vis) in enumerate(states) if not vis]
    assert len(absent) > 8
    assert all(states[i][0].lost for i in absent[t.max_misses + 1:])
    back = [i for i, (_, x, _) in enumerate(states) if i > absent[-1] and x <= 29.0]
    assert len(back) > 5
    for i in back[1:]:
        s, x, _ = states[i]
        assert not s.lost and np.hypot(*(s.center_px - (x, 15.0))) < 1.0


def test_parameters_are_checked():
    with pytest.raises(ValueError, match="decay"):
        tracker.create("range-gated", decay=1.0)
    with pytest.raises(ValueError, match="gate_halfwidth_m"):
        tracker.create("range-gated", gate_halfwidth_m=0)
    with pytest.raises(ValueError, match="range-gated.*bogus"):
        tracker.create("range-gated", bogus=1)
    assert not RangeGatedTracker.needs_box


def test_a_target_leaving_the_field_is_let_go():
    """An 8 x 6 px target drives out of the right edge at 1 px/frame. While part of it is
    inside, range-gated measures it as improved-meanshift does (the centroid of what is
    left: 0.3 .. 4 px behind the truth) and lets it go at most one frame later (here:
    1 frame); once it is wholly outside it reports nothing (no coasting on empty sky)."""
    seq = moving(5, 24, 0.5, size=(8.0, 6.0), start=(20.0, 16.0), vel=(1.0, 0.0), bg=0.05)
    states, cle = track("range-gated", seq)
    ims, cle_ims = track("improved-meanshift", seq)
    outside = np.array([c[0] - 4.0 > SHAPE[1] - 0.5 for _, c in seq])
    assert outside.sum() >= 3 and all(s.lost for s, o in zip(states, outside) if o)
    both = ~np.isnan(cle) & ~np.isnan(cle_ims)
    assert np.abs(cle[both] - cle_ims[both]).max() < 0.1
    assert np.sum(~np.isnan(cle) & np.isnan(cle_ims)) <= 1
    assert not np.isnan(cle[:12]).any()  # whole in view: never lost



def test_designated_drone_in_front_of_a_building(tmp_path):
    """scenes/hard/elf4_building, 6 frames: the drone at 100 m, the facade 6 m behind it
    filling the frame and inside the gate. Given the first true box (as the harness does
    where other objects are in view), range-gated locks on the drone at its own range,
    not on the facade's stronger, extended return (it did before the clutter rules: frame
    0 at 8.5 px on the facade at 106 m, then lost), and keeps it within 1.5 px."""
    pytest.importorskip("mitsuba")
    import sim
    from benchmarks.harness import TrackerSpec, load_sequence, track_sequence
    from sim import catalog

    sim.simulate(catalog.load("hard/elf4_building"), out=tmp_path / "b", frames=6, seed=0, progress=False)
    d = load_sequence(tmp_path / "b")
    assert d.designated
    rec = track_sequence(TrackerSpec("range-gated", lambda: tracker.create("range-gated")), d)
    assert rec["init"] == "designated" and rec["status"] == "ok"
    for i, c in enumerate(rec["frames"]["center_px"]):
        assert c is not None and np.hypot(*(np.asarray(c) - d.center_px[i])) < 1.5, i
