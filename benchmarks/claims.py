"""The paper's quantitative claims, measured on simulated sequences: ``claims.md`` and
``claims.json``.

Each :class:`Claim` holds what the paper says (``paper``: the only typed-in value, quoted
from Guo et al., Drones 2025), the criterion that decides whether the simulation agrees,
and a function that measures one number on one sequence. :func:`evaluate` runs that
function on every seed of the claim's scene and reports the mean with a 95 % percentile
bootstrap interval over seeds (:func:`benchmarks.stats.bootstrap_mean_ci`), the per-seed
values, whether the criterion holds on the mean, and, where it does not, a sentence
saying why, built from quantities measured on the same sequences.

Scenes: ``elf4_hover_100m`` (Secs. 4.1-4.3), ``elf4_fov_edge`` (Fig. 13),
``elf4_long_range`` (Sec. 4.4; ``elf4_recede_100m_1500m`` when the suite has no
``elf4_long_range``). A claim whose scene the suite lacks, or whose frames the sequences
do not reach (a short ``--frames`` run), is reported as not measured (``holds`` null).

Windows and definitions (project choices, in :data:`WINDOWS`)
------------------------------------------------------------
* Centre methods: frames 0-99 of level flight (Fig. 12), the truth is the simulator's
  projected centre (the paper's manual marks); a frame where a method finds nothing
  counts as a failure in fractions and is left out of means.
* Box fit error: mean distance between the improved Mean-Shift's corners and the true
  box's (``cv2.minAreaRect`` of the whole drone), corners matched in the best order
  (:func:`benchmarks.metrics.corner_error`), over the scored frames.
* Size error: ``|W_est - W_body|``, ``|H_est - H_body|`` with the store's projected
  fuselage size (the paper's 289.5 x 180 mm seen from the side).
* Long range: frames with the true range beyond 700 m; "detected" = a significant region
  of the intensity image (:func:`tracker.region.find_regions`, the tracker's test)
  touches the pixels the drone covers (dilated by one pixel).
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

import tracker as tracker_pkg
from sim.sequence import open_sequence
from sim.store import read_meta
from tracker.rectangle import rectangle_from_corners
from tracker.region import background, find_regions, target_region

from .analysis import (as_data, centre_errors, first_frame_box, in_view, loss_frame, return_budget,
                       tracker_result)
from .harness import jsonable, prediction_arrays
from .metrics import center_location_error, corner_error
from .paper import PAPER_ELF4_MM, PAPER_TABLE1
from .stats import bootstrap_mean_ci

__all__ = ["Claim", "CLAIMS", "WINDOWS", "evaluate", "write", "to_markdown"]

HOVER = "elf4_hover_100m"
FOV_EDGE = "elf4_fov_edge"
LONG = ("elf4_long_range", "elf4_recede_100m_1500m")
TRACKER = "improved-meanshift"

WINDOWS = {
    "centres_frames": (0, 100),       # Fig. 12/14: 100 frames of level flight
    "fov_edge_frames": (40, 61),      # Fig. 13
    "long_range_from_m": 700.0,       # Sec. 4.4: single-pixel images beyond 700 m
    "loss_range_m": 1200.0,           # Sec. 4.4: track lost beyond 1.2 km
    "few_frames": 10,                 # "within a few frames": lost 0..10 frames after 1.2 km
}


# ------------------------------------------------------------------------- claims

@dataclass(frozen=True)
class Claim:
    """One claim of the paper.

    ``measure(ctx) -> float`` measures it on one sequence (``ctx`` a :class:`_Seq`, its
    cached per-sequence quantities); ``holds(mean) -> bool`` is the criterion on the mean
    over seeds; ``why(agg) -> str`` explains a claim that does not hold, from ``agg``
    (the claim's measured values and the sequences' diagnostics).
    """

    id: str
    statement: str
    source: str
    paper: str
    criterion: str
    unit: str
    scenes: tuple[str, ...]
    measure: Callable
    holds: Callable[[float], bool]
    why: Callable = field(default=lambda agg: "")


CLAIMS: list[Claim] = []


PROFILE = "paper_profile/"
"""Scenes of the paper profile (scenes/paper_profile/, docs/paper_profile.md): each claim also
measures on its scene's profile variant, the same experiment at the calibrated settings."""

FAST = "_fast"
"""Suffix of a profile scene's reduced variant (``paper_profile/elf4_long_range_fast``: the
same per-frame physics, the flight at 4x the speed; docs/paper_profile.md): it stands for
the same paper scene. Claims counted in frames count its frames (4x the range per frame)."""


def profile_variants(scene: str) -> tuple[str, ...]:
    """The profile scenes that stand for paper scene ``scene``: the profile scene and its
    reduced variant."""
    return (PROFILE + scene, PROFILE + scene + FAST)


def _base_scene(scene: str) -> str:
    """The paper scene a (profile) scene name stands for."""
    if scene.startswith(PROFILE):
        return scene.removeprefix(PROFILE).removesuffix(FAST)
    return scene


def _claim(**kw):
    def deco(fn):
        scenes = (kw["scenes"],) if isinstance(kw["scenes"], str) else tuple(kw["scenes"])
        kw["scenes"] = scenes + tuple(v for s in scenes for v in profile_variants(s))
        CLAIMS.append(Claim(measure=fn, **kw))
        return fn
    return deco


class _Seq:
    """Per-sequence quantities, computed once and shared by the claims of a scene."""

    def __init__(self, data, results):
        self.data = data
        self.results = results
        self._cache: dict = {}

    def get(self, key, fn):
        if key not in self._cache:
            self._cache[key] = fn()
        return self._cache[key]

    # -- centre methods ---------------------------------------------------------------
    def centre_errors(self, window):
        def run():
            idx = np.arange(*window)
            idx = idx[idx < self.data.n_frames]
            idx = idx[self.data.present[idx]]
            if idx.size == 0:
                return None
            return centre_errors(self.data, idx)
        return self.get(("centres", window), run)

    # -- tracker ----------------------------------------------------------------------
    def track(self):
        def run():
            rec = tracker_result(self.data, TRACKER, self.results)
            pr = prediction_arrays(rec)
            d = self.data
            scored = np.zeros(d.n_frames, bool)
            scored[int(rec["scored_from"]):] = True
            rep = ~pr["lost"] & np.isfinite(pr["center_px"]).all(axis=1)
            return {"rec": rec, "pred": pr, "scored": scored & d.present, "reported": rep}
        return self.get("track", run)

    def first_box(self):
        return self.get("first_box", lambda: first_frame_box(self.data))

    # -- long range -------------------------------------------------------------------
    def ranges(self):
        return self.get("ranges", lambda: np.array([f.truth.range_m for f in self.data.frames], float))

    def in_view(self):
        return self.get("in_view", lambda: in_view(self.data))

    def long_frames(self):
        """Frames with the drone in view beyond 700 m (also those the simulator flags absent
        for returning less than one photoelectron: the paper's claims are about them)."""
        r = self.ranges()
        return np.flatnonzero(self.in_view() & (r > WINDOWS["long_range_from_m"]))

    def detection(self):
        """Per long-range frame: detected (bool), region pixels at the target, budget."""
        import cv2

        def run():
            idx = self.long_frames()
            det = np.zeros(idx.size, bool)
            npx = np.zeros(idx.size)
            budgets = []
            kernel = np.ones((3, 3), np.uint8)
            for j, i in enumerate(idx):
                f = self.data.frames[i]
                near = cv2.dilate((np.asarray(f.truth.coverage) > 0).astype(np.uint8), kernel) > 0
                for reg in find_regions(f.intensity):
                    if (reg.mask & near).any():
                        det[j] = True
                        npx[j] = reg.n_pixels
                        break
                budgets.append(return_budget(f, f.pulses))
            return {"frames": idx, "detected": det, "pixels": npx, "budgets": budgets}
        return self.get("detection", run)


def _frac(x) -> float:
    return float(np.mean(x)) if np.size(x) else math.nan


def _mean(x) -> float:
    """Mean of the finite values, NaN when there are none."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else math.nan


def _fmt(v, unit="") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    a = abs(v)
    s = f"{v:.3g}" if a < 100 else f"{v:.0f}"
    return f"{s} {unit}".strip() if unit not in ("", "fraction") else s


# --- Sec. 4.1 / Figs. 12, 14: centre fitting ------------------------------------------

def _why_generic(agg):
    return (f"measured {_fmt(agg['mean'], agg['unit'])} on the simulated sequences, "
            f"against the criterion {agg['criterion']}")


@_claim(id="centre_wc_below_2px", scenes=HOVER, source="Sec. 4.1, Fig. 14",
        statement="The weighted-centroid centre error stays below 2 px in most frames.",
        paper="below 2 px in most frames (100 frames of level flight)",
        criterion="fraction of frames with CLE < 2 px > 0.5", unit="fraction",
        holds=lambda m: m > 0.5, why=_why_generic)
def _centre_wc(ctx):
    e = ctx.centre_errors(WINDOWS["centres_frames"])
    return math.nan if e is None else _frac(np.nan_to_num(e["weighted-centroid"], nan=np.inf) < 2.0)


def _why_beats(other, key):
    def why(agg):
        d = agg["diag"]
        return (f"the {other}'s mean error is {d.get('cle_' + key, math.nan):.2f} px against "
                f"{d.get('cle_weighted-centroid', math.nan):.2f} px for the weighted centroid: the "
                f"Gm-APD fires at most once per pulse, the drone's pixels fire in "
                f"{d.get('fire_target', math.nan):.0%} of the pulses (background "
                f"{d.get('fire_background', math.nan):.0%}) and the intensity varies by only "
                f"{d.get('cv_target', math.nan):.0%} (std/mean) over the target region, so weighting "
                f"by it moves the centre little")
    return why


@_claim(id="wc_beats_max_value", scenes=HOVER, source="Sec. 4.1, Fig. 14",
        statement="The weighted centroid locates the centre better than the maximum value.",
        paper="weighted centroid more accurate and stable than the maximum value (Fig. 14)",
        criterion="mean CLE(maximum value) - mean CLE(weighted centroid) > 0 px", unit="px",
        holds=lambda m: m > 0, why=_why_beats("maximum value", "max-value"))
def _wc_vs_max(ctx):
    e = ctx.centre_errors(WINDOWS["centres_frames"])
    if e is None:
        return math.nan
    return _mean(e["max-value"]) - _mean(e["weighted-centroid"])


@_claim(id="wc_beats_centroid", scenes=HOVER, source="Sec. 4.1, Fig. 14",
        statement="The weighted centroid locates the centre better than the (unweighted) centroid.",
        paper="weighted centroid more accurate than the centroid (Fig. 14)",
        criterion="mean CLE(centroid) - mean CLE(weighted centroid) > 0 px", unit="px",
        holds=lambda m: m > 0, why=_why_beats("centroid", "centroid"))
def _wc_vs_centroid(ctx):
    e = ctx.centre_errors(WINDOWS["centres_frames"])
    if e is None:
        return math.nan
    return _mean(e["centroid"]) - _mean(e["weighted-centroid"])


def _fov_fail(ctx, method):
    e = ctx.centre_errors(WINDOWS["fov_edge_frames"])
    if e is None:
        return math.nan
    fail = lambda m: _frac(~(np.nan_to_num(e[m], nan=np.inf) <= 2.0))  # noqa: E731
    return fail(method) - fail("weighted-centroid")


def _why_fov(name, key):
    def why(agg):
        d = agg["diag"]
        out = (f"in frames 40-60 the {name} fails (error > 2 px or no circle) in "
               f"{d.get('fail_' + key, math.nan):.0%} of the frames, the weighted centroid in "
               f"{d.get('fail_weighted-centroid', math.nan):.0%}")
        if key == "edge-circle":
            out += (": this project's edge circle fits only the Canny points next to the target "
                    "region (tracker/centers.py), not the edges of the whole noisy image")
        return out
    return why


@_claim(id="hough_deviates_at_fov_edge", scenes=FOV_EDGE, source="Sec. 4.1, Fig. 13",
        statement="Near the edge of the field of view (frames 40-60) the Hough circle deviates significantly.",
        paper="significant deviation of the Hough-transform centre in frames 40-60",
        criterion="fraction of frames 40-60 with CLE > 2 px or no fit, minus that of the "
                  "weighted centroid, > 0", unit="fraction", holds=lambda m: m > 0,
        why=_why_fov("Hough circle", "hough-circle"))
def _hough_fov(ctx):
    return _fov_fail(ctx, "hough-circle")


@_claim(id="edge_circle_deviates_at_fov_edge", scenes=FOV_EDGE, source="Sec. 4.1, Fig. 13",
        statement="Near the edge of the field of view (frames 40-60) the edge circle fit deviates significantly.",
        paper="significant deviation of the edge-circle centre in frames 40-60",
        criterion="fraction of frames 40-60 with CLE > 2 px or no fit, minus that of the "
                  "weighted centroid, > 0", unit="fraction", holds=lambda m: m > 0,
        why=_why_fov("edge circle fit", "edge-circle"))
def _edge_fov(ctx):
    return _fov_fail(ctx, "edge-circle")


# --- Sec. 4.3: tracking, box and size ----------------------------------------------------

@_claim(id="tracking_centre_below_2px", scenes=HOVER, source="Sec. 4.3",
        statement="The improved Mean-Shift tracks the centre within 2 px.",
        paper="tracking confidence interval below 2 px",
        criterion="mean CLE < 2 px over the scored frames", unit="px", holds=lambda m: m < 2.0,
        why=_why_generic)
def _track_cle(ctx):
    t = ctx.track()
    e = center_location_error(t["pred"]["center_px"], ctx.data.center_px, present=ctx.data.present)
    e = e[t["scored"] & t["reported"]]
    return float(np.mean(e)) if e.size else math.nan


def _why_track_all(agg):
    d = agg["diag"]
    out = (f"the improved Mean-Shift follows the drone in {agg['mean']:.0%} of the frames; it "
           f"reports no target in {d.get('miss_fraction', math.nan):.0%}, the first from frame "
           f"{d.get('first_miss_frame', 'n/a')} (R = {d.get('first_miss_range_m', math.nan):.0f} m) on")
    if "miss_peak" in d:
        out += (f"; in those frames the drone's brightest pixel is a median {d['miss_peak']:.0f} "
                f"detections against a background of {d['miss_background']:.0f}: "
                f"{d['miss_sigma_binomial']:.1f} sigma of the Gm-APD's binomial noise "
                f"sqrt(M p (1 - p)) = {d['miss_noise_binomial']:.1f}, and "
                f"{d['miss_sigma_poisson']:.1f} sigma of the Poisson floor sqrt(b) = "
                f"{d['miss_noise_poisson']:.1f} that tracker/region.py puts on count images, while its "
                f"whole-frame significance test asks {d['miss_sigma_needed']:.1f} sigma of one pixel "
                f"(or of a 3 x 3 sum): the drone has become too faint for the target-region test")
    return out


@_claim(id="tracks_every_frame", scenes=HOVER, source="Sec. 4.3, Fig. 17",
        statement="The improved Mean-Shift tracks the drone automatically through the whole flight.",
        paper="automatic tracking of the drone for 1250 consecutive frames within 100 m",
        criterion="fraction of scored frames with a report within 3 px of the truth >= 0.95",
        unit="fraction", holds=lambda m: m >= 0.95, why=_why_track_all)
def _track_all(ctx):
    t = ctx.track()
    if not t["scored"].any():
        return math.nan
    e = center_location_error(t["pred"]["center_px"], ctx.data.center_px, present=ctx.data.present)[t["scored"]]
    return _frac(np.nan_to_num(e, nan=np.inf) <= 3.0)


def _corner_errors(ctx):
    t = ctx.track()
    d = ctx.data
    idx = np.flatnonzero(t["scored"] & t["reported"])
    return np.array([corner_error(t["pred"]["corners_px"][i], d.corners_px[i]) for i in idx])


def _why_box(agg):
    d = agg["diag"]
    return (f"the fitted box's corners are {_fmt(agg['mean'], 'px')} from the true box's on "
            f"average: the true box is the minimum-area rectangle of the whole drone, propellers "
            f"included (median {d.get('true_w_px', math.nan):.1f} x {d.get('true_h_px', math.nan):.1f} px), "
            f"while the edges find the parts bright in the image (fitted box "
            f"{d.get('fit_w_px', math.nan):.1f} x {d.get('fit_h_px', math.nan):.1f} px), and the "
            f"PCA angle differs from the true box's by a median {d.get('angle_err_deg', math.nan):.1f} deg")


@_claim(id="box_fit_below_2px", scenes=HOVER, source="Sec. 4.3",
        statement="The rectangle is drawn within 2 px.",
        paper="rectangle drawing confidence interval below 2 px",
        criterion="mean corner distance to the true box < 2 px", unit="px",
        holds=lambda m: m < 2.0, why=_why_box)
def _box_fit(ctx):
    e = _corner_errors(ctx)
    e = e[np.isfinite(e)]
    return float(np.mean(e)) if e.size else math.nan


def _size_errors(ctx):
    t = ctx.track()
    d = ctx.data
    ok = t["scored"] & t["reported"] & np.isfinite(t["pred"]["size_m"]).all(axis=1)
    return 1e3 * np.abs(t["pred"]["size_m"][ok] - d.size_body_m[ok]), ok


def _why_size(axis):
    k = "w" if axis == "W" else "h"

    def why(agg):
        d = agg["diag"]
        w, dth = d.get("fit_w_px", math.nan), d.get("angle_err_deg", math.nan)
        fit, body = d.get("fit_" + k + "_px", math.nan), d.get("body_" + k + "_px", math.nan)
        out = (f"the {axis} estimate is off the fuselage by {_fmt(agg['mean'], 'mm')} on average: "
               f"one pixel is {d.get('pixel_mm', math.nan):.0f} mm at the sequence's median range, so "
               f"25 mm is {25.0 / d.get('pixel_mm', math.nan):.1f} px of extent; over the flight the "
               f"fitted box's {'width' if k == 'w' else 'height'} is a median {fit:.1f} px (frame-to-"
               f"frame spread {d.get('fit_' + k + '_std_px', math.nan):.1f} px) against {body:.1f} px "
               f"for the fuselage and {d.get('deployed_' + k + '_px', math.nan):.1f} px for the whole "
               f"drone with its propellers")
        if axis == "H" and fit > body:
            out += (f"; its PCA angle is off by a median {dth:.1f} deg, which adds about "
                    f"w sin(dtheta) = {w * math.sin(math.radians(dth)):.1f} px to the height of a "
                    f"{w:.0f} px long box")
        return out
    return why


def _size_error(j):
    def measure(ctx):
        e, _ = _size_errors(ctx)
        return float(np.mean(e[:, j])) if e.size else math.nan
    return measure


def _first_frame_size_error(j):
    def measure(ctx):
        b = ctx.first_box()
        if b is None or not np.isfinite(b["size_mm"]).all():
            return math.nan
        return float(abs(b["size_mm"][j] - b["body_mm"][j]))
    return measure


def _between(j):
    def measure(ctx):
        t = ctx.track()
        d = ctx.data
        ok = t["scored"] & t["reported"] & np.isfinite(t["pred"]["size_m"]).all(axis=1)
        if not ok.any():
            return math.nan
        s = t["pred"]["size_m"][ok, j]
        lo = np.minimum(d.size_body_m[ok, j], d.size_deployed_m[ok, j])
        hi = np.maximum(d.size_body_m[ok, j], d.size_deployed_m[ok, j])
        return _frac((s >= lo) & (s <= hi))
    return measure


def _why_first_size(axis):
    k = "w" if axis == "W" else "h"

    def why(agg):
        d = agg["diag"]
        fit, body, dep = (d.get(f"first_{x}_{k}_px", math.nan) for x in ("fit", "body", "deployed"))
        pix = d.get("first_pixel_mm", math.nan)
        return (f"on the first frame (one pixel = {pix:.1f} mm) the fitted box's "
                f"{'width' if k == 'w' else 'height'} is a median {fit:.2f} px over the seeds, "
                f"{fit - body:+.2f} px ({(fit - body) * pix:+.0f} mm) from the fuselage's {body:.2f} px "
                f"and {fit - dep:+.2f} px from the whole drone's {dep:.2f} px (propellers and landing "
                f"gear included)")
    return why


def _why_between(ax):
    def why(agg):
        d = agg["diag"]
        width = d.get("deployed_minus_body_mm_" + ax, math.nan)
        return (f"the {ax} estimate lies between the fuselage and the deployed size in only "
                f"{agg['mean']:.0%} of the frames: its median is "
                f"{d.get('est_mm_' + ax, math.nan):.0f} mm against {d.get('body_mm_' + ax, math.nan):.0f}-"
                f"{d.get('deployed_mm_' + ax, math.nan):.0f} mm, "
                f"an interval {width:.0f} mm (about {width / d.get('pixel_mm', math.nan):.1f} px) wide"
                + (" (see size_error_h_below_25mm for why H comes out large)" if ax == "H" else ""))
    return why


for _j, _ax in enumerate("WH"):
    _paper, _body = PAPER_TABLE1["size_mm"][_j], PAPER_ELF4_MM["body"][_j]
    _dep = PAPER_ELF4_MM["deployed"][_j]
    _claim(id=f"size_error_{_ax.lower()}_below_25mm", scenes=HOVER, source="Sec. 4.3",
           statement=f"The size error ({_ax}) is below 2.5 cm.",
           paper=f"below 25 mm ({_ax} = {_paper:g} mm vs fuselage {_body:g} mm)",
           criterion=f"mean |{_ax}_est - {_ax}_fuselage| < 25 mm over the scored frames", unit="mm",
           holds=lambda m: m < 25.0, why=_why_size(_ax))(_size_error(_j))
    _claim(id=f"first_frame_size_error_{_ax.lower()}_below_25mm", scenes=HOVER,
           source="Table 1, Sec. 4.3",
           statement=f"On the first frame (Table 1) the size error ({_ax}) is below 2.5 cm.",
           paper=f"{abs(_paper - _body):.1f} mm ({_paper:g} - {_body:g})",
           criterion=f"|{_ax}_est - {_ax}_fuselage| < 25 mm on the first frame", unit="mm",
           holds=lambda m: m < 25.0, why=_why_first_size(_ax))(_first_frame_size_error(_j))
    _claim(id=f"size_{_ax.lower()}_between_fuselage_and_deployed", scenes=HOVER,
           source="Sec. 4.3, Fig. 21",
           statement=f"The measured {_ax} lies between the fuselage and the deployed size.",
           paper=(f"{_paper:g} mm between {_body:g} and {_dep:g} mm"
                  + ("" if min(_body, _dep) <= _paper <= max(_body, _dep) else
                     f" (as printed, {_paper:g} mm is outside: the paper's own {_ax} is not between)")),
           criterion=(f"fraction of scored frames with {_ax}_fuselage <= {_ax}_est <= "
                      f"{_ax}_deployed > 0.5"),
           unit="fraction", holds=lambda m: m > 0.5, why=_why_between(_ax))(_between(_j))


@_claim(id="first_frame_range_51m", scenes=HOVER, source="Fig. 20",
        statement="The first-frame range image puts the target at 51 m.",
        paper="51 m", criterion="|range at the centroid pixel - 51 m| <= 1 m", unit="m",
        holds=lambda m: abs(m - PAPER_TABLE1["range_m"]) <= 1.0, why=_why_generic)
def _range51(ctx):
    b = ctx.first_box()
    return math.nan if b is None or b["range_m"] is None else float(b["range_m"])


# --- Sec. 4.4: long range -------------------------------------------------------------------

@_claim(id="target_within_one_pixel_beyond_700m", scenes=LONG, source="Sec. 4.4, Figs. 22-24",
        statement="Beyond 700 m the drone is no larger than one pixel.",
        paper="single-pixel images beyond 700 m",
        criterion="mean area covered by the drone <= 1 px (geometry)", unit="px",
        holds=lambda m: m <= 1.0, why=_why_generic)
def _area_700(ctx):
    idx = ctx.long_frames()
    if idx.size == 0:
        return math.nan
    return float(np.mean([np.nansum(ctx.data.frames[i].truth.coverage) for i in idx]))


def _why_detect(agg):
    d = agg["diag"]
    return (f"the return is far below the noise: beyond 700 m the brightest target pixel gets a "
            f"median {d.get('signal_pe', math.nan):.1e} signal photoelectrons per pulse against "
            f"{d.get('background_pe', math.nan):.2f} background events per gate, an expected excess "
            f"of {d.get('excess', math.nan):.2g} detections in {d.get('pulses', 0)} pulses against a "
            f"noise of {d.get('noise', math.nan):.2g} (SNR {d.get('snr', math.nan):.2g}), so the raw "
            f"intensity image cannot show it"
            + (f" (the simulator flags the drone absent from {d['absent_from_m']:.0f} m on, where "
               f"its whole expected return falls below one photoelectron per frame)"
               if "absent_from_m" in d else "")
            + f"; the default laser is the paper's "
            f"{d.get('peak_power_w', math.nan):g} W peak with a flood-lit {d.get('divergence_deg', math.nan):g} deg "
            f"beam, and an SNR of 5 would need about {5 / d['snr'] if d.get('snr') else math.inf:.0f} "
            f"times more return")


@_claim(id="single_pixel_detected_beyond_700m", scenes=LONG, source="Sec. 4.4, Figs. 22-24",
        statement="Beyond 700 m the drone still appears in the intensity image, as one effective pixel.",
        paper="one effective pixel in every frame beyond 700 m",
        criterion="fraction of frames beyond 700 m where a significant region touches the drone > 0.5",
        unit="fraction", holds=lambda m: m > 0.5, why=_why_detect)
def _detect_700(ctx):
    det = ctx.detection()
    return _frac(det["detected"]) if det["frames"].size else math.nan


def _why_track_long(agg):
    d = agg["diag"]
    nr = d.get("no_report_long", math.nan)
    return (f"the improved Mean-Shift reports no target in {nr:.0%} of the frames beyond 700 m"
            + (" and is mostly off by more than 3 px in the others" if nr < 1 else "")
            + f": the drone is not "
            f"detectable in the raw image (claim single_pixel_detected_beyond_700m, SNR "
            f"{d.get('snr', math.nan):.2g}), so the track is lost at frame "
            f"{d.get('loss_frame', 'n/a')} (R = {d.get('loss_range_m', math.nan):.0f} m)")


@_claim(id="tracks_between_700m_and_1200m", scenes=LONG, source="Sec. 4.4",
        statement="From 700 m to 1.2 km the improved Mean-Shift still tracks the drone.",
        paper="effective tracking beyond 700 m (until 1.2 km)",
        criterion="fraction of frames 700-1200 m with CLE <= 3 px > 0.5", unit="fraction",
        holds=lambda m: m > 0.5, why=_why_track_long)
def _track_700_1200(ctx):
    t = ctx.track()
    r = ctx.ranges()
    view = ctx.in_view()
    sel = view & (r > WINDOWS["long_range_from_m"]) & (r <= WINDOWS["loss_range_m"])
    sel &= np.arange(ctx.data.n_frames) >= int(t["rec"]["scored_from"])
    if not sel.any():
        return math.nan
    e = center_location_error(t["pred"]["center_px"], ctx.data.center_px, present=view)[sel]
    return _frac(np.nan_to_num(e, nan=np.inf) <= 3.0)


def _loss(ctx):
    return ctx.get("loss", lambda: loss_frame(ctx.data, ctx.track()["rec"], ctx.in_view()))


def _why_loss(agg):
    d = agg["diag"]
    m = agg["mean"]
    if m is not None and math.isfinite(m) and m < 0:
        return (f"the track is lost {-m:.0f} frames before 1.2 km, not after it: "
                + _why_track_long(agg))
    if "loss_frame" not in d:
        return (f"the track is never lost: it follows the drone through all {_fmt(m)} frames "
                f"beyond 1.2 km")
    return f"the track is lost {_fmt(m)} frames after the first frame beyond 1.2 km"


@_claim(id="lost_within_few_frames_beyond_1200m", scenes=LONG, source="Sec. 4.4, Fig. 25",
        statement="Beyond 1.2 km the track is lost within a few frames.",
        paper="lost at the fifth frame beyond 1.2 km (4 frames tracked)",
        criterion=f"0 <= (loss frame - first frame beyond 1.2 km) <= {WINDOWS['few_frames']}",
        unit="frames", holds=lambda m: 0 <= m <= WINDOWS["few_frames"], why=_why_loss)
def _loss_1200(ctx):
    r = ctx.ranges()
    past = np.flatnonzero(ctx.in_view() & (r > WINDOWS["loss_range_m"]))
    if past.size == 0:
        return math.nan  # the sequence does not reach 1.2 km
    lost = _loss(ctx)
    if lost is None:  # never lost: tracked through every frame beyond 1.2 km (a lower bound)
        return float(ctx.data.n_frames - past[0])
    return float(lost - past[0])


# --------------------------------------------------------------------- diagnostics

def _diagnostics(ctx, scene: str) -> dict:
    """Quantities the 'why' sentences quote (medians over the sequence)."""
    d = ctx.data
    out: dict = {}
    scn = None
    try:
        scn = open_sequence(d.path).scenario
    except Exception:  # a drawn store without a full scenario: no laser numbers
        scn = None
    if scn is not None:
        out["peak_power_w"] = float(scn.laser.peak_power_w)
        out["divergence_deg"] = float(scn.laser.divergence_deg)
    r = ctx.ranges()
    ifov = math.radians(d.frames[0].ifov_deg)
    pix_m = ifov * np.nanmedian(r)
    out["pixel_mm"] = float(1e3 * pix_m)
    for j, ax in enumerate("WH"):
        out[f"deployed_minus_body_mm_{ax}"] = float(1e3 * np.nanmedian(
            np.abs(d.size_deployed_m[:, j] - d.size_body_m[:, j])))
        out[f"body_mm_{ax}"] = float(1e3 * np.nanmedian(d.size_body_m[:, j]))
        out[f"deployed_mm_{ax}"] = float(1e3 * np.nanmedian(d.size_deployed_m[:, j]))
        for kind, size in (("body", d.size_body_m), ("deployed", d.size_deployed_m)):
            out[f"{kind}_{ax.lower()}_px"] = float(np.nanmedian(size[:, j] / (ifov * r)))
    if _base_scene(scene) == HOVER:
        out.update(_hover_diagnostics(ctx))
    if _base_scene(scene) == FOV_EDGE:
        e = ctx.centre_errors(WINDOWS["fov_edge_frames"])
        if e is not None:
            for m, v in e.items():
                out[f"fail_{m}"] = _frac(~(np.nan_to_num(v, nan=np.inf) <= 2.0))
    if _base_scene(scene) in LONG:
        det = ctx.detection()
        if det["budgets"]:
            for k in ("signal_pe", "background_pe", "excess", "noise", "snr"):
                v = np.array([b[k] for b in det["budgets"]], dtype=float)
                out[k] = float(np.median(v[np.isfinite(v)])) if np.isfinite(v).any() else math.nan
            out["pulses"] = int(det["budgets"][0]["pulses"])
        try:
            lost = _loss(ctx)
        except Exception:
            lost = None
        if lost is not None:
            out["loss_frame"] = int(lost)
            out["loss_range_m"] = float(r[lost])
        t = ctx.track()
        lf = ctx.long_frames()
        if lf.size:
            out["no_report_long"] = _frac(~t["reported"][lf])
        gone = np.flatnonzero(ctx.in_view() & ~d.present)
        if gone.size:
            out["absent_from_m"] = float(r[gone[0]])
    return out


def _miss_diagnostics(ctx) -> dict:
    """Frames where the improved Mean-Shift reports no target: where they start and how
    bright the drone is there against the background and the tracker's noise model."""
    from scipy.special import ndtri

    d = ctx.data
    t = ctx.track()
    miss = np.flatnonzero(t["scored"] & ~t["reported"])
    out: dict = {"miss_fraction": _frac(~t["reported"][t["scored"]]) if t["scored"].any() else math.nan}
    if miss.size == 0:
        return out
    r = ctx.ranges()
    out.update(first_miss_frame=int(miss[0]), first_miss_range_m=float(r[miss[0]]))
    peak, level, pois, binom = [], [], [], []
    for i in miss[:: max(1, miss.size // 50)]:  # at most ~50 frames
        f = d.frames[i]
        cov = np.asarray(f.truth.coverage) > 0
        if not cov.any():
            continue
        bg = background(f.intensity)
        m = f.pulses or float(np.nanmax(f.intensity))
        p = min(max(bg.level / m, 0.0), 1.0)
        peak.append(float(np.max(f.intensity[cov])))
        level.append(bg.level)
        pois.append(math.sqrt(max(bg.level, 0.0)))
        binom.append(math.sqrt(m * p * (1 - p)))
    if peak:
        pk, lv, po, bi = (float(np.median(v)) for v in (peak, level, pois, binom))
        alpha = tracker_pkg.create(TRACKER).alpha
        out.update(miss_peak=pk, miss_background=lv, miss_noise_poisson=po, miss_noise_binomial=bi,
                   miss_sigma_poisson=(pk - lv) / po if po > 0 else math.nan,
                   miss_sigma_binomial=(pk - lv) / bi if bi > 0 else math.nan,
                   miss_sigma_needed=float(ndtri(1 - alpha / (2 * d.frames[0].intensity.size))))
    return out


def _hover_diagnostics(ctx) -> dict:
    """Saturation of the target, fitted vs true box sides and angles (medians)."""
    d = ctx.data
    out: dict = {}
    e = ctx.centre_errors(WINDOWS["centres_frames"])
    if e is not None:
        for m, v in e.items():
            out[f"cle_{m}"] = _mean(v)
    fire_t, fire_b, cv = [], [], []
    for i in range(*WINDOWS["centres_frames"]):
        if i >= d.n_frames or not d.present[i]:
            continue
        f = d.frames[i]
        reg = target_region(f.intensity)
        if reg is not None:
            v = np.asarray(f.intensity[reg.mask], float)
            fire_t.append(float(np.mean(v)) / f.pulses)
            fire_b.append(reg.background.level / f.pulses)
            cv.append(float(np.std(v) / np.mean(v)) if np.mean(v) > 0 else math.nan)
    if fire_t:
        out["fire_target"], out["fire_background"] = float(np.median(fire_t)), float(np.median(fire_b))
        out["cv_target"] = float(np.nanmedian(cv))
    t = ctx.track()
    idx = np.flatnonzero(t["scored"] & t["reported"])
    sides, angles = [], []
    for i in idx:
        pk, tk = t["pred"]["corners_px"][i], d.corners_px[i]
        if not (np.isfinite(pk).all() and np.isfinite(tk).all()):
            continue
        a, b = rectangle_from_corners(pk), rectangle_from_corners(tk)
        fa, ta = (a.w, a.h) if a.w >= a.h else (a.h, a.w), (b.w, b.h) if b.w >= b.h else (b.h, b.w)
        tha = a.theta if a.w >= a.h else a.theta + math.pi / 2
        thb = b.theta if b.w >= b.h else b.theta + math.pi / 2
        dth = abs(math.degrees(tha - thb)) % 180.0
        sides.append((*fa, *ta))
        angles.append(min(dth, 180.0 - dth))
    if sides:
        sides = np.array(sides)
        s = np.median(sides, axis=0)
        out.update(fit_w_px=float(s[0]), fit_h_px=float(s[1]), true_w_px=float(s[2]),
                   true_h_px=float(s[3]), angle_err_deg=float(np.median(angles)),
                   fit_w_std_px=float(np.std(sides[:, 0])), fit_h_std_px=float(np.std(sides[:, 1])))
    ok = t["scored"] & t["reported"] & np.isfinite(t["pred"]["size_m"]).all(axis=1)
    if ok.any():
        for j, ax in enumerate("WH"):
            out[f"est_mm_{ax}"] = float(1e3 * np.median(t["pred"]["size_m"][ok, j]))
    out.update(_miss_diagnostics(ctx))
    b = ctx.first_box()
    if b is not None and b["range_m"]:
        pix = 1e3 * math.radians(d.frames[b["frame"]].ifov_deg) * b["range_m"]
        out["first_pixel_mm"] = pix
        for j, k in enumerate("wh"):
            out[f"first_fit_{k}_px"] = float(b[f"{k}_px"])
            out[f"first_body_{k}_px"] = float(b["body_mm"][j] / pix)
            out[f"first_deployed_{k}_px"] = float(b["deployed_mm"][j] / pix)
    return out


# ------------------------------------------------------------------------- evaluate

def _normalise(stores) -> dict[str, list[tuple[str, Path]]]:
    """scene -> [(sequence id, store path)] from a mapping (scene -> paths or (id, path)
    pairs) or an iterable of store paths (scene read from each store)."""
    out: dict[str, list[tuple[str, Path]]] = {}
    if isinstance(stores, dict):
        items = [(scene, v) for scene, vs in stores.items() for v in vs]
    else:
        items = [(None, v) for v in stores]
    for scene, v in items:
        sid, path = (v if isinstance(v, tuple) else (Path(v).resolve().name, Path(v)))
        scene = scene or read_meta(path)["name"]
        out.setdefault(scene, []).append((sid, Path(path)))
    return out


def evaluate(stores, *, results=None, claims=None) -> dict:
    """Measure every claim on every sequence of its scene.

    Parameters
    ----------
    stores : mapping scene name -> list of store paths or ``(sequence id, path)`` pairs, or
        an iterable of store paths (their scene read from the store).
    results : tracker result records to reuse (e.g. ``benchmarks.run(...).log.results``);
        missing ones are run (improved Mean-Shift).
    claims : the claims to measure (default :data:`CLAIMS`).

    Returns
    -------
    dict (JSON-ready): ``claims`` (one entry per claim: ``id, statement, source, paper,
    criterion, unit, scene, sequences, per_seed, measured {mean, low, high, n}, holds,
    why, note``), ``table1`` (paper values and the first-frame box per hover sequence),
    ``windows``, ``created_unix``.
    """
    by_scene = _normalise(stores)
    claims = list(CLAIMS if claims is None else claims)
    results = list(results or [])
    per: dict[str, dict] = {c.id: {"seqs": [], "vals": [], "diag": []} for c in claims}
    table1 = []
    scene_for: dict[str, str | None] = {}
    for c in claims:
        scene_for[c.id] = next((s for s in c.scenes if s in by_scene), None)
    for scene in {s for s in scene_for.values() if s}:
        mine = [c for c in claims if scene_for[c.id] == scene]
        for sid, path in by_scene[scene]:
            data = as_data(path)
            data.id = sid
            ctx = _Seq(data, [r for r in results if r["sequence"]["id"] == sid])
            diag = _diagnostics(ctx, scene)
            for c in mine:
                v = c.measure(ctx)
                per[c.id]["seqs"].append(sid)
                per[c.id]["vals"].append(float(v) if v is not None else math.nan)
                per[c.id]["diag"].append(diag)
            if _base_scene(scene) == HOVER:
                b = ctx.first_box()
                table1.append({"sequence": sid, "seed": data.seed,
                               **({} if b is None else jsonable(b))})
            del ctx, data
    out = []
    for c in claims:
        p = per[c.id]
        vals = np.array(p["vals"], dtype=float)
        entry = {"id": c.id, "statement": c.statement, "source": c.source, "paper": c.paper,
                 "criterion": c.criterion, "unit": c.unit, "scene": scene_for[c.id],
                 "sequences": p["seqs"], "per_seed": [None if not math.isfinite(v) else v for v in vals],
                 "measured": None, "holds": None, "why": None, "note": None}
        if scene_for[c.id] is None:
            entry["why"] = f"not measured: the suite holds none of {', '.join(c.scenes)}"
        elif not np.isfinite(vals).any():
            entry["why"] = ("not measured: the sequences do not reach the frames or ranges the claim "
                            "is about (a shortened run?)")
        else:
            ci = bootstrap_mean_ci(vals, nan_policy="omit")
            entry["measured"] = {"mean": ci.mean, "low": ci.low, "high": ci.high, "n": ci.n}
            entry["holds"] = bool(c.holds(ci.mean))
            if ci.n < 2:
                entry["note"] = "one sequence: no spread over seeds"
            elif bool(c.holds(ci.low)) != bool(c.holds(ci.high)):
                entry["note"] = "the 95 % interval straddles the criterion"
            if not entry["holds"]:
                diag = _merge([d for d, v in zip(p["diag"], vals) if math.isfinite(v)])
                entry["why"] = c.why({"mean": ci.mean, "unit": c.unit, "criterion": c.criterion,
                                      "diag": diag})
        out.append(entry)
    return jsonable({"format": "gmapd-claims", "format_version": 1, "claims": out,
                     "table1": {"paper": {**PAPER_TABLE1, "elf4_mm": PAPER_ELF4_MM},
                                "measured": table1},
                     "windows": WINDOWS, "created_unix": time.time()})


def _merge(diags: list[dict]) -> dict:
    """Median of each numeric diagnostic over sequences (first value for the others)."""
    out: dict = {}
    for k in {k for d in diags for k in d}:
        vs = [d[k] for d in diags if k in d]
        if all(isinstance(v, (int, float)) for v in vs):
            m = float(np.median(vs))
            out[k] = int(round(m)) if all(isinstance(v, int) for v in vs) else m
        else:
            out[k] = vs[0]
    return out


# --------------------------------------------------------------------------- output

def measured_cell(entry: dict) -> str:
    """``mean [low, high] unit (n seeds)`` or ``n/a``."""
    m = entry["measured"]
    if not m:
        return "n/a"
    unit = "" if entry["unit"] == "fraction" else f" {entry['unit']}"
    return f"{_fmt(m['mean'])} [{_fmt(m['low'])}, {_fmt(m['high'])}]{unit} (n={m['n']})"


def why_cell(entry: dict) -> str:
    """The 'why' sentence and the note (e.g. on the spread), or ''."""
    why, note = entry["why"], entry["note"]
    if why and note:
        return f"{why}. Note: {note}."
    return f"{why}." if why else (f"Note: {note}." if note else "")


def holds_cell(entry: dict) -> str:
    return {True: "yes", False: "no", None: "n/a"}[entry["holds"]]


def to_markdown(claims: dict) -> str:
    """claims.md: one table row per claim, then the 'why' notes and Table 1."""
    head = ["#", "claim", "source", "paper", "criterion", "measured: mean [95 % CI] (seeds)",
            "holds", "why / note"]
    lines = ["# The paper's claims on simulated data", "",
             "Guo et al., Drones 2025 (Gm-APD LiDAR, improved Mean-Shift). The *paper* column is "
             "quoted from the paper; every *measured* cell comes from the simulated sequences "
             "(mean over seeds with a 95 % percentile bootstrap interval; per-seed values in "
             "claims.json). Generated by `gmapd figures` (benchmarks/claims.py).", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for k, e in enumerate(claims["claims"], 1):
        why = why_cell(e)
        cells = [str(k), f"{e['statement']} (`{e['id']}`)", e["source"], e["paper"], e["criterion"],
                 measured_cell(e), holds_cell(e), why or ""]
        lines.append("| " + " | ".join(c.replace("|", "\\|").replace("\n", " ") for c in cells) + " |")
    t = claims["table1"]
    lines += ["", "## Table 1: first-frame box", "",
              "| sequence | corners (x, y) [px] | centre [px] | w x h [px] | L [m] | W x H [mm] |",
              "|---|---|---|---|---|---|"]
    p = t["paper"]
    fmt_c = lambda cs: " ".join(f"({x:.2f}, {y:.2f})" for x, y in cs)  # noqa: E731
    lines.append(f"| paper | {fmt_c(p['corners_px'])} | ({p['center_px'][0]:.2f}, {p['center_px'][1]:.2f}) "
                 f"| {p['w_px']:.2f} x {p['h_px']:.2f} | {p['range_m']:g} | "
                 f"{p['size_mm'][0]:g} x {p['size_mm'][1]:g} |")
    for m in t["measured"]:
        if "corners_px" not in m:
            lines.append(f"| {m['sequence']} | no target region | | | | |")
            continue
        size = m["size_mm"]
        lines.append(f"| {m['sequence']} | {fmt_c(m['corners_px'])} | ({m['center_px'][0]:.2f}, "
                     f"{m['center_px'][1]:.2f}) | {m['w_px']:.2f} x {m['h_px']:.2f} | "
                     f"{m['range_m']:.2f} | "
                     + (f"{size[0]:.1f} x {size[1]:.1f}" if size and None not in size else "n/a") + " |")
    return "\n".join(lines) + "\n"


def write(claims: dict, out) -> dict[str, Path]:
    """Write ``claims.md`` and ``claims.json`` into ``out``; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    md, js = out / "claims.md", out / "claims.json"
    md.write_text(to_markdown(claims), encoding="utf-8")
    js.write_text(json.dumps(claims, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    return {"claims_md": md, "claims_json": js}
