"""The range-gated tracker's fast paths give the same bits as the formulas they replace.

Each reference below is the code before the speed-ups of session 5 (commit 20e5642),
kept here as the specification; the fast function must equal it bit for bit on random
inputs of the shapes and dtypes the tracker sees, and on edge cases.
"""
import math

import numpy as np
import pytest
from scipy.special import gammainc

from tracker.range_gated.gating import GatedHistogram, _cum, _exposure_weights, bin_totals, gate_maps, range_search
from tracker.range_gated.poisson import best_cell, poisson_sf, poisson_z
from tracker.range_gated.search import search_cubes


def _gate_maps_reference(h, pulses, a, b, guard, profile=None):
    K = h.shape[-1]
    rc = _cum(profile, K)
    a, b = max(int(a), 0), min(int(b), K)
    ga, gb = max(a - guard, 0), min(b + guard, K)
    if K - (gb - ga) < max(K // 4, 1):
        ga = gb = 0
    ind_gate = np.zeros(K)
    ind_gate[a:b] = 1.0
    ind_guard = np.zeros(K)
    ind_guard[ga:gb] = 1.0
    W = np.column_stack((ind_gate, ind_guard, np.ones(K), _exposure_weights(rc, a, b),
                         _exposure_weights(rc, ga, gb), _exposure_weights(rc, 0, K)))
    r = np.einsum("pk,kc->pc", np.asarray(h, dtype=np.float64).reshape(-1, K), W)
    c_gate, c_guard, c_tot = r[:, 0], r[:, 1], r[:, 2]
    m = float(pulses)
    a_gate = np.maximum((rc[b] - rc[a]) * m - r[:, 3], 0.0)
    a_guard = np.maximum((rc[gb] - rc[ga]) * m - r[:, 4], 0.0)
    a_tot = np.maximum(rc[K] * m - r[:, 5], 0.0)
    c_out = np.maximum(c_tot - c_guard, 0.0)
    a_out = np.maximum(a_tot - a_guard, 0.0)
    mu0 = (c_out + 1.0) / (a_out + 1.0) * a_gate
    var0 = mu0 * mu0 / (c_out + 1.0)
    shp = h.shape[:-1]
    return c_gate.reshape(shp), mu0.reshape(shp), var0.reshape(shp)


def _best_cell_reference(n, mu, mask=None, *, z_floor=2.5):
    n, mu = np.asarray(n).ravel(), np.asarray(mu).ravel()
    if n.dtype.kind == "f" and mu.dtype.kind == "f":
        pre = (mu > 0) & (n > mu)
    else:
        pre = (np.asarray(mu, np.float64) > 0) & (np.asarray(n, np.float64) > np.asarray(mu, np.float64))
    if mask is not None:
        pre &= np.asarray(mask, bool).ravel()
    idx = np.flatnonzero(pre)
    nc, mc = n[idx].astype(np.float64), mu[idx].astype(np.float64)
    d = nc - mc
    keep = d * d >= (z_floor * z_floor) * mc
    idx, nc, mc = idx[keep], nc[keep], mc[keep]
    if idx.size == 0:
        return None
    p = gammainc(nc, mc)
    i = int(np.argmin(p))
    return int(idx[i]), float(p[i])


def _search_cubes_reference(gh, g, guard):
    H, W, K = gh.h.shape
    s = g
    nb = -(-K // s)
    if K % s:
        hp = np.zeros((H, W, nb * s), np.float32)
        hp[..., :K] = gh.h
    else:
        hp = gh.h
    # per block b: counts, and the profile-weighted exposure
    # sum_{k in b} r_k (M - before_k) = rho_b (M - before_b) - sum_{j in b} h_j omega_j,
    # rho_b = sum_{k in b} r_k, omega_j = sum_{k in b, k > j} r_k (0 on padded bins)
    rp = np.zeros(nb * s)
    rp[:K] = gh.profile
    rcp = np.concatenate(([0.0], np.cumsum(rp)))
    ends = np.repeat(np.arange(1, nb + 1) * s, s)
    omega = (rcp[ends] - rcp[1:]).reshape(nb, s)
    rho = rcp[np.arange(1, nb + 1) * s] - rcp[np.arange(nb) * s]
    h4 = hp.reshape(H * W, nb, s).astype(np.float32, copy=False)
    # counts per block: sums of whole counts below 2^24, exact in float32 in any order
    # (einsum's, a fraction of the cost of a reduction over a 10-long last axis)
    hb = np.einsum("pbs->pb", h4).reshape(H, W, nb)
    inner = np.einsum("pbs,bs->pb", h4, omega.astype(np.float32)).reshape(H, W, nb)
    before = np.cumsum(hb, axis=-1) - hb
    M = np.float32(gh.pulses)
    ab = np.maximum(rho.astype(np.float32) * (M - before) - inner, np.float32(0.0))
    # cumulative sums, held constant beyond the gate's ends, so that every window and
    # guard band is a difference of two slices
    wb = 2
    J = nb - wb + 1
    gbk = int(math.ceil(guard / s))
    zero = np.zeros((H, W, 1), np.float32)

    def cum(x):
        c = np.concatenate((zero, np.cumsum(x, -1)), -1)
        return np.concatenate((np.repeat(c[..., :1], gbk, -1), c, np.repeat(c[..., -1:], gbk, -1)), -1)

    cc, ca = cum(hb), cum(ab)
    o = gbk  # offset of block boundary 0
    c_win = cc[..., o + wb:o + wb + J] - cc[..., o:o + J]
    a_win = np.maximum(ca[..., o + wb:o + wb + J] - ca[..., o:o + J], c_win)
    gw = 2 * gbk + wb
    c_out = np.maximum(cc[..., -1:] - (cc[..., gw:gw + J] - cc[..., :J]), np.float32(0.0))
    a_out = np.maximum(ca[..., -1:] - (ca[..., gw:gw + J] - ca[..., :J]), np.float32(0.0))
    mu = (c_out + np.float32(1.0)) / (a_out + np.float32(1.0)) * a_win
    var = mu * mu / (c_out + np.float32(1.0))
    j = np.arange(J)
    centres = j * s + wb * s / 2.0 - 0.5  # fractional bin at the window's centre
    return c_win, mu, var, centres, s


def _range_search_reference(gh, aperture, k_lo, k_hi, g, guard, alpha):
    K, M = gh.n_bins, gh.pulses
    k_lo, k_hi = max(int(k_lo), 0), min(int(k_hi), K - 1)
    if k_lo > k_hi:
        return None
    rs, cs = aperture
    hs = np.asarray(gh.h[rs, cs]).reshape(-1, K)
    lo, hi = max(k_lo - g - guard, 0), min(k_hi + g + guard + 1, K)
    outside = K - (hi - lo) >= max(K // 4, 1)
    if hs.dtype.kind in "ui":
        # counts: their sums are exact integers in any order, taken from one integer
        # cumulative sum (the same numbers as the float64 sums of the other branch)
        ci = np.cumsum(hs, axis=1, dtype=np.int64)
        before = (ci - hs).astype(np.float64)
        tot = ci[:, -1]
        n_out = ((ci[:, lo - 1] if lo > 0 else 0) + (tot - ci[:, hi - 1]) if outside else tot).astype(np.float64)
        c_k = hs.sum(0, dtype=np.int64).astype(np.float64)
    else:
        sub = np.asarray(hs, dtype=np.float64)
        before = np.cumsum(sub, axis=1) - sub
        n_out = sub[:, :lo].sum(1) + sub[:, hi:].sum(1) if outside else sub.sum(1)
        c_k = sub.sum(0)
    armed = np.maximum(M - before, 0.0) * gh.profile  # profile-weighted exposure
    a_out = armed[:, :lo].sum(1) + armed[:, hi:].sum(1) if outside else armed.sum(1)
    haz = (n_out + 1.0) / (a_out + 1.0)
    cc = np.concatenate(([0.0], np.cumsum(c_k)))
    ks = np.arange(k_lo, k_hi + 1)
    a = np.maximum(ks - g, 0)
    b = np.minimum(ks + g + 1, K)
    # ca[:, j - 1]: the exposure of bins [0, j), up to the last window's end (a cumulative
    # sum runs in order: its first columns do not depend on the later ones)
    ca = np.cumsum(armed[:, :int(b[-1])], axis=1)
    ca_a = np.where(a > 0, ca[:, a - 1], 0.0)
    mu_px = haz[:, None] * (ca[:, b - 1] - ca_a)  # (pixels, windows)
    cw, mw = cc[b] - cc[a], mu_px.sum(0)
    vw = (mu_px * mu_px / (n_out + 1.0)[:, None]).sum(0)
    fw = np.divide(mw, mw + vw, out=np.zeros_like(mw), where=mw + vw > 0)
    z = poisson_z(fw * cw, fw * mw)
    i = int(np.argmax(z))
    kb = int(ks[i])
    p = float(poisson_sf(fw[i] * cw[i], fw[i] * mw[i]))
    significant = bool(cw[i] > mw[i] and p * len(ks) < alpha)
    # the background per bin of the best window, summed over the pixels (einsum sums
    # each bin's column over the pixels in order: the same numbers as over every bin)
    mu_k = np.einsum("p,pk->k", haz, armed[:, a[i]:b[i]])
    e = c_k[a[i]:b[i]] - mu_k
    se = float(e.sum())
    kf = float(kb)
    if se > 0:
        kf = float(np.clip((e @ np.arange(a[i], b[i])) / se, a[i], b[i] - 1))
    return kb, kf, significant, se


def _bits(*arrays):
    return [np.asarray(a, np.float64).tobytes() for a in arrays]


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32, np.float64])
def test_gate_maps_equals_the_einsum_it_replaces(dtype):
    rng = np.random.default_rng(7)
    for trial in range(12):
        K = int(rng.choice([40, 300, 400]))
        shape = tuple(int(x) for x in rng.integers(1, 30, 2))
        lam = rng.uniform(0.01, 3.0)
        h = rng.poisson(lam, shape + (K,))
        h[..., K // 2:K // 2 + 5] += rng.poisson(5.0, shape + (5,))
        h = h.astype(dtype)
        profile = None if trial % 3 == 0 else rng.uniform(0.8, 1.2, K)
        M = int(h.sum(-1).max()) + int(rng.integers(0, 50))
        a = int(rng.integers(-5, K))
        b = a + int(rng.integers(1, 40))
        guard = int(rng.integers(0, 30))
        view = h[::2] if trial % 4 == 1 else h  # a non-contiguous window, as the tracker's obs slice
        got = gate_maps(view, M, a, b, guard, profile)
        want = _gate_maps_reference(view, M, a, b, guard, profile)
        assert _bits(*got) == _bits(*want), (trial, K, shape, a, b, guard)
        assert all(g.shape == view.shape[:-1] for g in got)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.uint32, np.int16, np.int64])
def test_bin_totals_equals_numpy_sums(dtype):
    rng = np.random.default_rng(3)
    hi = min(np.iinfo(dtype).max, 10_000)
    for shape in [(4096, 400), (1, 7), (9, 1), (300, 33)]:
        h = rng.integers(0, hi, shape, endpoint=True).astype(dtype)
        got, want = bin_totals(h), h.sum(0)
        assert got.dtype == want.dtype and np.array_equal(got, want)
    h = np.full((64, 8), np.iinfo(np.uint8).max, np.uint8)  # the largest counts
    assert np.array_equal(bin_totals(h), h.sum(0))
    strided = rng.integers(0, 200, (50, 40)).astype(np.uint8)[:, ::3]
    assert np.array_equal(bin_totals(strided), strided.sum(0))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_best_cell_equals_the_float64_prefilter(dtype):
    rng = np.random.default_rng(11)
    for trial in range(40):
        shape = (64, 64, 39) if trial % 4 == 0 else (int(rng.integers(1, 40)), int(rng.integers(1, 40)))
        mu = rng.gamma(2.0, rng.uniform(0.01, 20.0), shape)
        n = rng.poisson(mu) * rng.uniform(0.5, 1.5)
        if trial % 5 == 1:  # near the z_floor boundary: (n - mu)^2 = 6.25 mu within a few ulps
            n = mu + 2.5 * np.sqrt(mu) * (1.0 + rng.uniform(-1e-7, 1e-7, shape))
        if trial % 5 == 2:  # tiny, zero, negative, non-finite backgrounds
            mu.ravel()[:50] = rng.choice([0.0, -1.0, 1e-44, 1e-30, 1e-21, np.inf, np.nan], 50)
            n.ravel()[:50] = rng.choice([0.0, 1e-40, 1e-10, 1.0, 5.0, np.inf, np.nan], 50)
        n, mu = n.astype(dtype), mu.astype(dtype)
        mask = rng.random(shape) < 0.7 if trial % 3 == 0 else None
        assert best_cell(n, mu, mask) == _best_cell_reference(n, mu, mask), trial
    assert best_cell(np.zeros(5, np.float32), np.ones(5, np.float32)) is None


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
def test_search_cubes_equal_the_code_they_replace(dtype):
    rng = np.random.default_rng(5)
    for K, g, guard in [(400, 10, 21), (300, 7, 15), (64, 3, 4)]:  # 300 % 7: padded blocks
        h = rng.poisson(0.3, (12, 9, K))
        h[3:5, 2:4, K // 3:K // 3 + 6] += 4
        h = h.astype(dtype)
        M = int(h.sum(-1).max()) + 10
        gh = GatedHistogram(h, M, 100.0, 0.075, smooth=2, totals=h.sum(-1).astype(np.float32))
        got, want = search_cubes(gh, g, guard), _search_cubes_reference(gh, g, guard)
        assert got[4] == want[4]
        assert [a.dtype for a in got[:4]] == [a.dtype for a in want[:4]]
        assert [a.tobytes() for a in got[:4]] == [a.tobytes() for a in want[:4]]


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int32])
def test_range_search_equals_the_code_it_replaces(dtype):
    rng = np.random.default_rng(9)
    K = 400
    h = rng.poisson(0.2, (20, 24, K))
    h[8:12, 9:14, 200:206] += rng.poisson(3.0, (4, 5, 6))
    h[0, 0] = 0
    h[1, 1, :5] = 60  # a pixel with nearly every pulse fired early
    h = h.astype(dtype)
    M = 300
    gh = GatedHistogram(h, M, 100.0, 0.075, smooth=2, totals=h.sum(-1).astype(np.float32))
    for ap in [(slice(8, 12), slice(9, 14)), (slice(0, 3), slice(0, 3)), (slice(5, 20), slice(2, 24))]:
        for k_lo, k_hi in [(180, 225), (0, K - 1), (390, 420), (-30, 5)]:
            got = range_search(gh, ap, k_lo, k_hi, 10, 21, 1e-3)
            want = _range_search_reference(gh, ap, k_lo, k_hi, 10, 21, 1e-3)
            assert repr(got) == repr(want), (ap, k_lo, k_hi)


def test_percentile95_is_numpys():
    from tracker.range_gated.gating import percentile95

    rng = np.random.default_rng(2)
    for t in range(600):
        m = int(rng.integers(2, 4097))
        x = [rng.poisson(rng.uniform(0.5, 50), m) + 1.0,  # counts: ties at the 95th percentile
             rng.random(m) * 100,  # no ties: numpy's interpolation
             np.round(rng.random(m) * 5, 1) + 1][t % 3]
        if t % 50 == 7:
            x[0] = np.nan
        got, want = percentile95(x), np.percentile(x, 95)
        assert type(got) is type(want) and np.asarray(got).tobytes() == np.asarray(want).tobytes(), t


def test_effective_counts_are_computed_once_and_follow_the_maps():
    from tracker.range_gated.accumulation import AccumulatedMaps, effective_counts

    rng = np.random.default_rng(4)
    shape, obs = (16, 16), (slice(2, 12), slice(3, 14))
    G, mu0, var0 = (rng.uniform(0.1, 5.0, (10, 11)) for _ in range(3))
    m = AccumulatedMaps.single(shape, G, mu0, var0, obs)

    def fresh(maps):
        return [a.tobytes() for a in effective_counts(maps.C, maps.B, maps.D, maps.V)]

    first = m.effective()
    assert m.effective() is first  # the same maps: not recomputed
    assert [a.tobytes() for a in first] == fresh(m)
    m.accumulate(0.9, (0.4, -0.3), G, mu0, var0, obs)
    assert [a.tobytes() for a in m.effective()] == fresh(m) != [a.tobytes() for a in first]
    m.C = m.C * 2.0  # new arrays assigned
    assert [a.tobytes() for a in m.effective()] == fresh(m)
