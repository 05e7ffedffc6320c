"""Paper Table 1 (Guo et al., Drones 2025): the worked example every implementation must reproduce."""
import numpy as np
import pytest

from tracker.rectangle import rectangle_from_corners, rotated_corners
from tracker.size import size_from_extent

IFOV_DEG = 1.8 / 64
CORNERS = np.array([[27.36, 12.77], [39.31, 12.26], [39.65, 20.06], [27.70, 20.57]])
CENTER = (33.51, 16.42)
W_PX, H_PX, L_M = 11.94, 7.81, 51.0


def test_size_from_table_extents():
    W, H = size_from_extent(W_PX, H_PX, L_M, IFOV_DEG)
    assert W * 1e3 == pytest.approx(298.9, abs=0.05)
    assert H * 1e3 == pytest.approx(195.5, abs=0.05)


def test_centre_of_table_corners():
    box = rectangle_from_corners(CORNERS)
    # mean of the corners is (33.505, 16.415): the table's (33.51, 16.42) to its rounding
    assert box.center == pytest.approx(CENTER, abs=0.0051)


def test_sides_of_table_corners():
    box = rectangle_from_corners(CORNERS)
    # both pairs of opposite sides agree and the corners form a right angle
    d = np.diff(np.vstack([CORNERS, CORNERS[:1]]), axis=0)
    lengths = np.hypot(d[:, 0], d[:, 1])
    assert lengths[0] == pytest.approx(lengths[2], abs=1e-9)
    assert lengths[1] == pytest.approx(lengths[3], abs=1e-9)
    assert abs(d[0] @ d[1]) / (lengths[0] * lengths[1]) < 2e-3
    # the corners give 11.961 x 7.807 px
    assert box.w == pytest.approx(11.961, abs=0.001)
    assert box.h == pytest.approx(7.807, abs=0.001)
    # Against the table: h agrees within the corners' rounding (+-0.005 per coordinate
    # moves a side by at most 0.011 px). w does not quite: 11.961 vs 11.94 is 0.021 px,
    # twice what rounding allows, so the table's w (which gives its 298.9 mm; 11.961 px
    # would give 299.4 mm) was not computed from the rounded corners. Assert what holds.
    assert box.h == pytest.approx(H_PX, abs=0.011)
    assert box.w == pytest.approx(W_PX, abs=0.025)
    assert abs(box.w - W_PX) > 0.011  # the documented discrepancy, so that it stays visible


def test_corners_rebuilt_from_centre_extents_and_angle():
    box = rectangle_from_corners(CORNERS)
    assert np.degrees(box.theta) == pytest.approx(-2.444, abs=0.01)
    rebuilt = rotated_corners(CENTER, W_PX, H_PX, box.theta)
    # the same order (top-left, top-right, bottom-right, bottom-left), within the
    # table's rounding plus its 0.02 px w discrepancy (0.01 px at each end)
    assert rebuilt == pytest.approx(CORNERS, abs=0.02)
