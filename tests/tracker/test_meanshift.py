"""Mean-Shift (paper Sec. 3.1): histogram model, iteration, and agreement with cv2.meanShift."""
import cv2
import numpy as np
import pytest

from tracker import synthetic
from tracker.meanshift import (HistogramModel, bhattacharyya, grey_bins, histogram_mean_shift,
                               kernel_histogram, mean_shift, window)

SHAPE = (64, 64)
CRIT = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 0.01)


def _cases(rng, n):
    for _ in range(n):
        c = rng.uniform(20, 44, 2)
        size = rng.uniform(2, 8, 2)
        img = synthetic.draw(SHAPE, tuple(c), tuple(size), rng.uniform(0, 180), amplitude=1.0)
        w, h = (int(v) for v in rng.integers(12, 20, 2))
        start = c + rng.uniform(-3, 3, 2)
        x0, y0 = int(round(start[0] - (w - 1) / 2)), int(round(start[1] - (h - 1) / 2))
        yield img, (x0, y0, w, h)


def _centroid(img):
    img = img.astype(np.float64)
    ys, xs = np.indices(img.shape)
    return np.array([(img * xs).sum(), (img * ys).sum()]) / img.sum()


def test_isolated_blob_same_mode_as_cv2_meanshift(np_rng):
    """Same weight image, same start window: both converge on the blob.

    Documented difference: cv2.meanShift moves its integer window in whole pixels and
    stops when the rounded shift ``round(m10/m00 - w/2)`` is zero, i.e. when
    ``x + w/2`` (its window "centre", in the corner convention) is within half a pixel
    of the centroid. Ours is subpixel and converges on the centroid itself. So the
    windows agree to +-0.5 px in OpenCV's convention, and in pixel-centre coordinates
    (docs/architecture.md#image-coordinates) OpenCV's window centre ``x + (w - 1)/2`` sits half a pixel up-left of
    the mode on average.
    """
    biases = []
    for img, (x0, y0, w, h) in _cases(np_rng, 60):
        _, (xc, yc, wc, hc) = cv2.meanShift(img, (x0, y0, w, h), CRIT)
        (mx, my), _ = mean_shift(img, (x0 + (w - 1) / 2, y0 + (h - 1) / 2), (w / 2, h / 2),
                                 support="rect", eps_px=1e-6, max_iter=100)
        assert (wc, hc) == (w, h)
        assert (mx, my) == pytest.approx(_centroid(img), abs=1e-6)
        assert abs(xc + w / 2 - mx) <= 0.5 + 1e-9
        assert abs(yc + h / 2 - my) <= 0.5 + 1e-9
        biases += [xc + (w - 1) / 2 - mx, yc + (h - 1) / 2 - my]
    assert np.mean(biases) == pytest.approx(-0.5, abs=0.1)


def test_blob_on_weak_background_within_a_pixel_of_cv2_meanshift(np_rng):
    # With background weight inside the window the centroid depends on where the window
    # is, so whole-pixel and subpixel windows stop at different places: within 0.8 px
    # for a background of 0.02 of the blob's level (600 seeded cases), up to ~1.8 px at
    # 0.05, where the background holds about a third of the window's weight.
    for img, (x0, y0, w, h) in _cases(np_rng, 30):
        img = img + np_rng.uniform(0, 0.02, img.shape).astype(np.float32)
        _, (xc, yc, _, _) = cv2.meanShift(img, (x0, y0, w, h), CRIT)
        (mx, my), _ = mean_shift(img, (x0 + (w - 1) / 2, y0 + (h - 1) / 2), (w / 2, h / 2),
                                 support="rect", eps_px=1e-3, max_iter=100)
        assert abs(xc + w / 2 - mx) < 1.0 and abs(yc + h / 2 - my) < 1.0


def test_window_supports():
    win = window((10.0, 10.0), (2.0, 1.0), SHAPE)
    assert win.inside.sum() == 3  # r^2 < 1: x - 10 in {-1, 0, 1} on row 10 only
    rect = window((10.0, 10.0), (2.0, 1.0), SHAPE, support="rect")
    assert rect.inside.sum() == 4 * 2  # [-2, 2) x [-1, 1)
    assert window((-10.0, 10.0), (2.0, 2.0), SHAPE) is None


def test_histogram_normalised_and_bhattacharyya_bounds(np_rng):
    img = np_rng.uniform(0, 10, SHAPE).astype(np.float32)
    bins = grey_bins(img, 10.0, 16)
    assert bins.min() >= 0 and bins.max() <= 15
    p = kernel_histogram(bins, window((30, 30), (6, 4), SHAPE), 16)
    assert p.sum() == pytest.approx(1.0) and (p >= 0).all()
    assert bhattacharyya(p, p) == pytest.approx(1.0)
    q = np.zeros(16)
    q[0] = 1
    r = np.zeros(16)
    r[1] = 1
    assert bhattacharyya(q, r) == 0.0


@pytest.mark.parametrize("offset", [(3.0, 0.0), (-2.0, 2.0), (0.0, -3.0), (2.5, 2.5)])
@pytest.mark.parametrize("bandwidth,tol", [((6.0, 4.0), 0.4), ((8.0, 6.0), 1.2)])
def test_histogram_mean_shift_returns_to_the_template(offset, bandwidth, tol):
    # A window the size of the target finds it to a few tenths of a pixel; a window with
    # a 2 px margin stops up to ~1 px short, because the kernel histogram hardly changes
    # while the target stays inside the window (a flat Bhattacharyya surface: rho > 0.998
    # there). Documented in tracker.meanshift.
    center = (31.3, 30.6)
    img = synthetic.draw(SHAPE, center, (12, 8), 20, amplitude=30.0, background=1.0)
    model = HistogramModel.build(img, center, bandwidth, 31.0, 16)
    bins = grey_bins(img, model.scale, 16)
    start = (center[0] + offset[0], center[1] + offset[1])
    y, n_iter, rho = histogram_mean_shift(bins, model, start, eps_px=0.01, max_iter=50)
    assert np.hypot(*(y - center)) < tol
    assert n_iter < 50
    assert model.similarity(bins, y) > 0.99 > model.similarity(bins, start)
    assert rho == pytest.approx(model.similarity(bins, y), abs=1e-3)


def test_histogram_mean_shift_outside_the_image_is_none():
    img = synthetic.draw(SHAPE, (31.3, 30.6), (12, 8), amplitude=30.0)
    model = HistogramModel.build(img, (31.3, 30.6), (8.0, 6.0), 31.0, 16)
    assert histogram_mean_shift(grey_bins(img, 31.0, 16), model, (-40.0, 30.0)) is None
