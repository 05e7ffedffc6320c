"""Target size (paper Eq. 28) and the range it uses."""
import numpy as np
import pytest

from tracker.size import size_from_extent, target_range


def test_eq28_small_angle_is_range_times_angle():
    W, H = size_from_extent(10.0, 1.0, 100.0, 0.1)
    assert W == pytest.approx(100.0 * np.deg2rad(1.0), rel=1e-4)  # 2 tan(x/2) ~ x
    assert H == pytest.approx(100.0 * np.deg2rad(0.1), rel=1e-6)
    assert size_from_extent(0.0, 0.0, 10.0, 0.1) == pytest.approx((0.0, 0.0))


@pytest.mark.parametrize("args", [(1, 1, np.nan, 0.03), (1, 1, -5.0, 0.03), (1, 1, 50.0, 0.0),
                                  (-1, 1, 50.0, 0.03)])
def test_eq28_rejects_bad_inputs(args):
    with pytest.raises(ValueError):
        size_from_extent(*args)


def test_range_at_centroid_pixel_then_region_median_then_last():
    rng = np.full((10, 10), np.nan, np.float32)
    mask = np.zeros((10, 10), bool)
    mask[4:7, 4:7] = True
    rng[4, 4], rng[4, 5], rng[6, 6] = 50.0, 52.0, 60.0
    rng[5, 5] = 51.0
    assert target_range(rng, (5.2, 4.9), mask) == 51.0  # pixel (row 5, col 5)
    rng[5, 5] = np.nan
    assert target_range(rng, (5.2, 4.9), mask) == 52.0  # median of 50, 52, 60
    assert target_range(rng, (5.2, 4.9), None, last=48.0) == 48.0
    empty = np.full((10, 10), np.nan, np.float32)
    assert target_range(empty, (5, 5), mask, last=47.0) == 47.0
    assert target_range(empty, (5, 5), mask) is None
    assert target_range(None, (5, 5), mask) is None
    assert target_range(rng, (-3.0, 50.0), None) is None  # centre outside the image
    rng[5, 5] = 0.0  # not a valid range
    assert target_range(rng, (5, 5), mask) == 52.0
