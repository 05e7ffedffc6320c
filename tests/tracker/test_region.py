"""Target region extraction: background, threshold, significance, choice."""
import numpy as np
import pytest

from tracker import synthetic
from tracker.region import background, find_regions, target_region

SHAPE = (64, 64)


@pytest.mark.parametrize("level", [0.05, 0.5, 3.0, 30.0])
def test_background_of_poisson_counts(level, np_rng):
    img = np_rng.poisson(level, SHAPE).astype(np.float32)
    img += np.round(synthetic.draw(SHAPE, (30, 30), (12, 8), amplitude=40.0))  # does not bias it
    bg = background(img)
    assert bg.counts
    assert bg.level == pytest.approx(level, rel=0.15, abs=0.01)
    assert bg.noise == pytest.approx(np.sqrt(level), rel=0.15)


def test_background_of_gaussian_noise_and_a_large_target(np_rng):
    img = synthetic.draw(SHAPE, (30, 30), (40, 30), amplitude=1.0)  # ~30 % of the frame
    bg = background(img)
    assert not bg.counts and bg.level == 0.0 and bg.noise == 0.0
    noisy = synthetic.add_noise(img, np_rng, kind="gaussian", sigma=0.1)
    bg = background(noisy)
    assert bg.level == pytest.approx(0.0, abs=0.02) and bg.noise == pytest.approx(0.1, rel=0.1)


def test_empty_and_noise_only_frames_have_no_region(np_rng):
    assert target_region(np.zeros(SHAPE, np.float32)) is None
    false_alarms = 0
    for level in (0.01, 0.05, 0.3, 2.0, 20.0):
        for _ in range(20):
            false_alarms += target_region(np_rng.poisson(level, SHAPE).astype(np.float32)) is not None
    for _ in range(20):
        false_alarms += target_region(np_rng.normal(5.0, 1.0, SHAPE).astype(np.float32)) is not None
    assert false_alarms <= 1  # alpha = 1e-3 per frame


def test_one_bright_pixel_is_found(np_rng):
    img = np_rng.poisson(0.5, SHAPE).astype(np.float32)
    img[40, 12] = 15
    reg = target_region(img)
    assert reg is not None and reg.mask[40, 12] and reg.n_pixels <= 3


def test_strongest_region_wins_and_within_restricts(np_rng):
    img = synthetic.draw(SHAPE, (15, 15), (4, 4), amplitude=10.0)
    img += synthetic.draw(SHAPE, (45, 45), (10, 8), amplitude=10.0)
    regs = find_regions(img)
    assert len(regs) == 2
    assert regs[0].mask[45, 45] and regs[1].mask[15, 15]
    assert regs[0].excess > regs[1].excess
    x0, y0, x1, y1 = regs[0].bbox
    assert (x0, y0, x1, y1) == (40, 41, 50, 49)
    near = find_regions(img, within=(slice(10, 20), slice(10, 20)))
    assert len(near) == 1 and near[0].mask[15, 15]
    assert find_regions(img, within=(slice(0, 5), slice(0, 5))) == []


def test_within_never_cuts_a_region_at_the_search_margin():
    img = np.zeros(SHAPE, np.float32)
    img[30:33, 5:60] = 20.0  # a long bar; the window sees only its left end
    regs = find_regions(img, within=(slice(28, 35), slice(3, 10)))
    assert len(regs) == 1 and regs[0].bbox == (5, 30, 59, 32) and regs[0].n_pixels == 165
    small = find_regions(img, within=(slice(28, 35), slice(3, 10)), bg=background(img))
    assert small[0].mask.sum() == 165


def test_region_attributes():
    img = np.zeros(SHAPE, np.float32)
    img[10:12, 20:23] = 4.0
    (reg,) = find_regions(img)
    assert reg.bbox == (20, 10, 22, 11) and reg.n_pixels == 6
    assert reg.signal == 24.0 and reg.excess == 24.0 and reg.pvalue == 0.0
    rs, cs = reg.slices
    assert reg.mask[rs, cs].all() and reg.mask.sum() == 6
