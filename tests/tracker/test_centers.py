"""Centre-fitting methods (paper Sec. 3.2.1) on drawn targets whose centre is known.

SNR here: the target's amplitude (excess of a fully covered pixel over the background)
divided by the per-pixel noise standard deviation, Gaussian noise ``N(0, sigma^2)``.
"""
import numpy as np
import pytest

from tracker import centers, synthetic
from tracker.region import target_region

SHAPE = (64, 64)
POSITIONS = [(31.3, 30.6), (20.0, 41.5), (44.77, 18.21)]


def _cle(c, truth):
    return np.inf if c is None else float(np.hypot(c[0] - truth[0], c[1] - truth[1]))


@pytest.mark.parametrize("center", POSITIONS)
@pytest.mark.parametrize("kind,size,angle", [("ellipse", (12, 8), 0), ("ellipse", (12, 8), 35),
                                             ("rectangle", (10, 6), -50), ("ellipse", (3, 3), 0)])
def test_weighted_centroid_noise_free_within_0_05_px(kind, size, angle, center):
    img = synthetic.draw(SHAPE, center, size, angle, amplitude=40.0, kind=kind)
    assert _cle(centers.weighted_centroid(img), center) < 0.05


def test_weighted_centroid_at_snr_5_within_0_5_px(np_rng):
    sigma, amplitude = 1.0, 5.0  # SNR = 5
    errs = []
    for i in range(20):
        center = (np_rng.uniform(20, 44), np_rng.uniform(20, 44))
        img = synthetic.add_noise(
            synthetic.draw(SHAPE, center, (12, 8), np_rng.uniform(-90, 90), amplitude=amplitude,
                           background=2.0), np_rng, kind="gaussian", sigma=sigma)
        errs.append(_cle(centers.weighted_centroid(img), center))
    assert max(errs) < 0.5
    assert np.mean(errs) < 0.25


def test_weighted_centroid_poisson_within_0_5_px(np_rng):
    errs = []
    for i in range(20):
        center = (np_rng.uniform(20, 44), np_rng.uniform(20, 44))
        mean = synthetic.draw(SHAPE, center, (12, 8), np_rng.uniform(-90, 90), amplitude=25.0,
                              background=1.0)  # per-pixel Poisson SNR 25 / sqrt(26) ~ 5
        errs.append(_cle(centers.weighted_centroid(synthetic.add_noise(mean, np_rng)), center))
    assert max(errs) < 0.5


@pytest.mark.parametrize("name", list(centers.METHODS))
def test_every_method_finds_a_large_clean_disc(name):
    center = (31.3, 30.6)
    img = synthetic.draw(SHAPE, center, (20, 20), amplitude=50.0)
    # max value: some pixel of the flat top; centroid: partly covered edge pixels count
    # fully; Hough: 0.5 px accumulator cells
    tol = {"max-value": 10.0, "centroid": 0.25, "hough-circle": 0.75}.get(name, 0.05)
    assert _cle(centers.METHODS[name](img), center) < tol


@pytest.mark.parametrize("name", list(centers.METHODS))
def test_nothing_to_fit_gives_none(name, np_rng):
    fn = centers.METHODS[name]
    assert fn(np.zeros(SHAPE, np.float32)) is None
    assert fn(np_rng.poisson(2.0, SHAPE).astype(np.float32)) is None


def test_max_value_jumps_on_a_hot_pixel_weighted_centroid_does_not():
    center = (31.3, 30.6)
    img = synthetic.draw(SHAPE, center, (12, 8), 20, amplitude=30.0, background=1.0)
    before = centers.max_value(img)
    img[5, 58] = 200.0  # hot pixel far from the target
    assert centers.max_value(img) == (58.0, 5.0)
    assert _cle(centers.max_value(img), center) > 30 > _cle(before, center)
    assert _cle(centers.weighted_centroid(img), center) < 0.05


def test_max_value_on_a_flat_top_takes_the_first_plateau_pixel():
    img = synthetic.draw(SHAPE, (30.0, 30.0), (9, 9), kind="rectangle", amplitude=10.0)
    assert centers.max_value(img) == (26.0, 26.0)  # top-left of the 9 x 9 plateau: 4.2 px off
    assert _cle(centers.weighted_centroid(img), (30.0, 30.0)) < 1e-6


def test_centroid_ignores_intensity_and_follows_a_dim_appendage():
    # bright 8 x 8 px body with a dim (above threshold) 10 x 3 px appendage on its right:
    # the unweighted centroid moves towards the appendage much more than the weighted one
    body = synthetic.draw(SHAPE, (28.0, 30.0), (8, 8), kind="rectangle", amplitude=50.0)
    tail = synthetic.draw(SHAPE, (37.0, 30.0), (10, 3), kind="rectangle", amplitude=3.0)
    img = np.maximum(body, tail)
    shift_c = centers.centroid(img)[0] - 28.0
    shift_w = centers.weighted_centroid(img)[0] - 28.0
    assert shift_c > 1.5 and shift_w < 0.3


def test_hough_fails_on_small_noisy_targets(np_rng):
    # paper Sec. 3.2.1 / Fig. 13: edge-based centres are unreliable on small, noisy targets
    fails = {name: 0 for name in centers.METHODS}
    n = 20
    for i in range(n):
        center = (np_rng.uniform(20, 44), np_rng.uniform(20, 44))
        mean = synthetic.draw(SHAPE, center, (3, 3), amplitude=12.0, background=2.0)
        img = synthetic.add_noise(mean, np_rng)
        for name, fn in centers.METHODS.items():
            fails[name] += _cle(fn(img), center) > 1.0
    assert fails["weighted-centroid"] == 0 and fails["centroid"] == 0
    assert fails["hough-circle"] >= n // 2


def test_edge_methods_give_none_on_an_unresolved_target():
    img = np.zeros(SHAPE, np.float32)
    img[30, 20] = 5.0
    for name in ("max-value", "centroid", "weighted-centroid"):
        assert centers.METHODS[name](img) == (20.0, 30.0)
    assert centers.hough_circle(img) is None
    assert centers.edge_circle(img) is None


def test_edge_circle_is_biased_on_a_non_circular_outline():
    t = np.linspace(-np.pi / 2, np.pi / 2, 181)
    half_disc = np.column_stack((30 + 8 * np.cos(t), 30 + 8 * np.sin(t)))
    img = 20.0 * synthetic.polygon_coverage(SHAPE, half_disc)
    truth = (30 + 4 * 8 / (3 * np.pi), 30.0)  # area centroid of a half disc: 4 r / (3 pi)
    assert _cle(centers.weighted_centroid(img), truth) < 0.05
    assert _cle(centers.edge_circle(img), truth) > 0.4


def test_kasa_circle_exact_on_points_of_a_circle():
    t = np.linspace(0, 2 * np.pi, 17)
    pts = np.column_stack((3.5 + 7 * np.cos(t), -2.25 + 7 * np.sin(t)))
    assert centers.kasa_circle(pts) == pytest.approx((3.5, -2.25, 7.0))
    assert centers.kasa_circle(pts[:2]) is None
    assert centers.kasa_circle(np.column_stack((np.arange(5.0), np.arange(5.0)))) is None


def test_region_is_reused_when_given():
    img = synthetic.draw(SHAPE, (31.3, 30.6), (12, 8), amplitude=30.0)
    reg = target_region(img)
    assert centers.weighted_centroid(img, reg) == centers.weighted_centroid(img)
