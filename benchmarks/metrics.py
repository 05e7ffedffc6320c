"""Per-frame tracking metrics for one (tracker, sequence) result.

Plain functions on numpy arrays, following the conventions of the standard toolkits
(OTB: Wu et al., TPAMI 2015 and its ``calcSeqErrRobust.m``; GOT-10k: Huang et al., TPAMI
2021 and the ``got10k`` toolkit; TrackingNet: Müller et al., ECCV 2018; Anti-UAV: Jiang
et al., IEEE TMM 2021 and its ``evaluate`` script) as summarised in docs/metrics.md. The rules
the numbers follow, including the absent-frame rule, are in :data:`RULES`; print it with
the results.

Conventions: image coordinates in pixels as OpenCV (x = column, y = row); a box is given
by its four corners ``(4, 2)``; sizes ``(W, H)`` in metres; NaN marks "no prediction".
"""

from __future__ import annotations

import math
import textwrap

import numpy as np
import shapely

# Precision curve: CLE <= t for t = 0, 0.5, ..., 10 px (OTB's 0..50 px is most of a 64 px frame).
PRECISION_THRESHOLDS_PX = np.linspace(0.0, 10.0, 21)
PRECISION_BOUND_PX = 2.0  # the paper's centre-error bound
# Normalised precision: TrackingNet, thresholds 0..0.5 in steps of 0.01 (pytracking's grid).
NORM_PRECISION_THRESHOLDS = np.linspace(0.0, 0.5, 51)
# Success curve: IoU > t for t in linspace(0, 1, 21) (OTB, GOT-10k).
SUCCESS_THRESHOLDS = np.linspace(0.0, 1.0, 21)
SIZE_BOUND_MM = 25.0  # the paper's size-error bound, 2.5 cm
# Track loss: CLE above 3 px (the paper's acceptable centre error, "one-fifth of the target
# size ... about 3 pixels", Sec. 4.1) for 5 consecutive present frames. A project choice.
LOSS_THRESHOLD_PX = 3.0
LOSS_MIN_FRAMES = 5

ABSENT_FRAME_RULE = (
    "Absent frames (target out of view or returning below one photon, as flagged by the "
    "sequence's `present` array) are excluded from CLE, precision, normalised precision, "
    "success, size error and track loss. Anti-UAV state accuracy scores every frame: a "
    "present frame by its IoU (0 if the tracker reports no target), an absent frame 1 if "
    "the tracker reports no target and 0 otherwise."
)

RULES = f"""Metric rules (benchmarks.metrics)
- Truth: one truth box per frame (sim.truth_boxes: body by default, the paper's reference;
  deployed with the propeller discs; imaged, the pixels returning >= half a full pixel's
  signal); the true centre is its centre (the mean of its corners). Size error against
  the body W x H.
- A frame has a prediction when the tracker did not flag it lost and its centre is finite;
  a lost frame counts as "no target reported" for every metric.
{textwrap.fill(ABSENT_FRAME_RULE, 88, initial_indent='- ', subsequent_indent='  ')}
- CLE: Euclidean centre distance in px. Mean and median over present frames with a
  prediction; frames without one are excluded from the mean but count as failures in
  every fraction (precision, normalised precision, success, size).
- Precision (OTB): fraction of present frames with CLE <= t, t = 0..10 px in 0.5 px
  steps; headline number at t = {PRECISION_BOUND_PX:g} px.
- Normalised precision (TrackingNet): centre error expressed in the true box's own axes
  and divided by its side lengths, fraction <= t for t = 0..0.5 in 0.01 steps; headline
  number = mean of that curve (AUC over [0, 0.5]).
- IoU: exact polygon intersection (shapely) of the convex hulls of the four corners;
  0 for a frame without a predicted box. Success (OTB): fraction with IoU > t for
  t = linspace(0, 1, 21); AUC = mean of the curve, so a perfect tracker scores 20/21
  (IoU > 1 never holds). Average overlap (GOT-10k AO) = mean IoU; SR50 = fraction IoU > 0.5.
- Size error: |W_est - W_true|, |H_est - H_true| in mm against body and deployed size;
  means over frames with an estimate; a frame is under {SIZE_BOUND_MM:g} mm when both are
  strictly below it (frames without an estimate are not).
- Track loss: index of the first frame of the first run of {LOSS_MIN_FRAMES} consecutive
  present frames with CLE > {LOSS_THRESHOLD_PX:g} px or no prediction; None if no such run.
- Lock range: the largest true range among the in-lock frames (CLE <= {LOSS_THRESHOLD_PX:g} px)
  before the track loss (all frames when there is none); on a receding flight the range
  at which the lock was lost.
- FPS: frames timed / total time (OTB); GOT-10k's mean of per-frame rates would weigh
  fast frames more.
- Time on target (counter-UAS; a project choice): over every scored frame, absent ones
  included, "in view" = fraction with the target present and "on target" = fraction with
  the target present and a prediction within CLE <= {LOSS_THRESHOLD_PX:g} px of it.
"""


BOX_CONVENTIONS = ("rotated", "axis-aligned")
"""How boxes are compared: ``rotated`` (the boxes as they are; the default) or
``axis-aligned`` (every box replaced by its axis-aligned bounding rectangle and a
predicted centre by that rectangle's centre: what the OTB and GOT-10k toolkits score
from their ``x,y,w,h`` files)."""


def axis_aligned(corners) -> np.ndarray:
    """The axis-aligned bounding rectangles (..., 4, 2) [px] of boxes (..., 4, 2):
    corners (x0, y0), (x1, y0), (x1, y1), (x0, y1); NaN where a corner is not finite."""
    k = _as_boxes(corners, "corners")
    lo, hi = k.min(axis=-2), k.max(axis=-2)
    out = np.stack([lo, np.stack([hi[..., 0], lo[..., 1]], -1), hi,
                    np.stack([lo[..., 0], hi[..., 1]], -1)], axis=-2)
    out[~np.isfinite(k).all(axis=(-2, -1))] = np.nan
    return out


def check_box_convention(name: str) -> str:
    """``name`` if it is one of :data:`BOX_CONVENTIONS`, else ValueError."""
    if name not in BOX_CONVENTIONS:
        raise ValueError(f"boxes: must be one of {', '.join(BOX_CONVENTIONS)}, got {name!r}")
    return name


def _as_points(a, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2), got {a.shape}")
    return a


def _as_boxes(a, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim < 2 or a.shape[-2:] != (4, 2):
        raise ValueError(f"{name} must have shape (..., 4, 2), got {a.shape}")
    return a


def _same_length(**arrays) -> int:
    lengths = {name: len(a) for name, a in arrays.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"arrays must have one length per frame, got {lengths}")
    return next(iter(lengths.values()))


def center_location_error(pred_xy, true_xy, *, present=None) -> np.ndarray:
    """Centre location error per frame.

    Parameters
    ----------
    pred_xy, true_xy : (N, 2) array_like, px
        Predicted and true centres (x, y); NaN in ``pred_xy`` for "no prediction".
    present : (N,) array_like of bool, optional
        Frames where the target is present (or another selection); the error is NaN on
        the others. Default: every frame.

    Returns
    -------
    (N,) ndarray, px
        ``sqrt((x - x_gt)^2 + (y - y_gt)^2)``, NaN where there is no prediction or the
        frame is not in ``present``.
    """
    pred, true = _as_points(pred_xy, "pred_xy"), _as_points(true_xy, "true_xy")
    _same_length(pred_xy=pred, true_xy=true)
    if present is not None:
        present = np.asarray(present, dtype=bool)
        _same_length(pred_xy=pred, present=present)
        true = np.where(present[:, None], true, np.nan)
    return np.hypot(*(pred - true).T)


def corner_error(pred, true) -> float:
    """Mean distance [px] between the corners of two rectangles (4, 2), corners matched by
    the best of the 8 cyclic orders and windings (a rectangle's corner order is arbitrary);
    NaN when either is not finite."""
    p, t = np.asarray(pred, float), np.asarray(true, float)
    if p.shape != (4, 2) or t.shape != (4, 2) or not (np.isfinite(p).all() and np.isfinite(t).all()):
        return math.nan
    best = math.inf
    for q in (p, p[::-1]):
        for s in range(4):
            best = min(best, float(np.mean(np.hypot(*(np.roll(q, s, axis=0) - t).T))))
    return best


def precision_curve(cle_px, *, thresholds_px=PRECISION_THRESHOLDS_PX) -> np.ndarray:
    """OTB precision curve: fraction of frames with CLE <= t.

    NaN CLE (no prediction) counts as a failure at every threshold. Over zero frames
    the fractions are NaN.

    Parameters
    ----------
    cle_px : (N,) array_like, px
    thresholds_px : (T,) array_like, px, default 0..10 px in 0.5 px steps

    Returns
    -------
    (T,) ndarray in [0, 1]
    """
    cle = np.asarray(cle_px, dtype=float).ravel()
    t = np.asarray(thresholds_px, dtype=float).ravel()
    if cle.size == 0:
        return np.full(t.shape, np.nan)
    hit = np.where(np.isnan(cle), np.inf, cle)[:, None] <= t[None, :]
    return hit.mean(axis=0)


def normalized_center_error(pred_xy, true_corners_px) -> np.ndarray:
    """Centre error normalised by the true box size (TrackingNet), per frame.

    TrackingNet divides the x and y errors by the width and height of the
    axis-aligned true box. For a rotated box the error is expressed in the box's axes,
    ``u`` along corner 0 -> 1 (side a) and ``v`` along corner 1 -> 2 (side b):
    ``e_n = sqrt((e.u / a)^2 + (e.v / b)^2)``; for an axis-aligned box listed from the
    top-left corner this is exactly TrackingNet's.

    Parameters
    ----------
    pred_xy : (N, 2) array_like, px, NaN for no prediction
    true_corners_px : (N, 4, 2) array_like, px

    Returns
    -------
    (N,) ndarray, dimensionless; NaN where there is no prediction.
    """
    pred = _as_points(pred_xy, "pred_xy")
    corners = _as_boxes(true_corners_px, "true_corners_px")
    if corners.ndim != 3:
        raise ValueError(f"true_corners_px must have shape (N, 4, 2), got {corners.shape}")
    _same_length(pred_xy=pred, true_corners_px=corners)
    side_a = corners[:, 1] - corners[:, 0]
    side_b = corners[:, 2] - corners[:, 1]
    a, b = np.linalg.norm(side_a, axis=1), np.linalg.norm(side_b, axis=1)
    if np.any(a == 0) or np.any(b == 0):
        bad = np.flatnonzero((a == 0) | (b == 0)).tolist()
        raise ValueError(f"true boxes have a zero-length side in frames {bad}")
    e = pred - corners.mean(axis=1)
    e_u = np.einsum("ij,ij->i", e, side_a) / a  # e . u
    e_v = np.einsum("ij,ij->i", e, side_b) / b  # e . v
    return np.hypot(e_u / a, e_v / b)


def rotated_iou(corners_a, corners_b) -> np.ndarray:
    """IoU of rotated boxes by exact polygon intersection (shapely).

    Each box is the convex hull of its four corners, so corner order does not matter
    and a rotated rectangle is represented exactly. IoU = area(A n B) / area(A u B),
    0 where the union has zero area.

    Parameters
    ----------
    corners_a, corners_b : (..., 4, 2) array_like, px, same shape

    Returns
    -------
    (...) ndarray in [0, 1]; NaN where either box has a non-finite coordinate.
    """
    a, b = _as_boxes(corners_a, "corners_a"), _as_boxes(corners_b, "corners_b")
    if a.shape != b.shape:
        raise ValueError(f"corner arrays must have the same shape, got {a.shape} and {b.shape}")
    out = np.full(a.shape[:-2], np.nan)
    ok = np.isfinite(a).all(axis=(-2, -1)) & np.isfinite(b).all(axis=(-2, -1))
    poly_a = shapely.convex_hull(shapely.multipoints(a[ok]))
    poly_b = shapely.convex_hull(shapely.multipoints(b[ok]))
    area_a, area_b = shapely.area(poly_a), shapely.area(poly_b)
    inter = shapely.area(shapely.intersection(poly_a, poly_b))
    union = area_a + area_b - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = np.where(union > 0, inter / union, 0.0)
    out[ok] = np.clip(iou, 0.0, 1.0)
    return out


def success_curve(iou, *, thresholds=SUCCESS_THRESHOLDS) -> np.ndarray:
    """OTB success curve: fraction of frames with IoU > t (NaN IoU counts as 0).

    Returns (T,) in [0, 1]; its mean over the default 21 thresholds is the OTB AUC.
    """
    iou = np.nan_to_num(np.asarray(iou, dtype=float).ravel(), nan=0.0)
    t = np.asarray(thresholds, dtype=float).ravel()
    if iou.size == 0:
        return np.full(t.shape, np.nan)
    return (iou[:, None] > t[None, :]).mean(axis=0)


def size_error_mm(pred_size_m, true_size_m) -> np.ndarray:
    """Absolute size error ``|W_est - W_true|``, ``|H_est - H_true|`` in mm.

    Parameters
    ----------
    pred_size_m : (N, 2) array_like, m, NaN where no estimate
    true_size_m : (2,) or (N, 2) array_like, m (body or deployed size)

    Returns
    -------
    (N, 2) ndarray, mm; NaN where no estimate.
    """
    pred = _as_points(pred_size_m, "pred_size_m")
    true = np.asarray(true_size_m, dtype=float)
    if true.shape not in {(2,), pred.shape}:
        raise ValueError(f"true_size_m must have shape (2,) or {pred.shape}, got {true.shape}")
    return 1e3 * np.abs(pred - true)


def fraction_size_under(err_mm, bound_mm: float = SIZE_BOUND_MM) -> float:
    """Fraction of frames whose W and H errors are both strictly below ``bound_mm``.

    A frame without an estimate (NaN) is not under the bound. NaN over zero frames.
    """
    err = np.asarray(err_mm, dtype=float)
    if err.ndim != 2 or err.shape[1] != 2:
        raise ValueError(f"err_mm must have shape (N, 2), got {err.shape}")
    if len(err) == 0:
        return float("nan")
    return float(np.mean(np.all(np.nan_to_num(err, nan=np.inf) < bound_mm, axis=1)))


def track_loss_frame(cle_px, *, threshold_px: float = LOSS_THRESHOLD_PX,
                     k: int = LOSS_MIN_FRAMES) -> int | None:
    """First frame of the first run of ``k`` consecutive frames with CLE > threshold.

    A frame without a prediction (NaN CLE) counts as above the threshold.

    Returns
    -------
    int or None
        Index into ``cle_px`` of the run's first frame, None if there is no such run.
    """
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    cle = np.asarray(cle_px, dtype=float).ravel()
    above = np.isnan(cle) | (cle > threshold_px)
    run = 0
    for i, is_above in enumerate(above):
        run = run + 1 if is_above else 0
        if run == k:
            return i - k + 1
    return None


def lock_range_m(cle_px, range_m, *, threshold_px: float = LOSS_THRESHOLD_PX,
                 k: int = LOSS_MIN_FRAMES) -> float:
    """Farthest true range at which the tracker was on target before it lost lock [m].

    Parameters
    ----------
    cle_px : (N,) centre location error [px] of the present frames, NaN without a
        prediction.
    range_m : (N,) true range of the same frames [m].

    The frames before :func:`track_loss_frame` (all of them when the lock is never lost)
    whose CLE is at most ``threshold_px`` are "in lock"; the result is the largest true
    range among them, NaN when there is none. On a receding flight this is the range
    at which the lock was lost; on a flight at constant range it is that range.
    """
    cle = np.asarray(cle_px, dtype=float).ravel()
    rng = np.asarray(range_m, dtype=float).ravel()
    if cle.shape != rng.shape:
        raise ValueError(f"cle_px and range_m must have the same length, got {cle.size} and {rng.size}")
    loss = track_loss_frame(cle, threshold_px=threshold_px, k=k)
    end = len(cle) if loss is None else loss
    ok = (cle[:end] <= threshold_px) & np.isfinite(rng[:end])
    return float(np.max(rng[:end][ok])) if ok.any() else float("nan")


def state_accuracy(iou, reported, present) -> float:
    """Anti-UAV state accuracy (Jiang et al. 2021), without the later penalty term.

    ``SA = mean_t [ IoU_t * present_t + (1 - reported_t) * (1 - present_t) ]``: a present
    frame scores its IoU (0 when the tracker reports no target; NaN IoU counts as 0), an
    absent frame scores 1 when the tracker reports no target and 0 otherwise.

    Parameters
    ----------
    iou : (N,) array_like; ignored on absent frames
    reported : (N,) bool, the tracker reports a target
    present : (N,) bool, the target is present (see :data:`ABSENT_FRAME_RULE`)
    """
    iou = np.nan_to_num(np.asarray(iou, dtype=float).ravel(), nan=0.0)
    reported = np.asarray(reported, dtype=bool).ravel()
    present = np.asarray(present, dtype=bool).ravel()
    n = _same_length(iou=iou, reported=reported, present=present)
    if n == 0:
        return float("nan")
    score = np.where(present, np.where(reported, iou, 0.0), np.where(reported, 0.0, 1.0))
    return float(score.mean())


def frames_per_second(frame_time_s) -> float:
    """Frames per second: number of timed frames / total time (OTB). NaN times are skipped."""
    t = np.asarray(frame_time_s, dtype=float).ravel()
    t = t[~np.isnan(t)]
    if np.any(t < 0):
        raise ValueError(f"frame times must be >= 0 s, got minimum {t.min()}")
    total = t.sum()
    if total <= 0:
        raise ValueError(f"total frame time must be > 0 s, got {total} s over {t.size} frames")
    return float(t.size / total)


def summarise(*, pred_center_px, pred_corners_px, pred_size_m, lost, true_center_px,
              true_corners_px, size_body_m, size_deployed_m, present, frame_time_s,
              loss_threshold_px: float = LOSS_THRESHOLD_PX,
              loss_min_frames: int = LOSS_MIN_FRAMES) -> dict[str, float | int | None]:
    """Headline numbers of one (tracker, sequence) result as a flat dict.

    Parameters
    ----------
    pred_center_px : (N, 2), px, NaN where no prediction
    pred_corners_px : (N, 4, 2), px, NaN where no box
    pred_size_m : (N, 2), m (W, H), NaN where no estimate
    lost : (N,) bool, the tracker flagged the frame lost (= reports no target)
    true_center_px : (N, 2), px; true_corners_px : (N, 4, 2), px; both finite where present
    size_body_m, size_deployed_m : (2,) or (N, 2), m (W, H)
    present : (N,) bool, see :data:`ABSENT_FRAME_RULE`
    frame_time_s : (N,), s, tracker time per frame

    Returns
    -------
    dict
        ``n_frames, n_present, n_reported, cle_mean_px, cle_median_px, precision_2px,
        norm_precision_auc, success_auc, average_overlap, success_rate_50,
        size_err_{w,h}_{body,deployed}_mm, size_err_{body,deployed}_mm (the mean of the
        W and H errors), size_under_25mm_{body,deployed},
        track_loss_frame, state_accuracy, fps, in_view_fraction, on_target_fraction``.
        The last two are over all N frames (time on target, :data:`RULES`); the loss
        threshold is their CLE bound. Fractions over zero present frames and
        means over zero predictions are NaN. ``track_loss_frame`` indexes the full
        sequence. The rules are in :data:`RULES`.
    """
    pred_c = _as_points(pred_center_px, "pred_center_px")
    true_c = _as_points(true_center_px, "true_center_px")
    pred_k = _as_boxes(pred_corners_px, "pred_corners_px")
    true_k = _as_boxes(true_corners_px, "true_corners_px")
    pred_s = _as_points(pred_size_m, "pred_size_m")
    lost = np.asarray(lost, dtype=bool).ravel()
    present = np.asarray(present, dtype=bool).ravel()
    times = np.asarray(frame_time_s, dtype=float).ravel()
    n = _same_length(pred_center_px=pred_c, pred_corners_px=pred_k, pred_size_m=pred_s,
                     lost=lost, true_center_px=true_c, true_corners_px=true_k,
                     present=present, frame_time_s=times)
    bad = np.flatnonzero(present & ~(np.isfinite(true_c).all(axis=1)
                                     & np.isfinite(true_k).all(axis=(1, 2))))
    if bad.size:
        raise ValueError(f"truth centre/corners must be finite on present frames, "
                         f"not in frames {bad.tolist()}")

    reported = ~lost & np.isfinite(pred_c).all(axis=1)
    no_pred = ~reported
    pred_c = np.where(no_pred[:, None], np.nan, pred_c)
    pred_k = np.where(no_pred[:, None, None], np.nan, pred_k)
    pred_s = np.where(no_pred[:, None], np.nan, pred_s)

    iou = np.zeros(n)
    iou[present] = np.nan_to_num(rotated_iou(pred_k[present], true_k[present]), nan=0.0)
    p = present
    cle = center_location_error(pred_c[p], true_c[p])
    has_cle = ~np.isnan(cle)
    out: dict[str, float | int | None] = {
        "n_frames": n,
        "n_present": int(p.sum()),
        "n_reported": int(reported.sum()),
        "cle_mean_px": float(np.mean(cle[has_cle])) if has_cle.any() else float("nan"),
        "cle_median_px": float(np.median(cle[has_cle])) if has_cle.any() else float("nan"),
        "precision_2px": float(precision_curve(cle, thresholds_px=[PRECISION_BOUND_PX])[0]),
        "norm_precision_auc": float(np.mean(precision_curve(
            normalized_center_error(pred_c[p], true_k[p]),
            thresholds_px=NORM_PRECISION_THRESHOLDS))),
        "success_auc": float(np.mean(success_curve(iou[p]))),
        "average_overlap": float(np.mean(iou[p])) if p.any() else float("nan"),
        "success_rate_50": float(success_curve(iou[p], thresholds=[0.5])[0]),
    }
    for label, true_size in (("body", size_body_m), ("deployed", size_deployed_m)):
        true_size = np.asarray(true_size, dtype=float)
        err = size_error_mm(pred_s, true_size)[p]
        has = ~np.isnan(err).any(axis=1)
        for j, axis in enumerate("wh"):
            out[f"size_err_{axis}_{label}_mm"] = (
                float(np.mean(err[has, j])) if has.any() else float("nan"))
        out[f"size_err_{label}_mm"] = (float(np.mean(err[has])) if has.any() else float("nan"))
        out[f"size_under_25mm_{label}"] = fraction_size_under(err, SIZE_BOUND_MM)
    loss = track_loss_frame(cle, threshold_px=loss_threshold_px, k=loss_min_frames)
    out["track_loss_frame"] = None if loss is None else int(np.flatnonzero(p)[loss])
    out["state_accuracy"] = state_accuracy(iou, reported, present)
    out["fps"] = frames_per_second(times)
    on = np.zeros(n, bool)
    on[p] = np.nan_to_num(cle, nan=np.inf) <= loss_threshold_px
    out["in_view_fraction"] = float(p.mean()) if n else float("nan")
    out["on_target_fraction"] = float(on.mean()) if n else float("nan")
    return out
