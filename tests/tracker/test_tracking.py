"""Following a drawn drone along a known path (ellipse 12 x 8 px, ~1 px/frame, Poisson noise)."""
import numpy as np
import pytest
import shapely

import tracker
from tracker import synthetic
from tracker.size import size_from_extent

N_FRAMES = 80
IFOV_DEG = 1.8 / 64  # the paper's sensor: 1.8 deg over 64 pixels


@pytest.fixture(scope="module")
def sequence():
    return synthetic.moving_target_frames(N_FRAMES, np.random.default_rng(7), size=(12.0, 8.0),
                                          speed_px=1.0, amplitude=30.0, background=1.0,
                                          range_m=51.0, ifov_deg=IFOV_DEG)


def _run(name, seq, **params):
    t = tracker.create(name, **params)
    first = seq[0]
    box = synthetic.outline(first.center, first.size, first.angle_deg, kind="rectangle")
    states = [t.init(first.frame, box=box)] + [t.update(m.frame) for m in seq[1:]]
    cle = np.array([np.inf if s.lost else np.hypot(*(s.center_px - m.center))
                    for s, m in zip(states, seq)])
    return states, cle


def test_path_moves_about_one_pixel_per_frame(sequence):
    c = np.array([m.center for m in sequence])
    step = np.hypot(*np.diff(c, axis=0).T)
    assert step == pytest.approx(np.ones_like(step), abs=0.05)
    assert all(m.visible for m in sequence)


def test_improved_meanshift_follows_with_mean_cle_below_1_px(sequence):
    states, cle = _run("improved-meanshift", sequence)
    assert not any(s.lost for s in states)
    assert cle.mean() < 1.0
    assert cle.max() < 1.0
    # box and size: IoU with the drawn ellipse's rectangle, and Eq. 28 at 51 m
    truth_size = size_from_extent(12.0, 8.0, 51.0, 1.8 / 64)
    ious = []
    for s, m in zip(states, sequence):
        true_box = shapely.Polygon(synthetic.outline(m.center, m.size, m.angle_deg, kind="rectangle"))
        box = shapely.Polygon(s.corners_px)
        ious.append(box.intersection(true_box).area / box.union(true_box).area)
        assert s.size_m == pytest.approx(truth_size, rel=0.15)
    assert np.mean(ious) > 0.7
    assert all(0.5 <= s.score <= 1.0 for s in states)


@pytest.mark.parametrize("name,mean_tol", [("kalman", 1.0), ("camshift-kalman", 1.0),
                                           ("improved-meanshift", 1.0), ("meanshift", 2.5)])
def test_every_tracker_follows(sequence, name, mean_tol):
    # the classical tracker reports the histogram Mean-Shift mode, which lags the target
    # by about a pixel at 1 px/frame (flat Bhattacharyya surface, tracker.meanshift)
    states, cle = _run(name, sequence)
    assert not any(s.lost for s in states)
    assert cle.mean() < mean_tol


def test_improved_meanshift_moments_orientation_option(sequence):
    states, cle = _run("improved-meanshift", sequence, orientation="moments")
    assert cle.mean() < 1.0
    angle_err = [abs((np.degrees(np.arctan2(*(s.corners_px[1] - s.corners_px[0])[::-1]))
                      - m.angle_deg + 90) % 180 - 90) for s, m in zip(states, sequence)]
    assert np.mean(angle_err) < 5.0
