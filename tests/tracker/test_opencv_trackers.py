"""OpenCV's trackers behind the tracker interface: the 8-bit image, the box conversion,
faithfulness to cv2, and tracking a drawn target whose answer is known."""
import cv2
import numpy as np
import pytest

import tracker
from tracker import synthetic
from tracker.base import FrameView
from tracker.grey8 import Grey8, full_scale, to_grey8
from tracker.opencv_trackers import MIN_BOX_PX, _seed_random, cv_rect, rect_corners

OPENCV = ["opencv-csrt", "opencv-kcf", "opencv-mil"]
SHAPE = (64, 64)
PULSES = 200


def test_registered_with_a_first_box_and_8bit_intensity():
    for name in OPENCV:
        assert name in tracker.names()
        t = tracker.create(name)
        assert t.needs_box and t.sees == ("intensity-8bit",)


def test_grey8_is_the_fraction_of_pulses_that_fired():
    img = np.array([[0.0, 100.0, 200.0], [1.0, np.nan, np.inf]], np.float32)
    g = to_grey8(img, full_scale(PULSES))
    assert g.dtype == np.uint8
    assert g.tolist() == [[0, 128, 255], [1, 0, 0]]  # 127.5 rounds to even, 1.275 -> 1
    assert full_scale(None, np.array([[3.0, np.nan]])) == 3.0
    assert full_scale(None, np.zeros((2, 2))) == 1.0
    with pytest.raises(ValueError, match="pulses"):
        full_scale(0)


def test_grey8_scale_is_fixed_by_the_first_frame():
    conv = Grey8()
    dim = FrameView(np.full(SHAPE, 10.0, np.float32), None, 1.8 / 64, 100)
    bright = FrameView(np.full(SHAPE, 90.0, np.float32), None, 1.8 / 64, 100)
    assert conv(dim)[0, 0] == 26 and conv(bright)[0, 0] == 230 and conv.full == 100
    plain = Grey8()  # no pulse count: the first frame's peak
    assert plain(np.full(SHAPE, 50.0))[0, 0] == 255
    assert plain(np.full(SHAPE, 25.0))[0, 0] == 128


def test_cv_rect_keeps_the_centre_and_round_trips_pixel_boxes():
    assert cv_rect((24, 26, 12, 8), SHAPE) == (24, 26, 13, 9)  # half-cut pixels are in
    k = rect_corners(cv_rect((24, 26, 12, 8), SHAPE))
    assert k.mean(axis=0) == pytest.approx((30.0, 30.0))
    exact = (23.5, 25.5, 13, 9)  # covers pixel columns 24..36, rows 26..34
    assert cv_rect(exact, SHAPE) == (24, 26, 13, 9)
    assert rect_corners((24, 26, 13, 9))[0].tolist() == [23.5, 25.5]
    # rotated box: its axis-aligned hull
    th = np.deg2rad(30)
    u, v = np.array([np.cos(th), np.sin(th)]) * 5, np.array([-np.sin(th), np.cos(th)]) * 3
    c = np.array([32.0, 32.0])
    # hull x 26.17..37.83, y 26.90..37.10: pixels 27..37 are at least half inside
    assert cv_rect(np.array([c - u - v, c + u - v, c + u + v, c - u + v]), SHAPE) == (27, 27, 11, 11)


def test_cv_rect_small_edge_and_missing_boxes():
    assert cv_rect((29.5, 29.5, 1, 1), SHAPE) == (28, 28, MIN_BOX_PX, MIN_BOX_PX)  # grown about pixel 30
    assert cv_rect((-3.0, 50.0, 8, 20), SHAPE) == (0, 50, 6, 14)  # clipped to the image
    assert cv_rect((60.0, 30.0, 3, 3), SHAPE) == (59, 30, 5, 5)  # grown, moved inside
    assert cv_rect((-10, -10, 3, 3), SHAPE) is None  # misses the image
    assert cv_rect((0, 0, 3, 3), (4, 64)) is None  # image too small


def _frames(n, rng, start=(20.0, 30.0), step=(1.0, 0.5)):
    out, centres = [], []
    for i in range(n):
        c = (start[0] + step[0] * i, start[1] + step[1] * i)
        cov = synthetic.coverage(SHAPE, c, (12, 8))
        img = np.minimum(synthetic.add_noise(20.0 + 150.0 * cov, rng), PULSES).astype(np.float32)
        out.append(FrameView(img, None, 1.8 / 64, PULSES))
        centres.append(c)
    return out, np.array(centres)


@pytest.mark.parametrize("name", OPENCV)
def test_follows_a_drawn_moving_target(name, np_rng):
    """A 12 x 8 px ellipse moving 1.1 px/frame: KCF and CSRT within 1.6 px; MIL, whose
    boxes wander, stays on the target (its centre inside the target's 12 x 8 box)."""
    frames, truth = _frames(8, np_rng)
    t = tracker.create(name)
    s0 = t.init(frames[0], box=(truth[0][0] - 6, truth[0][1] - 4, 12, 8))
    assert not s0.lost and s0.center_px == pytest.approx(truth[0], abs=0.5)
    for f, c in zip(frames[1:], truth[1:]):
        s = t.update(f)
        assert not s.lost
        d = s.center_px - c
        if name == "opencv-mil":
            assert abs(d[0]) < 6 and abs(d[1]) < 4, (s.center_px, c)
        else:
            assert np.hypot(*d) < 1.6, (name, s.center_px, c)
        assert s.size_m is None and s.score == 1.0


@pytest.mark.parametrize("name", OPENCV)
def test_reports_what_opencv_reports(name, np_rng):
    """The wrapper's boxes are cv2's own on the 8-bit BGR image, pixel for pixel, and the
    same on a second run (seeded)."""
    frames, truth = _frames(5, np_rng)
    raw = getattr(cv2, tracker.create(name).cv_name)()
    bgr = [cv2.cvtColor(to_grey8(f.intensity, PULSES), cv2.COLOR_GRAY2BGR) for f in frames]
    box = (truth[0][0] - 6, truth[0][1] - 4, 12, 8)
    runs = []
    for _ in range(2):  # one after the other: MIL draws from OpenCV's one global RNG
        t = tracker.create(name)
        t.init(frames[0], box=box)
        runs.append([t.update(f) for f in frames[1:]])
    _seed_random()
    raw.init(bgr[0], cv_rect(box, SHAPE))
    for s, s2, b in zip(runs[0], runs[1], bgr[1:]):
        ok, rect = raw.update(b)
        assert s.lost == (not ok)
        if ok:
            assert s.corners_px.tolist() == rect_corners(rect).tolist()
        assert s2.lost == s.lost and (s.lost or s2.corners_px.tolist() == s.corners_px.tolist())


@pytest.mark.parametrize("name", OPENCV)
def test_a_frame_of_another_shape_is_no_target(name, np_rng):
    frames, truth = _frames(3, np_rng)
    t = tracker.create(name)
    t.init(frames[0], box=(truth[0][0] - 6, truth[0][1] - 4, 12, 8))
    assert t.update(FrameView(np.zeros((32, 48), np.float32), None, 1.8 / 64, PULSES)).lost
    assert not t.update(frames[1]).lost


def test_prepare_is_the_8bit_bgr_image(np_rng):
    frames, _ = _frames(1, np_rng)
    t = tracker.create("opencv-kcf")
    img = t.prepare(frames[0])
    assert img.shape == (*SHAPE, 3) and img.dtype == np.uint8
    assert (img[:, :, 0] == to_grey8(frames[0].intensity, PULSES)).all()
    assert (img[:, :, 0] == img[:, :, 2]).all()
    assert t.prepare(img) is img  # already prepared


def test_needs_a_box():
    with pytest.raises(ValueError, match="first box"):
        tracker.create("opencv-mil").init(np.zeros(SHAPE, np.float32))
    with pytest.raises(RuntimeError, match="before init"):
        tracker.create("opencv-mil").update(np.zeros(SHAPE, np.float32))
