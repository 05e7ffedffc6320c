"""Every tracker survives hard frames: reports lost, never raises; re-acquisition."""
import numpy as np
import pytest

import tracker
from tracker import synthetic
from tracker.base import FrameView

SHAPE = (64, 64)
IFOV = 1.8 / 64  # the paper's sensor: 1.8 deg over 64 pixels
NAMES = tracker.names()
DETECTS_LOSS = [n for n in NAMES if not n.startswith("opencv-")]
"""Trackers with a signal test of their own. OpenCV's report what OpenCV says (MIL never
reports a loss); tests/tracker/test_opencv_trackers.py holds their tests."""


def _target(center, rng, *, amplitude=30.0, background=1.0, size=(12, 8), angle=0.0, range_m=51.0):
    cov = synthetic.coverage(SHAPE, center, size, angle)
    img = synthetic.add_noise(background + amplitude * cov, rng)
    rng_img = np.where(cov > 0, np.float32(range_m), np.float32(np.nan)).astype(np.float32)
    return FrameView(img, rng_img, IFOV), bool(cov.any())


def _box(center, size=(12, 8)):
    return (center[0] - size[0] / 2, center[1] - size[1] / 2, size[0], size[1])


@pytest.mark.parametrize("name", DETECTS_LOSS)
def test_empty_frames(name):
    t = tracker.create(name)
    empty = np.zeros(SHAPE, np.float32)
    assert t.init(empty, box=_box((30, 30))).lost
    for _ in range(3):
        s = t.update(empty)
        assert s.lost and s.center_px is None and s.corners_px is None and s.size_m is None


@pytest.mark.parametrize("name", DETECTS_LOSS)
def test_all_noise_frames(name, np_rng):
    frames = [np_rng.poisson(lam, SHAPE).astype(np.float32) for lam in (0.05, 2.0, 20.0)]
    frames += [np_rng.normal(3.0, 1.0, SHAPE).astype(np.float32) for _ in range(2)]
    t = tracker.create(name)
    assert t.init(frames[0], box=_box((30, 30))).lost
    for f in frames * 2:
        assert t.update(f).lost


@pytest.mark.parametrize("name", DETECTS_LOSS)
def test_noise_after_a_target_is_lost(name, np_rng):
    t = tracker.create(name)
    f, _ = _target((30.0, 30.0), np_rng)
    assert not t.init(f, box=_box((30.0, 30.0))).lost
    lost = [t.update(np_rng.poisson(1.0, SHAPE).astype(np.float32)).lost for _ in range(8)]
    assert lost[-1]


@pytest.mark.parametrize("name", NAMES)
def test_nan_ranges(name, np_rng):
    t = tracker.create(name)
    f, _ = _target((30.0, 30.0), np_rng)
    nan = FrameView(f.intensity, np.full(SHAPE, np.nan, np.float32), IFOV)
    s = t.init(nan, box=_box((30.0, 30.0)))
    assert not s.lost and s.size_m is None  # nothing known about the range yet
    s = t.update(f)
    assert not s.lost
    s = t.update(FrameView(_target((30.5, 30.0), np_rng)[0].intensity, nan.range_m, IFOV))
    assert not s.lost
    if name in ("improved-meanshift", "camshift-kalman"):
        assert s.size_m is not None  # from the last known range (51 m)
        assert s.size_m[0] == pytest.approx(0.30, rel=0.15)
    no_range = FrameView(f.intensity, None, IFOV)  # a frame without a range image at all
    assert not t.update(no_range).lost


@pytest.mark.parametrize("name", NAMES)
def test_nan_intensity_pixels(name, np_rng):
    f, _ = _target((30.0, 30.0), np_rng)
    img = f.intensity.copy()
    img[::7, ::5] = np.nan
    t = tracker.create(name)
    t.init(img, box=_box((30.0, 30.0)))
    t.update(img)  # no exception


@pytest.mark.parametrize("name", NAMES)
def test_one_pixel_target(name, np_rng):
    t = tracker.create(name)
    states = []
    for i in range(12):
        img = np_rng.poisson(0.5, SHAPE).astype(np.float32)
        col = 20 + i // 2  # moves one pixel every other frame
        img[33, col] = 40.0
        f = FrameView(img, np.where(img == 40.0, np.float32(800.0), np.float32(np.nan)), IFOV)
        states.append((t.init(f, box=(col - 1.5, 31.5, 3, 3)) if i == 0 else t.update(f), col))
    if name in ("improved-meanshift", "kalman", "camshift-kalman"):
        for s, col in states[1:]:
            assert not s.lost
            assert s.center_px == pytest.approx((col, 33.0), abs=1.0)
    if name == "improved-meanshift":
        # the pixel itself, or pulled by < 0.15 px by a noise pixel the threshold attached
        s, col = states[-1]
        assert s.center_px == pytest.approx((col, 33.0), abs=0.15)
        pixel_m = 2 * np.tan(np.deg2rad(IFOV) / 2) * 800.0  # one pixel's footprint at 800 m
        assert np.all((s.size_m >= pixel_m * (1 - 1e-9)) & (s.size_m <= 3 * pixel_m))


def _leave_and_return(rng):
    """x: 40 -> 92 (out of the 64 px frame from x ~ 70) -> back to 30, 2 px per frame."""
    xs = list(range(40, 92, 2)) + list(range(92, 28, -2))
    return [(float(x), 30.0, *_target((float(x), 30.0), rng)) for x in xs]


@pytest.mark.parametrize("name", DETECTS_LOSS)
def test_target_leaves_the_field_of_view_and_returns(name, np_rng):
    seq = _leave_and_return(np_rng)
    t = tracker.create(name)
    states = [t.init(seq[0][2], box=_box(seq[0][:2]))] + [t.update(f) for _, _, f, _ in seq[1:]]
    visible = np.array([v for *_, v in seq])
    # an absence of 2 x 11 frames, longer than any tracker coasts
    absent = np.flatnonzero(~visible)
    assert len(absent) > 15
    assert states[absent[-1]].lost
    if name == "improved-meanshift":
        # every absent frame, but for at most one false alarm (alpha = 1e-3 per search,
        # two searches per frame: window, then whole frame)
        assert sum(not states[i].lost for i in absent) <= 1
    if name != "meanshift":  # the classical tracker never searches the frame
        # fully back in view (x <= 58) from here on: re-acquired and followed
        back = [i for i in range(absent[-1] + 1, len(seq)) if seq[i][0] <= 56]
        assert len(back) > 5
        for i in back:
            assert not states[i].lost
            assert np.hypot(*(states[i].center_px - seq[i][:2])) < 1.0


def _odd_frames():
    rng = np.random.default_rng(3)
    out = [np.zeros((1, 1)), np.full((2, 3), 5.0), np.full(SHAPE, 7.0), rng.poisson(1, (5, 7)).astype(float),
           rng.normal(-5.0, 1.0, SHAPE),
           np.full(SHAPE, np.inf), rng.normal(0, 1, SHAPE), -np.ones(SHAPE),
           rng.poisson(1e6, SHAPE).astype(float), rng.poisson(3, SHAPE).astype(np.uint16)]
    for idx, value in (((0, 0), 100.0), ((63, 63), 100.0), ((30, 30), 1e30), ((30, slice(30, 34)), 1e-30)):
        a = np.zeros(SHAPE)
        a[idx] = value
        out.append(a)
    a = np.zeros(SHAPE)
    a[10:54, 10:54] = 50.0  # a target filling most of the frame
    out.append(a)
    a = np.zeros(SHAPE)
    a[::2, ::2] = 50.0  # a grid of bright pixels
    out.append(a)
    return out


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("box", [(0, 0, 3, 3), (28, 28, 5, 5), (-10, -10, 3, 3), (60, 60, 20, 20)])
@pytest.mark.parametrize("name", NAMES)
def test_odd_frames_never_raise_or_warn(name, box):
    frames = _odd_frames()
    for i, first in enumerate(frames):
        t = tracker.create(name)
        t.init(first, box=box)
        for f in frames[i + 1:] + frames[:i + 1]:
            s = t.update(f)
            assert s.lost == (s.center_px is None)
