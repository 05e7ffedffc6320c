"""Canny + PCA rotated rectangle (paper Sec. 3.2.2) on drawn targets with known answers."""
import numpy as np
import pytest

from tracker import synthetic
from tracker.centers import weighted_centroid
from tracker.edges import target_edges
from tracker.rectangle import (moment_angle, pca_angle, pca_rectangle, rectangle_from_corners,
                               rotated_corners)
from tracker.region import target_region

ANGLES = list(range(-60, 61, 10))
CENTRES = [(31.3, 30.6), (30.0, 30.0), (32.77, 31.21)]


def _fit(kind, size, angle, center, **edge_kw):
    img = synthetic.draw((64, 64), center, size, angle, amplitude=50.0, kind=kind)
    reg = target_region(img)
    c = weighted_centroid(img, reg)
    return img, reg, pca_rectangle(target_edges(img, reg, **edge_kw), c)


def _angle_err_deg(theta, angle_deg):
    return (np.degrees(theta) - angle_deg + 90.0) % 180.0 - 90.0


def test_corners_convention():
    c = rotated_corners((10.0, 20.0), 4.0, 2.0, 0.0)
    assert c == pytest.approx(np.array([[8, 19], [12, 19], [12, 21], [8, 21]]))
    c = rotated_corners((0.0, 0.0), 4.0, 2.0, np.pi / 2)  # w axis along +y
    assert c == pytest.approx(np.array([[1, -2], [1, 2], [-1, 2], [-1, -2]]))


def test_pca_of_points_on_a_known_rectangle():
    # points on the outline of a 10 x 4 rectangle rotated by 30 deg about (5, 7)
    th = np.radians(30.0)
    t = np.linspace(0, 1, 50, endpoint=False)
    local = np.vstack([np.column_stack([10 * t - 5, np.full_like(t, s * 2)]) for s in (-1, 1)]
                      + [np.column_stack([np.full_like(t, s * 5), 4 * t - 2]) for s in (-1, 1)])
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    pts = local @ R.T + (5.0, 7.0)
    box = pca_rectangle(pts, (5.0, 7.0))
    assert np.degrees(box.theta) == pytest.approx(30.0, abs=1e-6)
    assert box.w == pytest.approx(10.0, abs=0.2)
    assert box.h == pytest.approx(4.0, abs=1e-9)
    assert rectangle_from_corners(box.corners).w == pytest.approx(box.w)
    # the eigenvector's sign does not matter: theta is folded to (-90, 90]
    assert pca_angle(pts[::-1] * [1, 1], (5.0, 7.0)) == pytest.approx(box.theta)


def test_pca_needs_two_points():
    assert pca_rectangle(np.zeros((1, 2)), (0, 0)) is None
    assert pca_angle(np.zeros((0, 2)), (0, 0)) is None


@pytest.mark.parametrize("angle", ANGLES)
@pytest.mark.parametrize("size", [(20.0, 5.0), (24.0, 6.0)])
def test_pca_angle_elongated_rectangle_within_2_deg(size, angle):
    for c in CENTRES:
        _, _, box = _fit("rectangle", size, angle, c)
        assert abs(_angle_err_deg(box.theta, angle)) < 2.0


@pytest.mark.parametrize("angle", ANGLES)
@pytest.mark.parametrize("size", [(12.0, 8.0), (20.0, 5.0), (24.0, 6.0)])
def test_rectangle_extents_within_1_px(size, angle):
    for c in CENTRES:
        _, _, box = _fit("rectangle", size, angle, c)
        assert box.w == pytest.approx(size[0], abs=1.0)
        assert box.h == pytest.approx(size[1], abs=1.0)
        assert box.center == pytest.approx(c, abs=0.02)


def test_subpixel_edges_tighten_diagonal_extents():
    # pixel edge positions overstate a diagonal rectangle's extents; subpixel ones fix it
    errs = {}
    for sub in (False, True):
        errs[sub] = max(abs(_fit("rectangle", (20.0, 5.0), a, CENTRES[0], subpixel=sub)[2].w - 20.0)
                        for a in (-52.5, -37.5, 37.5, 52.5))
    assert errs[True] < 0.5 < errs[False]


def test_drone_sized_ellipse_angle_is_limited_but_moments_are_not():
    # documented in tracker.rectangle: edge-point PCA on a 12 x 8 px ellipse is off by
    # several degrees (pixel-quantised edge points), intensity moments are not
    pca_errs, mom_errs = [], []
    for angle in range(-60, 61, 5):
        for c in CENTRES:
            img, reg, box = _fit("ellipse", (12.0, 8.0), angle, c)
            pca_errs.append(abs(_angle_err_deg(box.theta, angle)))
            mom_errs.append(abs(_angle_err_deg(moment_angle(img, reg.mask), angle)))
            assert box.w == pytest.approx(12.0, abs=1.0) and box.h == pytest.approx(8.0, abs=1.0)
    assert 2.0 < max(pca_errs) < 9.0
    assert max(mom_errs) < 0.5
