"""Per-frame attributes of a sequence, from the truth in its store; the leaderboard breaks
its scores down by them (present scored frames only).

``range``     true range: < 150 m, 150-700 m, 700-1200 m, >= 1200 m (the paper loses
              the drone beyond 1.2 km, Sec. 4.4).
``speed``     apparent centre motion |c_t - c_(t-1)| [px/frame]: slow < 0.5, moderate
              0.5-2, fast >= 2 (frame 0 and frames after a gap use the next frame).
``attitude``  apparent attitude change of the true box from the previous frame, per
              second of sequence time: "turning" when its long axis rotates at
              >= 10 deg/s or its aspect ratio changes at >= 50 %/s (|d ln(aspect)/dt|
              >= 0.5 /s; a yaw seen from the side changes the silhouette's width, not
              its angle), else "steady". The rotation is left out when the box is
              nearly square (aspect < 1.15: its axis is arbitrary).
``edge``      near the FOV edge: the true centre within 8 px of the image border
              (the border is at -0.5 and N - 0.5), else interior.
``sbr``       signal-to-background ratio on the target pixels: sum of expected signal
              photoelectrons per pulse over the pixels the target covers divided by the
              expected background + dark events per gate over the same pixels: low < 1,
              medium 1-10, high >= 10.
"""
from __future__ import annotations

import math

import numpy as np

RANGE_BANDS_M = ((0.0, 150.0, "<150 m"), (150.0, 700.0, "150-700 m"), (700.0, 1200.0, "700-1200 m"),
                 (1200.0, math.inf, ">=1200 m"))
SPEED_BANDS_PX = ((0.0, 0.5, "slow <0.5 px/f"), (0.5, 2.0, "moderate 0.5-2 px/f"),
                  (2.0, math.inf, "fast >=2 px/f"))
ATTITUDE_RATE_DEG_S = 10.0
ATTITUDE_ASPECT_RATE_PER_S = 0.5
ATTITUDE_MIN_ASPECT = 1.15
ATTITUDE_LABELS = ("steady", f"turning >={ATTITUDE_RATE_DEG_S:g} deg/s or >="
                   f"{100 * ATTITUDE_ASPECT_RATE_PER_S:g} %/s aspect")
EDGE_MARGIN_PX = 8.0
SBR_BANDS = ((0.0, 1.0, "low <1"), (1.0, 10.0, "medium 1-10"), (10.0, math.inf, "high >=10"))
ATTRIBUTES = {
    "range": ("true range", RANGE_BANDS_M),
    "speed": ("apparent speed", SPEED_BANDS_PX),
    "attitude": ("attitude change", None),
    "edge": ("near the FOV edge", None),
    "sbr": ("signal-to-background", SBR_BANDS),
}


def _bands(values: np.ndarray, bands) -> np.ndarray:
    out = np.full(values.shape, "", dtype=object)
    for lo, hi, label in bands:
        out[(values >= lo) & (values < hi)] = label
    return out


def _long_axis_angle_deg(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angle of the longer side (mod 180 deg) and aspect ratio of each (4, 2) box."""
    s01 = corners[:, 1] - corners[:, 0]
    s12 = corners[:, 2] - corners[:, 1]
    l01, l12 = np.hypot(*s01.T), np.hypot(*s12.T)
    side = np.where((l01 >= l12)[:, None], s01, s12)
    ang = np.degrees(np.arctan2(side[:, 1], side[:, 0])) % 180.0
    with np.errstate(invalid="ignore", divide="ignore"):
        aspect = np.maximum(l01, l12) / np.minimum(l01, l12)
    return ang, aspect


def _backward_change(values: np.ndarray, ok: np.ndarray, diff) -> np.ndarray:
    """Per-frame change from the previous frame (next frame where the previous is unusable)."""
    n = len(values)
    out = np.full(n, np.nan)
    for i in range(n):
        if not ok[i]:
            continue
        if i > 0 and ok[i - 1]:
            out[i] = diff(values[i], values[i - 1])
        elif i + 1 < n and ok[i + 1]:
            out[i] = diff(values[i + 1], values[i])
    return out


def frame_attributes(*, center_px, corners_px, true_range_m, coverage, signal_photons,
                     background_pe, present, time_s=None) -> dict[str, np.ndarray]:
    """Attribute label of every frame (see the module docstring for the definitions).

    Parameters
    ----------
    center_px : (N, 2) px; corners_px : (N, 4, 2) px; true_range_m : (N,) m
    coverage, signal_photons, background_pe : (N, H, W)
    present : (N,) bool
    time_s : (N,) s, frame times (default: 1 s apart, i.e. rates per frame)

    Returns
    -------
    dict
        ``range``, ``speed``, ``attitude``, ``edge``, ``sbr``: (N,) object arrays of
        labels, ``""`` where the attribute is undefined (absent frames always).
        Also the underlying numbers: ``range_m``, ``speed_px`` [px/frame],
        ``rotation_deg_s``, ``aspect_rate_per_s``, ``edge_dist_px`` and ``sbr_value``
        (N,) float, NaN where undefined.
    """
    c = np.asarray(center_px, float)
    k = np.asarray(corners_px, float)
    present = np.asarray(present, bool)
    cov = np.asarray(coverage)
    h, w = cov.shape[1:3]
    rng = np.where(present, np.asarray(true_range_m, float), np.nan)
    ok_c = present & np.isfinite(c).all(axis=1)
    speed = _backward_change(c, ok_c, lambda a, b: float(np.hypot(*(a - b))))
    n = len(c)
    t = np.arange(n, dtype=float) if time_s is None else np.asarray(time_s, float)
    dt = _backward_change(t, np.isfinite(t), lambda a, b: a - b)
    dt = np.where(dt > 0, dt, np.nan)
    ang, aspect = _long_axis_angle_deg(np.where(np.isfinite(k), k, 0.0))
    ok_box = present & np.isfinite(k).all(axis=(1, 2)) & np.isfinite(aspect)
    ok_a = ok_box & (aspect >= ATTITUDE_MIN_ASPECT)
    with np.errstate(invalid="ignore", divide="ignore"):
        rot = _backward_change(ang, ok_a, lambda a, b: abs((a - b + 90.0) % 180.0 - 90.0)) / dt
        asp = _backward_change(np.log(np.where(ok_box, aspect, 1.0)), ok_box,
                               lambda a, b: abs(a - b)) / dt
    turning = (rot >= ATTITUDE_RATE_DEG_S) | (asp >= ATTITUDE_ASPECT_RATE_PER_S)
    attitude = np.full(n, "", dtype=object)
    attitude[np.isfinite(asp) | np.isfinite(rot)] = ATTITUDE_LABELS[0]
    attitude[turning] = ATTITUDE_LABELS[1]
    edge_d = np.min(np.stack([c[:, 0] + 0.5, w - 0.5 - c[:, 0], c[:, 1] + 0.5, h - 0.5 - c[:, 1]]), axis=0)
    edge_d = np.where(ok_c, edge_d, np.nan)
    mask = cov > 0
    sig = np.where(mask, np.asarray(signal_photons, float), 0.0).sum(axis=(1, 2))
    bg = np.where(mask, np.asarray(background_pe, float), 0.0).sum(axis=(1, 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        sbr = np.where(bg > 0, sig / bg, np.where(sig > 0, np.inf, np.nan))
    sbr = np.where(present & mask.any(axis=(1, 2)), sbr, np.nan)
    edge = np.full(len(c), "", dtype=object)
    edge[ok_c & (edge_d < EDGE_MARGIN_PX)] = f"near edge <{EDGE_MARGIN_PX:g} px"
    edge[ok_c & (edge_d >= EDGE_MARGIN_PX)] = "interior"
    return {
        "range": _bands(rng, RANGE_BANDS_M), "speed": _bands(speed, SPEED_BANDS_PX),
        "attitude": attitude, "edge": edge, "sbr": _bands(sbr, SBR_BANDS),
        "range_m": rng, "speed_px": speed, "rotation_deg_s": rot, "aspect_rate_per_s": asp,
        "edge_dist_px": edge_d, "sbr_value": sbr,
    }


def attribute_values(name: str) -> list[str]:
    """The labels of attribute ``name`` in display order."""
    bands = ATTRIBUTES[name][1]
    if name == "attitude":
        return list(ATTITUDE_LABELS)
    if bands is None:
        return [f"near edge <{EDGE_MARGIN_PX:g} px", "interior"]
    return [b[2] for b in bands]
