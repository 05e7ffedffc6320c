"""The significance screen of sim/reconstruct.py: a necessary condition, so the range image
of the screened path is exactly the one of :func:`detect_returns` on every pixel."""
import numpy as np
import pytest

from sim import reconstruct as rc
from sim.constants import C_M_PER_S
from sim.detector import Detector
from sim.scenario import DetectorConfig

PULSE_SIGMA_S = 5e-9 / 2.354820045


def frame(np_rng, *, bg, n_bins=400, pulses=200, hot=0.0):
    """A 24 x 24 frame: returns of 0.02-3 pe per pulse at random ranges, some at the gate
    edges (partly outside it), over uniform background ``bg`` events per gate."""
    cfg = DetectorConfig(gate_start_m=40.0, gate_width_m=n_bins * C_M_PER_S * 500e-12 / 2, pulses_per_frame=pulses,
                         hot_pixel_fraction=hot, crosstalk_probability=0.02)
    det = Detector(cfg, 24, seed=int(np_rng.integers(1 << 30)))
    eff = cfg.pde * cfg.fill_factor
    dt = cfg.tdc_bin_s
    pe = np.where(np_rng.random((24, 24)) < 0.5, 10 ** np_rng.uniform(-1.7, 0.5, (24, 24)), 0.0)
    centre = np_rng.uniform(-8, n_bins + 8, (24, 24))
    k = np.arange(n_bins + 1)
    from scipy.special import ndtr

    prof = np.diff(ndtr((k - centre[..., None]) / (PULSE_SIGMA_S / dt)), axis=-1)
    s = (pe[..., None] / eff * prof).astype(np.float32)
    b = np.full((24, 24), bg / (eff * det.gate_s), np.float32)
    return det.sample_histogram(s, b, np_rng), cfg


@pytest.mark.parametrize("bg", [0.0, 0.05, 0.75, 3.0])
@pytest.mark.parametrize("opts", [{}, {"false_alarm": 0.3}, {"min_counts": 1}, {"min_counts": 6, "window_sigmas": 1.0},
                                  {"refine": "parabola"}])
def test_screen_keeps_every_significant_pixel(np_rng, bg, opts):
    for _ in range(3):
        h, cfg = frame(np_rng, bg=bg, hot=0.05)
        kw = dict(pulses=cfg.pulses_per_frame, bin_width_s=cfg.tdc_bin_s, gate_start_s=cfg.gate_start_s,
                  pulse_sigma_s=PULSE_SIGMA_S, jitter_sigma_s=cfg.timing_jitter_ps * 1e-12, **opts)
        full = rc.detect_returns(h, **kw)
        screen = rc.significance_screen(h, **{k: v for k, v in kw.items() if k not in ("gate_start_s", "refine")})
        assert not (full.significant & ~screen).any()
        np.testing.assert_array_equal(rc.range_image(h, **kw), full.range_m)
        if bg >= 0.75 and not opts:  # the point of the screen: most background pixels drop out
            assert screen.sum() < 0.5 * screen.size


def test_screen_small_gate_and_inputs():
    rng = np.random.default_rng(3)
    h = rng.integers(0, 3, (5, 7, 12)).astype(np.uint16)  # K shorter than the windows
    h[0, 0, 5] = 40
    kw = dict(pulses=200, bin_width_s=500e-12, gate_start_s=0.0, pulse_sigma_s=PULSE_SIGMA_S)
    np.testing.assert_array_equal(rc.range_image(h, **kw), rc.detect_returns(h, **kw).range_m)
    assert rc.significance_screen(h, pulses=200, bin_width_s=500e-12, pulse_sigma_s=PULSE_SIGMA_S)[0, 0]
    with pytest.raises(ValueError, match="unsigned integer"):
        rc.significance_screen(h.astype(np.float32), pulses=200, bin_width_s=500e-12, pulse_sigma_s=PULSE_SIGMA_S)
    with pytest.raises(ValueError, match="more detections than pulses"):
        rc.range_image(h, **{**kw, "pulses": 10})
    f = h.astype(np.float32)  # float counts: no screen, same image
    np.testing.assert_array_equal(rc.range_image(f, **kw), rc.detect_returns(f, **kw).range_m)


def test_range_image_checks_options_even_when_no_pixel_passes():
    h = np.zeros((2, 2, 50), np.uint16)  # nothing passes the screen
    base = dict(pulses=10, bin_width_s=5e-10, gate_start_s=0.0, pulse_sigma_s=2e-9)
    for bad, msg in [(dict(pulses=0), "pulses"), (dict(refine="cubic"), "refine"), (dict(false_alarm=2.0), "false_alarm"),
                     (dict(pulse_sigma_s=-1.0), "pulse_sigma_s"), (dict(jitter_sigma_s=-1.0), "jitter_sigma_s"),
                     (dict(bin_width_s=0.0), "bin_width_s"), (dict(window_sigmas=0.0), "window_sigmas")]:
        with pytest.raises(ValueError, match=msg):
            rc.range_image(h, **{**base, **bad})
    assert np.isnan(rc.range_image(h, **base)).all()
