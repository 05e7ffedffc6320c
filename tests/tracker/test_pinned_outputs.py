"""The trackers' outputs, bit for bit, on drawn Gm-APD frames with TDC histograms: a
speed-up must not change a single bit of what a tracker reports.

The frames (64 x 64 pixels, 300 bins, 200 pulses, multinomial first-detection
histograms from a fixed seed) hold a resolved 10 x 7 px target that moves, fades to
nearly nothing (the intensity trackers lose it; range-gated holds it on its
accumulation), then comes back; range-gated starts with its search within the first box. The
digest is SHA-256 over every frame's centre, corners, size (float64 bytes), lost flag,
score and predicted range; the pinned values are those of the trackers before the
speed-ups of issue 16 (commit c665251), on this machine's numpy.
"""
import functools
import hashlib

import numpy as np
import pytest
from scipy.special import ndtr

import tracker
from sim.frame import Frame
from tracker import synthetic

SHAPE = (64, 64)
K = 300
M = 200
BIN_M = 0.075
IFOV = 1.8 / 64

PINNED = {
    "range-gated": "4f514e659ac9458f19130d8f98982cf9c7808eccf3fbcfe900e9946d066deec5",
    "improved-meanshift": "227e29e254511b2afb84a076a6c2cee38bef99e38a8da235c6fbd436f0abfe37",
    "meanshift": "584d5986940f18a44acd1050932b457ffa5693484fe2dfa9fbb4241a46867750",
    "kalman": "3494542dde3d973be41ad41217f5435c12fb55ca6fa23b4423f30be03434fdac",
    "camshift-kalman": "fa9664f5a51c79470ae3952f5ec81b9f989186ebf7ce2f39739b9bc7d5833fd8",
}


@functools.lru_cache(maxsize=1)
def _frames(seed=0, n=36):
    rng = np.random.default_rng(seed)
    edges = np.arange(K + 1) - 150.5
    pulse = np.diff(ndtr(edges / 4.0))
    out = []
    for i in range(n):
        c = (20.0 + 0.6 * i, 30.0 + 0.3 * i)
        flux = 0.3 if i < 12 or i >= 26 else 0.3 * (0.02 + 0.01 * (i - 12))  # fades, returns
        cov = synthetic.coverage(SHAPE, c, (10.0, 7.0), 15.0, kind="ellipse")
        N = 0.02 / K + (flux * cov)[..., None] * pulse
        before = np.cumsum(N, -1) - N
        P = np.exp(-before) * -np.expm1(-N)
        pv = np.concatenate([P, np.exp(-N.sum(-1, keepdims=True))], -1).reshape(-1, K + 1)
        pv /= pv.sum(-1, keepdims=True)
        hist = rng.multinomial(M, pv)[:, :K].reshape(*SHAPE, K).astype(np.uint16)
        rng_img = np.where(cov > 0.3, 700.0 + 150.0 * BIN_M, np.nan).astype(np.float32)
        out.append(Frame(index=i, time_s=0.05 * i, intensity=hist.sum(-1).astype(np.float32),
                         range_m=rng_img, signal_photons=(flux * cov).astype(np.float32),
                         background_pe=np.full(SHAPE, 0.02, np.float32), histogram=hist, truth=None,
                         ifov_deg=IFOV, pulses=M, gate_start_m=700.0, bin_width_m=BIN_M))
    return out, synthetic.outline((20.0, 30.0), (10.0, 7.0), 15.0, kind="rectangle")


def digest(name: str) -> str:
    frames, box = _frames()
    return run_digest(name, frames, box)


def run_digest(name: str, frames, box=None) -> str:
    """SHA-256 of tracker ``name``'s states (centre, corners, size, lost, score) and
    predicted range over ``frames`` (the first box given to trackers that need one)."""
    t = tracker.create(name)
    states = [t.init(frames[0], box=box) if t.needs_box else t.init(frames[0])]
    ranges = [getattr(t, "predicted_range_m", lambda: None)()]
    for f in frames[1:]:
        states.append(t.update(f))
        ranges.append(getattr(t, "predicted_range_m", lambda: None)())
    h = hashlib.sha256()
    for s, r in zip(states, ranges):
        for v in (s.center_px, s.corners_px, s.size_m):
            h.update(b"-" if v is None else np.asarray(v, np.float64).tobytes())
        h.update(repr((bool(s.lost), float(s.score), r)).encode())
    return h.hexdigest()


@pytest.mark.parametrize("name", sorted(PINNED))
def test_outputs_are_bit_identical_to_the_pinned_ones(name):
    assert digest(name) == PINNED[name]


if __name__ == "__main__":  # print the digests (to pin them)
    for n in sorted(PINNED):
        print(f'    "{n}": "{digest(n)}",')
