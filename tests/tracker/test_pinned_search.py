"""More of the trackers' outputs pinned bit for bit: the paths of ``range-gated`` that
tests/tracker/test_pinned_outputs.py does not reach.

* ``faint``: a sub-pixel target too faint for one frame (1000 pulses, 400 bins, uint16
  histograms), so ``range-gated`` searches the whole frame and the whole gate on every
  frame until its accumulated search cubes find it; the gate moves by one search block
  every 8 frames (the cubes' realignment), a hot pixel fires on ~40 % of the pulses and a
  pixel is dead.
* ``leaving``: a resolved target in uint8 histograms (200 pulses, 400 bins) found without
  a first box, tracked, then leaving the field across the border (the coast on the
  border and the searches after it).

The digest is that of tests/tracker/test_pinned_outputs.py (every frame's centre,
corners, size, lost flag, score and predicted range); the pinned values are those of the
trackers before the speed-ups of session 5 (commit 20e5642), on this machine's numpy.
"""
import functools

import numpy as np
import pytest
from scipy.special import ndtr

from sim.frame import Frame
from tests.tracker.test_pinned_outputs import run_digest
from tracker import synthetic

SHAPE = (64, 64)
K = 400
BIN_M = 0.075
IFOV = 1.8 / 64

PINNED = {
    ("faint", "range-gated"): "10998013bda0a8367c86456469377796445277757fd65c6f753bb2cd5ad2639f",
    ("faint", "improved-meanshift"): "8c1c09ab86902eb1c086e9040316a531645bcd631596511b9d4f694a58d9de28",
    ("leaving", "range-gated"): "6e62d5f4d31c83c7c8855dbc6ab3a6a287fbd788e1fd497698bf3f3468cf9884",
    ("leaving", "improved-meanshift"): "1a7cff980b9cf3da791748b3fd93536167acc700ba701a98c82bba9d96854f4d",
}


def _histogram(rng, base, extra, M, dtype):
    """First-detection histograms (H, W, K) of M pulses with per-pulse means ``base`` (K,)
    plus ``extra`` (H, W, K): the detections of a pixel ~ Binomial(M, P(any)), each in bin k
    with probability P(first in k) / P(any) (a multinomial draw of the same law, by
    inverse CDF; the probabilities taken once for the pixels without ``extra``)."""
    ex = extra.reshape(-1, K)
    own = np.flatnonzero(ex.any(-1))
    row = np.zeros(ex.shape[0], np.intp)  # row 0: the base profile
    row[own] = np.arange(1, own.size + 1)
    prof = np.vstack((base[None], base + ex[own]))
    before = np.cumsum(prof, -1) - prof
    P = np.exp(-before) * -np.expm1(-prof)
    p_any = P.sum(-1)
    cdf = np.cumsum(P / np.where(p_any > 0, p_any, 1.0)[:, None], -1)
    cdf[:, -1] = 1.0
    n_det = rng.binomial(M, np.minimum(p_any[row], 1.0))
    pix = np.repeat(np.arange(row.size), n_det)
    r = row[pix]
    flat = (cdf + np.arange(prof.shape[0])[:, None]).ravel()  # increasing: row j's CDF on [j, j + 1]
    k = np.searchsorted(flat, r + rng.random(pix.size), side="right") - r * K
    h = np.bincount(pix * K + np.minimum(k, K - 1), minlength=row.size * K)
    return h.reshape(*SHAPE, K).astype(dtype)


def _frame(i, hist, M, gate_start_m, rng_img, signal):
    return Frame(index=i, time_s=0.05 * i, intensity=hist.sum(-1).astype(np.float32), range_m=rng_img,
                 signal_photons=signal.astype(np.float32), background_pe=np.full(SHAPE, 0.05, np.float32),
                 histogram=hist, truth=None, ifov_deg=IFOV, pulses=M, gate_start_m=gate_start_m,
                 bin_width_m=BIN_M)


@functools.lru_cache(maxsize=None)
def _frames(kind: str):
    rng = np.random.default_rng({"faint": 1, "leaving": 2}[kind])
    out = []
    if kind == "faint":
        M, n, target_m = 1000, 40, 1015.0
        for i in range(n):
            gate = 1000.0 + 0.75 * (i // 8)  # the gate moves by 10 bins every 8 frames
            kc = (target_m - gate) / BIN_M - 0.5
            pulse = np.diff(ndtr((np.arange(K + 1) - 0.5 - kc) / 4.0))
            cov = synthetic.coverage(SHAPE, (30.0 + 0.1 * i, 25.0 - 0.05 * i), (1.5, 1.2), 0.0)
            extra = (0.006 * cov)[..., None] * pulse
            extra[10, 50] += 0.5 / K  # hot: fires on ~40 % of the pulses
            extra[40, 12] = -0.05 / K  # dead
            hist = _histogram(rng, np.full(K, 0.05 / K), extra, M, np.uint16)
            out.append(_frame(i, hist, M, gate, np.full(SHAPE, np.nan, np.float32), 0.006 * cov))
    else:
        M, n = 200, 36
        pulse = np.diff(ndtr((np.arange(K + 1) - 200.5) / 4.0))
        for i in range(n):
            c = (36.0 + 1.0 * i, 30.0 + 0.2 * i)  # leaves across the right border near the end
            cov = synthetic.coverage(SHAPE, c, (12.0, 8.0), 20.0, kind="ellipse")
            hist = _histogram(rng, np.full(K, 0.03 / K), (0.25 * cov)[..., None] * pulse, M, np.uint8)
            rimg = np.where(cov > 0.3, 100.0 + 200.0 * BIN_M, np.nan).astype(np.float32)
            out.append(_frame(i, hist, M, 100.0, rimg, 0.25 * cov))
    return out


def digest(kind: str, name: str) -> str:
    return run_digest(name, _frames(kind))


@pytest.mark.parametrize("kind,name", sorted(PINNED))
def test_outputs_are_bit_identical_to_the_pinned_ones(kind, name):
    assert digest(kind, name) == PINNED[kind, name]


if __name__ == "__main__":  # print the digests (to pin them)
    for kind, name in sorted(PINNED):
        print(f'    ("{kind}", "{name}"): "{digest(kind, name)}",')
