"""The tracker interface: registry, frame adapter, boxes, TrackState."""
import types

import numpy as np
import pytest

import tracker
from tracker.base import as_frame, box_corners, box_geometry


def test_names_lists_the_trackers():
    assert tracker.names() == ["camshift-kalman", "improved-meanshift", "kalman", "meanshift", "opencv-csrt",
                               "opencv-kcf", "opencv-mil", "range-gated"]


@pytest.mark.parametrize("name", ["camshift-kalman", "improved-meanshift", "kalman", "meanshift", "range-gated"])
def test_create_builds_a_tracker_with_its_name(name):
    t = tracker.create(name)
    assert isinstance(t, tracker.Tracker) and t.name == name
    assert t.needs_box == (name == "meanshift")


def test_create_rejects_unknown_names_and_parameters():
    with pytest.raises(ValueError, match="unknown tracker 'nope'; available: camshift-kalman"):
        tracker.create("nope")
    with pytest.raises(ValueError, match="improved-meanshift.*bogus"):
        tracker.create("improved-meanshift", bogus=1)
    with pytest.raises(ValueError, match="n_bins must be an integer > 1, got 1"):
        tracker.create("improved-meanshift", n_bins=1)
    with pytest.raises(ValueError, match="orientation"):
        tracker.create("improved-meanshift", orientation="sideways")
    with pytest.raises(ValueError, match="gate_chi2"):
        tracker.create("kalman", gate_chi2=-1.0)


def test_meanshift_needs_a_box():
    with pytest.raises(ValueError, match="meanshift needs a first box"):
        tracker.create("meanshift").init(np.zeros((64, 64), np.float32))


def test_register_refuses_a_second_class_under_a_taken_name():
    with pytest.raises(ValueError, match="already registered"):
        @tracker.register("kalman")
        class Other(tracker.Tracker):
            pass


def test_as_frame_from_arrays_and_objects():
    img = np.arange(12, dtype=np.float64).reshape(3, 4)
    f = as_frame(img)  # a bare intensity image: no range, no histogram, geometry unknown
    assert f.intensity.dtype == np.float32 and f.range_m is None and f.histogram is None
    assert f.ifov_deg is None and f.pulses is None and f.gate_start_m is None and f.bin_width_m is None
    rng = np.full((3, 4), 50.0)
    f = as_frame(img, range_m=rng, ifov_deg=0.01, pulses=100)
    assert f.range_m.dtype == np.float32 and f.ifov_deg == 0.01 and f.pulses == 100
    hist = np.zeros((3, 4, 5), np.uint16)
    obj = types.SimpleNamespace(intensity=img, range_m=rng, ifov_deg=0.02, pulses=7, histogram=hist,
                                gate_start_m=700.0, bin_width_m=0.075, truth="never read")
    f = as_frame(obj)
    assert f.ifov_deg == 0.02 and f.pulses == 7 and f.range_m.shape == (3, 4)
    assert f.histogram is hist and f.gate_start_m == 700.0 and f.bin_width_m == 0.075
    assert as_frame(f) is f


def test_as_frame_names_what_an_incomplete_frame_lacks():
    obj = types.SimpleNamespace(intensity=np.ones((3, 4)), range_m=None, ifov_deg=0.02, pulses=7)
    with pytest.raises(TypeError, match="lacks histogram, gate_start_m, bin_width_m"):
        as_frame(obj)


def test_the_histogram_is_read_on_first_access_only():
    """A store frame's histogram is one (64, 64, K) chunk: as_frame and the trackers that
    do not use it never read it; the frame a tracker reads keeps it once read; the store
    frame does not (each access reads)."""
    sim_frame = pytest.importorskip("sim.frame")
    reads = []
    hist = np.zeros((8, 8, 200), np.uint16)

    def read():
        reads.append(1)
        return hist

    z = np.zeros((8, 8), np.float32)
    frame = sim_frame.Frame(index=0, time_s=0.0, intensity=z, range_m=z, signal_photons=z,
                            background_pe=z, histogram=read, truth=None, ifov_deg=1.8 / 64,
                            pulses=1000, gate_start_m=0.0, bin_width_m=0.075)
    f = as_frame(frame)
    for name in ("improved-meanshift", "kalman", "camshift-kalman"):
        tracker.create(name).init(frame, box=(2, 2, 3, 3))
    assert reads == []
    assert f.histogram is hist and f.histogram is hist
    assert reads == [1]
    assert frame.histogram is hist and reads == [1, 1]


def test_as_frame_replaces_non_finite_intensity_and_validates():
    img = np.ones((4, 4), np.float32)
    img[1, 1] = np.nan
    img[2, 2] = np.inf
    f = as_frame(img)
    assert np.isfinite(f.intensity).all() and f.intensity[1, 1] == 0 and f.intensity[2, 2] == 0
    assert np.isnan(img[1, 1])  # the caller's array is not modified
    with pytest.raises(ValueError, match=r"non-empty 2-D array, got shape \(4,\)"):
        as_frame(np.ones(4))
    with pytest.raises(ValueError, match="range_m shape"):
        as_frame(np.ones((4, 4)), range_m=np.ones((3, 4)))
    with pytest.raises(ValueError, match="ifov_deg"):
        as_frame(np.ones((4, 4)), ifov_deg=0.0)


def test_box_forms_are_equivalent():
    xywh = (10.0, 20.0, 12.0, 8.0)
    c = box_corners(xywh)
    assert c == pytest.approx(np.array([[10, 20], [22, 20], [22, 28], [10, 28]]))
    assert box_corners(c) == pytest.approx(c)
    center, w, h, ang = box_geometry(xywh)
    assert center == pytest.approx((16.0, 24.0)) and (w, h, ang) == pytest.approx((12, 8, 0))


@pytest.mark.parametrize("bad", [(1, 2, 3), (0, 0, -1, 2), np.zeros((3, 2)), (0, 0, np.nan, 1)])
def test_bad_boxes_raise_value_error(bad):
    with pytest.raises(ValueError, match="box"):
        box_corners(bad)


def test_lost_state_convention():
    s = tracker.TrackState.lost_state()
    assert s.lost and s.center_px is None and s.corners_px is None and s.size_m is None
    assert s.score == 0.0


def test_trackers_accept_the_contract_frame():
    sim_frame = pytest.importorskip("sim.frame")
    from tracker import synthetic
    img = synthetic.draw((64, 64), (30.0, 30.0), (12, 8), amplitude=30.0)
    rng = np.where(img > 0, 51.0, np.nan).astype(np.float32)
    z = np.zeros((64, 64), np.float32)
    f = sim_frame.Frame(index=0, time_s=0.0, intensity=img, range_m=rng, signal_photons=z,
                        background_pe=z, histogram=np.zeros((64, 64, 1), np.uint16), truth=None,
                        ifov_deg=1.8 / 64, pulses=1000, gate_start_m=0.0, bin_width_m=0.15)
    for name in tracker.names():
        s = tracker.create(name).init(f, box=(24, 26, 12, 8))
        assert not s.lost and s.center_px == pytest.approx((30.0, 30.0), abs=0.6)
