"""Metrics on tiny fixtures whose values were worked out by hand (TrackEval style)."""

import math

import numpy as np
import pytest

from benchmarks import metrics as m

NAN = float("nan")
UNIT = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


def square(cx, cy, side=1.0):
    h = side / 2
    return np.array([[cx - h, cy - h], [cx + h, cy - h], [cx + h, cy + h], [cx - h, cy + h]])


def rotate(points, angle_deg, about=(0.0, 0.0)):
    a = math.radians(angle_deg)
    r = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    about = np.asarray(about)
    return (np.asarray(points) - about) @ r.T + about


# --- centre location error -------------------------------------------------------------

@pytest.mark.parametrize("pred, true, expected", [
    ((0, 0), (0, 0), 0.0),
    ((3, 4), (0, 0), 5.0),
    ((1, 1), (4, 5), 5.0),
    ((0, 0), (1, 1), math.sqrt(2)),
])
def test_cle_is_euclidean_distance(pred, true, expected):
    assert m.center_location_error([pred], [true])[0] == pytest.approx(expected)


def test_cle_is_nan_without_prediction():
    cle = m.center_location_error([[NAN, NAN], [3, 4]], [[1, 1], [0, 0]])
    assert math.isnan(cle[0]) and cle[1] == pytest.approx(5.0)


def test_cle_rejects_bad_shapes():
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        m.center_location_error([1, 2], [[1, 2]])
    with pytest.raises(ValueError, match="one length per frame"):
        m.center_location_error([[1, 2], [3, 4]], [[1, 2]])


# --- precision --------------------------------------------------------------------------

def test_precision_curve_counts_cle_le_t_and_missing_as_failure():
    curve = m.precision_curve([0.0, 1.0, 2.5, NAN], thresholds_px=[0, 1, 2, 2.5, 10])
    assert curve == pytest.approx([1 / 4, 2 / 4, 2 / 4, 3 / 4, 3 / 4])


def test_default_precision_grid_is_0_to_10_in_half_pixels():
    assert len(m.PRECISION_THRESHOLDS_PX) == 21
    assert m.PRECISION_THRESHOLDS_PX[4] == m.PRECISION_BOUND_PX == 2.0
    curve = m.precision_curve([0.0, 1.9, 2.1])
    assert curve[4] == pytest.approx(2 / 3)  # precision at 2 px
    assert curve[0] == pytest.approx(1 / 3) and curve[-1] == pytest.approx(1.0)


def test_precision_over_no_frames_is_nan():
    assert np.isnan(m.precision_curve([], thresholds_px=[2.0])).all()


# --- normalised precision ---------------------------------------------------------------

BOX_4x2 = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 2.0], [0.0, 2.0]])  # centre (2, 1)


@pytest.mark.parametrize("pred, expected", [
    ((2, 1), 0.0),
    ((3, 1), 1 / 4),                    # dx / w
    ((2, 2), 1 / 2),                    # dy / h
    ((3, 2), math.sqrt(5) / 4),         # sqrt((1/4)^2 + (1/2)^2)
    ((0, 1), 1 / 2),
])
def test_normalized_error_matches_trackingnet_on_axis_aligned_box(pred, expected):
    assert m.normalized_center_error([pred], [BOX_4x2])[0] == pytest.approx(expected)


@pytest.mark.parametrize("angle_deg", [30.0, 90.0, -45.0])
def test_normalized_error_is_taken_in_the_box_axes(angle_deg):
    # Offset (1, 0.5) in the box frame of a 4 x 2 box: sqrt((1/4)^2 + (0.5/2)^2) = sqrt(2)/4.
    box = rotate(BOX_4x2, angle_deg)
    pred = rotate([[3.0, 1.5]], angle_deg)
    assert m.normalized_center_error(pred, [box])[0] == pytest.approx(math.sqrt(2) / 4)


def test_normalized_error_rejects_degenerate_truth_box():
    with pytest.raises(ValueError, match="zero-length side in frames \\[0\\]"):
        m.normalized_center_error([[0, 0]], [np.zeros((4, 2))])


# --- rotated IoU ------------------------------------------------------------------------

R = math.sqrt(0.5)
UNIT_ROT45 = np.array([[0.5 + R, 0.5], [0.5, 0.5 + R], [0.5 - R, 0.5], [0.5, 0.5 - R]])
RECT_2x1 = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]])


@pytest.mark.parametrize("a, b, expected", [
    (UNIT, UNIT, 1.0),
    (UNIT, UNIT[::-1], 1.0),                               # corner order is irrelevant
    (UNIT, UNIT + [0.5, 0.0], 1 / 3),                      # 0.5 / 1.5
    (UNIT, UNIT + [0.5, 0.5], 1 / 7),                      # 0.25 / 1.75
    (UNIT, UNIT + [1.0, 0.0], 0.0),                        # touching edges
    (UNIT, UNIT + [2.0, 3.0], 0.0),                        # disjoint
    (UNIT, 2 * UNIT, 1 / 4),                               # contained
    # Octagon: 1 - 4 (sqrt2/2 - 1/2)^2 = 2 sqrt2 - 2; union 4 - 2 sqrt2; IoU = 1/sqrt2.
    (UNIT, UNIT_ROT45, 1 / math.sqrt(2)),
    # 2 x 1 rectangle and itself turned 90 deg about its centre: 1 / (2 + 2 - 1).
    (RECT_2x1, rotate(RECT_2x1, 90.0, about=(1.0, 0.5)), 1 / 3),
    (np.zeros((4, 2)), np.zeros((4, 2)), 0.0),             # zero area, zero union
])
def test_rotated_iou_by_hand(a, b, expected):
    assert m.rotated_iou(a, b) == pytest.approx(expected)
    assert m.rotated_iou(b, a) == pytest.approx(expected)


def test_rotated_iou_is_vectorised_and_nan_without_box():
    a = np.stack([UNIT, np.full((4, 2), NAN), UNIT])
    b = np.stack([UNIT + [0.5, 0.0], UNIT, UNIT_ROT45])
    iou = m.rotated_iou(a, b)
    assert iou.shape == (3,)
    assert iou[0] == pytest.approx(1 / 3) and math.isnan(iou[1])
    assert iou[2] == pytest.approx(1 / math.sqrt(2))


def test_rotated_iou_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="same shape"):
        m.rotated_iou(np.stack([UNIT, UNIT]), UNIT)


# --- success ----------------------------------------------------------------------------

def test_success_curve_and_auc_by_hand():
    # IoU > t over t = 0, 0.05, ..., 1: 3/4 for t <= 0.2 (5 thresholds), 2/4 for
    # 0.25..0.5 (6), 1/4 for 0.55..0.95 (9), 0 at t = 1. AUC = (15 + 12 + 9) / 84 = 3/7.
    curve = m.success_curve([1.0, 0.52, 0.22, NAN])
    expected = [3 / 4] * 5 + [2 / 4] * 6 + [1 / 4] * 9 + [0.0]
    assert curve == pytest.approx(expected)
    assert curve.mean() == pytest.approx(3 / 7)


def test_success_at_zero_threshold_excludes_zero_overlap():
    assert m.success_curve([0.0, 0.0, 0.01], thresholds=[0.0]) == pytest.approx([1 / 3])


# --- size -------------------------------------------------------------------------------

BODY = (0.2895, 0.180)
DEPLOYED = (0.490, 0.194)


@pytest.mark.parametrize("pred, true, expected_mm", [
    ((0.2989, 0.1955), BODY, (9.4, 15.5)),         # paper Table 1 vs fuselage
    ((0.2989, 0.1955), DEPLOYED, (191.1, 1.5)),    # paper Table 1 vs deployed
    ((0.2800, 0.1900), BODY, (9.5, 10.0)),
])
def test_size_error_mm(pred, true, expected_mm):
    assert m.size_error_mm([pred], true)[0] == pytest.approx(expected_mm)


def test_size_error_accepts_per_frame_truth_and_keeps_nan():
    err = m.size_error_mm([[0.3, 0.2], [NAN, NAN]], [[0.3, 0.1], [0.3, 0.1]])
    assert err[0] == pytest.approx([0.0, 100.0]) and np.isnan(err[1]).all()
    with pytest.raises(ValueError, match=r"true_size_m must have shape"):
        m.size_error_mm([[0.3, 0.2]], [0.3, 0.2, 0.1])


def test_fraction_size_under_needs_both_axes_strictly_below_and_an_estimate():
    err = [[10.5, 20.0], [190.0, 6.0], [NAN, NAN], [24.9, 24.9], [25.0, 0.0]]
    assert m.fraction_size_under(err, 25.0) == pytest.approx(2 / 5)


# --- track loss -------------------------------------------------------------------------

@pytest.mark.parametrize("cle, threshold, k, expected", [
    ([0, 4, 4, 0, 4, 4, 4], 3.0, 3, 4),
    ([0, 4, 4], 3.0, 3, None),
    ([NAN, NAN, NAN, 0], 3.0, 3, 0),       # no prediction counts as above
    ([3, 3, 3, 3], 3.0, 2, None),          # strictly above
    ([0, 0, 5], 3.0, 1, 2),
    ([0, 1, 9, 9, 9, 9, 9, 0], 3.0, 5, 2),
])
def test_track_loss_frame(cle, threshold, k, expected):
    assert m.track_loss_frame(cle, threshold_px=threshold, k=k) == expected


def test_track_loss_rejects_k_below_one():
    with pytest.raises(ValueError, match="k must be >= 1, got 0"):
        m.track_loss_frame([1.0], k=0)



@pytest.mark.parametrize("cle, rng, expected", [
    # receding: on target to 300 m, lost from 400 m (3 frames above 3 px) -> 300 m
    ([0, 1, 2, 9, 9, 9, 0], [100, 200, 300, 400, 500, 600, 700], 300.0),
    # never lost (2 bad frames < k): the farthest in-lock frame, not the bad one at 500 m
    ([0, 9, 9, 0, 0], [100, 500, 600, 200, 250], 250.0),
    # lost from the first frame: no in-lock frame
    ([NAN, NAN, NAN, 0], [100, 200, 300, 400], NAN),
    # a frame at the threshold is in lock (CLE <= 3 px)
    ([3, 4, 4, 4], [150, 160, 170, 180], 150.0),
])
def test_lock_range(cle, rng, expected):
    got = m.lock_range_m(cle, rng, threshold_px=3.0, k=3)
    assert (np.isnan(got) and np.isnan(expected)) or got == pytest.approx(expected)


def test_lock_range_rejects_unequal_lengths():
    with pytest.raises(ValueError, match="same length, got 2 and 3"):
        m.lock_range_m([0, 0], [1, 2, 3])


# --- state accuracy ---------------------------------------------------------------------

@pytest.mark.parametrize("iou, reported, present, expected", [
    # present+reported -> IoU, present+silent -> 0, absent+silent -> 1, absent+reported -> 0
    ([0.5, 0.8, 0.0, 0.0], [1, 0, 0, 1], [1, 1, 0, 0], (0.5 + 0 + 1 + 0) / 4),
    ([1.0, 1.0, 0.3], [1, 1, 1], [1, 1, 1], (1 + 1 + 0.3) / 3),
    ([NAN, NAN], [0, 0], [0, 0], 1.0),
    ([NAN, 0.9], [1, 1], [0, 1], 0.9 / 2),
])
def test_state_accuracy_by_hand(iou, reported, present, expected):
    assert m.state_accuracy(iou, reported, present) == pytest.approx(expected)


def test_rules_text_states_the_absent_frame_rule():
    rules = " ".join(m.RULES.split())          # the rule is wrapped in RULES
    assert m.ABSENT_FRAME_RULE in rules
    assert "an absent frame 1 if the tracker reports no target and 0 otherwise" in rules


# --- fps --------------------------------------------------------------------------------

def test_fps_is_frames_over_total_time():
    assert m.frames_per_second([0.1, 0.2, 0.2, NAN]) == pytest.approx(3 / 0.5)


@pytest.mark.parametrize("times", [[0.1, -0.1], [0.0, 0.0], []])
def test_fps_rejects_impossible_times(times):
    with pytest.raises(ValueError, match="frame time"):
        m.frames_per_second(times)


# --- summarise --------------------------------------------------------------------------

def truth_fixture(n=5):
    centers = np.array([[10.0 + i, 20.0] for i in range(n)])
    corners = np.stack([square(*c) for c in centers])
    return centers, corners


def replay(centers, corners, present, *, report_absent=()):
    """A perfect tracker: truth on present frames, nothing on absent ones."""
    n = len(centers)
    lost = ~np.asarray(present, bool)
    lost[list(report_absent)] = False
    pred_c = np.where(lost[:, None], NAN, centers)
    pred_k = np.where(lost[:, None, None], NAN, corners)
    pred_s = np.where(lost[:, None], NAN, np.array(BODY))
    return dict(pred_center_px=pred_c, pred_corners_px=pred_k, pred_size_m=pred_s,
                lost=lost, true_center_px=centers, true_corners_px=corners,
                size_body_m=BODY, size_deployed_m=DEPLOYED, present=present,
                frame_time_s=np.full(n, 0.01))


def test_perfect_tracker_scores_perfectly():
    centers, corners = truth_fixture(6)
    s = m.summarise(**replay(centers, corners, np.ones(6, bool)))
    assert s["cle_mean_px"] == 0.0 and s["cle_median_px"] == 0.0
    assert s["precision_2px"] == 1.0 and s["norm_precision_auc"] == 1.0
    assert s["average_overlap"] == pytest.approx(1.0) and s["success_rate_50"] == 1.0
    # OTB's success AUC counts IoU > t; IoU > 1 never holds, so the best score is 20/21.
    assert s["success_auc"] == pytest.approx(20 / 21)
    assert s["state_accuracy"] == pytest.approx(1.0)
    assert s["size_err_w_body_mm"] == pytest.approx(0.0) and s["size_under_25mm_body"] == 1.0
    assert s["size_under_25mm_deployed"] == 0.0
    assert s["track_loss_frame"] is None
    assert s["fps"] == pytest.approx(100.0)


@pytest.mark.parametrize("report_absent, expected", [
    ((), 6 / 6), ((1,), 5 / 6), ((1, 4), 4 / 6),
])
def test_reporting_a_target_on_absent_frames_costs_state_accuracy(report_absent, expected):
    centers, corners = truth_fixture(6)
    present = np.array([1, 0, 1, 1, 0, 1], bool)
    centers[~present] = NAN          # absent truth need not be finite
    corners[~present] = NAN
    args = replay(centers, corners, present)
    for i in report_absent:          # the tracker claims a target where there is none
        args["lost"][i] = False
        args["pred_center_px"][i] = (5.0, 5.0)
        args["pred_corners_px"][i] = square(5.0, 5.0)
    s = m.summarise(**args)
    assert s["state_accuracy"] == pytest.approx(expected)
    assert s["cle_mean_px"] == 0.0 and s["precision_2px"] == 1.0   # absent frames excluded
    assert s["n_present"] == 4


def test_summarise_by_hand():
    centers, corners = truth_fixture(5)
    present = np.array([1, 1, 1, 0, 1], bool)
    centers[3] = NAN
    corners[3] = NAN
    pred_c = centers.copy()
    pred_c[1] += [0.5, 0.0]                         # CLE 0.5, IoU 1/3
    pred_c[3] = NAN                                 # absent, tracker silent: SA 1
    pred_c[4] += [3.0, 0.0]                         # CLE 3, IoU 0
    pred_k = np.stack([square(*c) if np.isfinite(c).all() else np.full((4, 2), NAN)
                       for c in pred_c])
    pred_s = np.array([[0.2989, 0.1955], [0.30, 0.20], [0.29, 0.18], [NAN, NAN],
                       [0.49, 0.194]])
    lost = np.array([0, 0, 1, 0, 0], bool)          # frame 2: lost, its outputs ignored
    s = m.summarise(pred_center_px=pred_c, pred_corners_px=pred_k, pred_size_m=pred_s,
                    lost=lost, true_center_px=centers, true_corners_px=corners,
                    size_body_m=BODY, size_deployed_m=DEPLOYED, present=present,
                    frame_time_s=[0.01, 0.02, 0.03, 0.04, 0.1])
    expected = {
        "n_frames": 5, "n_present": 4, "n_reported": 3,
        "cle_mean_px": (0 + 0.5 + 3) / 3, "cle_median_px": 0.5,
        "precision_2px": 2 / 4,
        # normalised errors 0, 0.5, -, 3 on unit boxes: 1/4 for t < 0.5 (50), 2/4 at 0.5
        "norm_precision_auc": (50 * 1 + 2) / (4 * 51),
        # IoU 1, 1/3, 0, 0: 2/4 for t <= 0.3 (7), 1/4 for 0.35..0.95 (13), 0 at 1
        "success_auc": (7 * 2 + 13 * 1) / (4 * 21),
        "average_overlap": (1 + 1 / 3) / 4, "success_rate_50": 1 / 4,
        "size_err_w_body_mm": (9.4 + 10.5 + 200.5) / 3,
        "size_err_h_body_mm": (15.5 + 20.0 + 14.0) / 3,
        "size_err_w_deployed_mm": (191.1 + 190.0 + 0.0) / 3,
        "size_err_h_deployed_mm": (1.5 + 6.0 + 0.0) / 3,
        # the mean of the W and H errors per frame, then over the frames
        "size_err_body_mm": (9.4 + 10.5 + 200.5 + 15.5 + 20.0 + 14.0) / 6,
        "size_err_deployed_mm": (191.1 + 190.0 + 0.0 + 1.5 + 6.0 + 0.0) / 6,
        "size_under_25mm_body": 2 / 4, "size_under_25mm_deployed": 1 / 4,
        "track_loss_frame": None,
        "state_accuracy": (1 + 1 / 3 + 0 + 1 + 0) / 5,
        "fps": 5 / 0.2,
        "in_view_fraction": 4 / 5,
        # present and CLE <= 3 px: frames 0 (0), 1 (0.5), 4 (3); 2 lost, 3 absent
        "on_target_fraction": 3 / 5,
    }
    assert set(s) == set(expected)
    for key, value in expected.items():
        assert s[key] == pytest.approx(value, abs=1e-9), key


@pytest.mark.parametrize("present, threshold, k, expected", [
    ([1, 1, 1, 0, 1], 1.0, 2, 2),   # present frames 2 and 4 are consecutive across the gap
    ([1, 1, 1, 0, 1], 0.4, 2, 1),
    ([0, 1, 1, 1, 1], 0.0, 1, 1),   # index into the full sequence, not the present frames
])
def test_summarise_track_loss_skips_absent_frames(present, threshold, k, expected):
    centers, corners = truth_fixture(5)
    present = np.array(present, bool)
    args = replay(centers, corners, present)
    offsets = np.array([0.0, 0.5, 2.0, 0.0, 3.0])
    args["pred_center_px"] = centers + np.c_[offsets, np.zeros(5)]
    args["lost"] = np.zeros(5, bool)
    s = m.summarise(**args, loss_threshold_px=threshold, loss_min_frames=k)
    assert s["track_loss_frame"] == expected


def test_summarise_requires_truth_on_present_frames():
    centers, corners = truth_fixture(3)
    centers[1] = NAN
    with pytest.raises(ValueError, match=r"finite on present frames, not in frames \[1\]"):
        m.summarise(**replay(centers, corners, np.ones(3, bool)))
