"""Aggregate result records into a leaderboard: per scenario over seeds, overall, and
broken down by per-frame attributes; write it as Markdown, CSV and JSON and print it.

Aggregation
-----------
* Per sequence: :func:`benchmarks.metrics.summarise` over the scored frames (see
  :mod:`benchmarks.harness` for the protocol).
* Per scenario: the mean over its seeds with a 95 % percentile-bootstrap interval
  (:func:`benchmarks.stats.bootstrap_mean_ci`, 10 000 resamples, seed 0); NaN values (a
  metric undefined on a sequence, e.g. size error for a tracker without a size estimate)
  are omitted and ``n`` counts the rest. One seed gives the degenerate interval.
* Overall: the same over every sequence of the suite. Trackers are ranked as the
  mission scores them: by precision at 2 px, ties broken by mean CLE, then by the mean
  body size error (:data:`DEFAULT_RANKING`; ``rank_by`` picks another column first). A
  tie is a difference the sequences cannot resolve (:func:`rank_in_tiers`: a paired
  bootstrap test over sequences), not only an exact one; a
  tracker that crashed on (or, when imported, lacks) any sequence is ranked after those
  that completed them all, its means being over fewer sequences.
* The truth is one of the truth boxes (:mod:`sim.truth_boxes`, ``body`` by default), named
  in the table's header. The figures' curves are the mean of the per-sequence curves,
  the averaging of the table.

Attributes: per frame, from the truth in the store (:mod:`benchmarks.attributes`).
Per attribute value the frames are pooled over all sequences: precision at 2 px,
average overlap (mean IoU), success AUC and mean CLE over those frames.

Range gate
----------
Each scenario's ``gate`` column says where its range gate was (:mod:`sim.range_gate`):
``fixed``, ``tracker (NAME)`` (a range-gate servo on the in-loop tracker NAME's predicted
range) or ``oracle`` (centred on the target's true range each frame: an oracle no real
sensor has). A note under the tables counts the oracle-gated sequences: their scores are
upper bounds of what a tracker does behind a real range-gate servo.
"""
from __future__ import annotations

import csv
import io
import json
import math
import time
from pathlib import Path

import numpy as np

from tracker.base import SEES

from . import metrics
from .attributes import ATTRIBUTES, attribute_values
from .harness import INIT_LABELS, SequenceData, comparable, jsonable, score
from .stats import bootstrap_mean_ci


def sees_label(sees) -> str:
    """``"intensity + range + histogram"`` for a result's ``sees`` list; ``?`` when unknown."""
    if not sees:
        return "?"
    return " + ".join(SEES.get(k, k) for k in sees)


HEADLINE = (
    ("precision_2px", "P@2px"), ("success_auc", "AUC"), ("average_overlap", "AO"),
    ("cle_mean_px", "CLE px"), ("size_err_body_mm", "size mm"), ("state_accuracy", "SA"),
    ("size_under_25mm_body", "size<25mm"), ("lock_range_m", "lock m"),
    ("in_view_fraction", "in view"), ("on_target_fraction", "on tgt"), ("fps", "FPS"),
    ("io_ms", "I/O ms"),
)
AGGREGATED = (
    "cle_mean_px", "cle_median_px", "precision_2px", "norm_precision_auc", "success_auc",
    "average_overlap", "success_rate_50", "size_err_body_mm", "size_err_w_body_mm",
    "size_err_h_body_mm", "size_under_25mm_body", "size_err_deployed_mm", "size_err_w_deployed_mm",
    "size_err_h_deployed_mm", "size_under_25mm_deployed", "state_accuracy", "lock_range_m", "in_view_fraction",
    "on_target_fraction", "fps", "io_ms",
)
LOWER_IS_BETTER = frozenset({"cle_mean_px", "cle_median_px", "size_err_body_mm", "size_err_w_body_mm",
                             "size_err_h_body_mm", "size_err_deployed_mm", "size_err_w_deployed_mm",
                             "size_err_h_deployed_mm", "io_ms"})
"""Columns where a smaller mean ranks higher (``--rank-by``); larger is better for the rest."""
DEFAULT_RANKING = ("precision_2px", "cle_mean_px", "size_err_body_mm")
"""The mission's ranking: centre error (precision at 2 px, ties broken by mean CLE), then size error."""
TRUTH_LABELS = {
    "body": "body (the paper's reference: the body without the propeller discs; centre = box centre)",
    "deployed": "deployed (the body with the propellers' swept discs; centre = box centre)",
    "imaged": "imaged (the pixels returning at least half a full pixel's signal; centre = box centre)",
}


def rank_columns(rank_by: str | None) -> tuple[str, ...]:
    """The columns trackers are ranked by: :data:`DEFAULT_RANKING`, or ``rank_by`` (a
    column of :data:`AGGREGATED` or a headline label such as ``AUC``) then the default."""
    if rank_by is None:
        return DEFAULT_RANKING
    labels = {lab: m for m, lab in HEADLINE}
    col = labels.get(rank_by, rank_by)
    if col not in AGGREGATED:
        raise ValueError(f"rank-by: unknown column {rank_by!r}; choose one of "
                         f"{', '.join(AGGREGATED)} (or a label: {', '.join(labels)})")
    return (col,) + tuple(c for c in DEFAULT_RANKING if c != col)


def ranking_rule(rank_by: str | None = None) -> str:
    """The ranking rule in words (printed under the table)."""
    cols = rank_columns(rank_by)
    words = [f"{c} ({'lower' if c in LOWER_IS_BETTER else 'higher'} first)" for c in cols]
    head = ("Ranked by centre error, then size error, as the mission scores trackers: "
            if rank_by is None else f"Ranked by {cols[0]} (--rank-by), then ")
    return (head + " > ".join(words) + f"; trackers whose {cols[0]} is not worse than the "
            f"best of their tier beyond chance (paired over sequences: the {TIE_CONFIDENCE:.0%} "
            f"bootstrap interval of the mean difference includes 0) or by less than "
            f"{practical_difference(cols[0]):g} share a tier and are ordered "
            f"within it by {' > '.join(cols[1:])}; means over sequences; a tracker without a value "
            "(no size estimate) ranks after those with one; a tracker that crashed on (or, "
            "imported, lacks) a sequence ranks after those that completed every one.")


TIE_CONFIDENCE = 0.95
"""Confidence of the paired test that separates ranking tiers (:func:`rank_in_tiers`)."""
PRACTICAL_DIFFERENCE = {"cle_mean_px": 0.1, "cle_median_px": 0.1, "lock_range_m": 10.0, "fps": 0.0, "io_ms": 0.0}
"""The smallest mean difference that separates tiers, per column (:func:`rank_in_tiers`):
0.1 px of centre error, 10 m of lock range, 1 mm of size error (``*_mm``) and 0.01 for the
fractions (P@2px, AUC, AO, ...; one frame in a hundred); a smaller difference is a tie
however consistent (as VOT's practical difference)."""


def practical_difference(col: str) -> float:
    """:data:`PRACTICAL_DIFFERENCE` of column ``col``."""
    return PRACTICAL_DIFFERENCE.get(col, 1.0 if col.endswith("_mm") else 0.01)


def _sort_value(e: dict, col: str) -> float:
    """``e``'s mean of ``col`` as a sort key, best first (inf when it has none)."""
    m = e[col]["mean"] if e.get(col) and e[col].get("mean") is not None else None
    return math.inf if m is None else (m if col in LOWER_IS_BETTER else -m)


def _significantly_worse(lead: str, other: str, col: str, per_seq: list[dict]) -> bool:
    """Whether tracker ``other`` is worse than ``lead`` on ``col`` beyond chance and by
    more than :func:`practical_difference`: the :data:`TIE_CONFIDENCE` percentile-bootstrap
    interval of the mean per-sequence paired difference (over the sequences both scored)
    lies wholly on ``lead``'s side and its mean exceeds the practical difference. With one
    common sequence the interval is that sequence's difference; with none they are not
    comparable (True)."""
    vals = {(r["tracker"], r["sequence"]): r.get(col) for r in per_seq if r["status"] == "ok"}
    seqs = [s for (t, s) in vals if t == lead]
    sign = -1.0 if col in LOWER_IS_BETTER else 1.0
    d = [sign * (vals[(lead, s)] - vals[(other, s)]) for s in seqs
         if vals.get((other, s)) is not None and vals[(lead, s)] is not None
         and math.isfinite(vals[(lead, s)]) and math.isfinite(vals[(other, s)])]
    if not d:
        return True
    ci = bootstrap_mean_ci(d, confidence=TIE_CONFIDENCE)
    return ci.low > 0.0 and ci.mean > practical_difference(col)


def rank_in_tiers(overall: list[dict], per_seq: list[dict], ranked_by: tuple[str, ...]) -> list[dict]:
    """Order the overall rows (sets ``rank`` 1.. and ``tier`` 1..).

    Rows are sorted by ``ranked_by[0]``; a row joins the tier of the row that leads it
    unless it is significantly worse than that leader (:func:`_significantly_worse`, a
    paired test over sequences), so differences that the sequences cannot resolve are
    ties. Within a tier the rows are ordered by ``ranked_by[1:]`` (mean CLE, then size
    error, by default), then name. A row that crashed on or lacks a sequence, or has no
    value of ``ranked_by[0]``, starts a tier after the complete ones.
    """
    first, rest = ranked_by[0], ranked_by[1:]
    incomplete = lambda e: e["n_ok"] < e["n_sequences"]  # noqa: E731
    order = sorted(overall, key=lambda e: (incomplete(e), _sort_value(e, first),
                                           *(_sort_value(e, c) for c in rest), e["tracker"]))
    tiers: list[list[dict]] = []
    for e in order:
        lead = tiers[-1][0] if tiers else None
        if (lead is None or incomplete(e) != incomplete(lead) or math.isinf(_sort_value(e, first))
                or math.isinf(_sort_value(lead, first))
                or _significantly_worse(lead["tracker"], e["tracker"], first, per_seq)):
            tiers.append([e])
        else:
            tiers[-1].append(e)
    out = []
    for t, members in enumerate(tiers, 1):
        members.sort(key=lambda e: (*(_sort_value(e, c) for c in rest), e["tracker"]))
        for e in members:
            e["tier"] = t
        out += members
    for i, e in enumerate(out, 1):
        e["rank"] = i
    return out


def tiers_line(overall: list[dict]) -> str:
    """The tiers of ranked ``overall`` rows in words, e.g. ``"Tiers: 1 = a, b; 2 = c."``."""
    tiers: dict[int, list[str]] = {}
    for e in overall:
        tiers.setdefault(e.get("tier", e["rank"]), []).append(e["tracker"])
    return "Tiers: " + "; ".join(f"{t} = {', '.join(n)}" for t, n in tiers.items()) + "."


PROTOCOL = (
    "One-pass evaluation (OPE). Each tracker is initialised on the first frame where the "
    "target is present: trackers that need a box get the true box of that frame; "
    "improved-meanshift (and any tracker without needs_box) gets no box and starts from "
    "nothing, except in scenes with other objects in view, where every tracker is given "
    "the true first box (the target designated); the oracle replays the truth (an "
    "upper-bound reference, not a tracker). "
    "The initialisation frame is not scored. Means over seeds (per scenario) or over "
    "sequences (overall) with 95 % percentile-bootstrap intervals. "
    "'sees' is what a tracker reads of a frame: the intensity (detections per pixel), its "
    "8-bit image (grey = rint(255 x detections / pulses), for OpenCV's and outside "
    "trackers), the range image, the TDC histogram. FPS is the tracker's own init/update "
    "on a frame already in memory; 'I/O ms' is the time per frame spent before it, reading "
    "the histogram from the store and converting the frame to the tracker's input."
)


ORACLE_GATE_NOTE = (
    "gate oracle: the range gate was centred on the target's TRUE range every frame "
    "(detector.gate_mode = \"oracle-truth\"), which no real sensor can do; scores on those "
    "sequences are upper bounds. tracker (NAME): a range-gate servo on tracker NAME's "
    "predicted range (wide acquisition gate until it has a range); fixed: a gate at a stated range."
)


def oracle_note(board: dict) -> str | None:
    """The note under the tables when oracle-gated sequences are in the board, else None."""
    n = board.get("oracle_gated_sequences", 0)
    if not n:
        return None
    return f"{n} of {len(board['sequences'])} sequences are oracle-gated (gate = oracle). {ORACLE_GATE_NOTE}"


# ---------------------------------------------------------------- per-frame scores

def frame_scores(rec: dict, data: SequenceData, *, boxes: str = "rotated") -> dict[str, np.ndarray]:
    """Per-frame CLE, IoU and flags of one ok result, against the sequence's truth box
    under the box convention ``boxes`` (:func:`benchmarks.harness.comparable`).

    Returns ``cle`` (N,) px (NaN: no prediction or absent), ``iou`` (N,) (0 without a
    box; NaN on absent frames), ``reported`` (N,) bool, ``scored`` (N,) bool (frames
    after the initialisation frame) and ``present`` (N,) bool.
    """
    p = comparable(rec, data, boxes)
    n = data.n_frames
    reported = ~p["lost"] & np.isfinite(p["center_px"]).all(axis=1)
    cle = np.full(n, np.nan)
    iou = np.full(n, np.nan)
    pr = data.present
    cle[pr] = metrics.center_location_error(p["center_px"][pr], p["true_center_px"][pr])
    cle[~reported] = np.nan
    iou[pr] = np.nan_to_num(metrics.rotated_iou(p["corners_px"][pr], p["true_corners_px"][pr]), nan=0.0)
    iou[pr & ~reported] = 0.0
    scored = np.arange(n) >= int(rec["scored_from"])
    return {"cle": cle, "iou": iou, "reported": reported, "scored": scored, "present": pr}


def _pooled(cle: np.ndarray, iou: np.ndarray) -> dict:
    if cle.size == 0:
        return {"n_frames": 0, "precision_2px": None, "average_overlap": None,
                "success_auc": None, "cle_mean_px": None}
    has = np.isfinite(cle)
    return {
        "n_frames": int(cle.size),
        "precision_2px": float(metrics.precision_curve(cle, thresholds_px=[metrics.PRECISION_BOUND_PX])[0]),
        "average_overlap": float(np.mean(iou)),
        "success_auc": float(np.mean(metrics.success_curve(iou))),
        "cle_mean_px": float(np.mean(cle[has])) if has.any() else None,
    }


# ---------------------------------------------------------------------- aggregation

def _ci(values) -> dict | None:
    v = np.asarray([np.nan if x is None else x for x in values], dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    m = bootstrap_mean_ci(v)
    return {"mean": m.mean, "low": m.low, "high": m.high, "n": m.n}


def build(results: list[dict], sequences: list[SequenceData], *, suite: str = "custom",
          rank_by: str | None = None, boxes: str = "rotated") -> dict:
    """The leaderboard of ``results`` (harness or imported records) on ``sequences``.

    Results for sequences not in ``sequences`` are ignored. Every result is scored here,
    against the sequences' truth box (``SequenceData.truth``, one for all) under the box
    convention ``boxes`` (:data:`benchmarks.metrics.BOX_CONVENTIONS`), so built-in and
    imported results are scored alike. Trackers are ranked by :func:`rank_columns`
    (``rank_by``). Returns a JSON-ready dict: ``suite, created_unix, truth, truth_label,
    boxes, ranking, protocol, rules, trackers, sequences, per_sequence, per_scenario,
    overall, attributes, curves, crashed``.
    """
    metrics.check_box_convention(boxes)
    ranked_by = rank_columns(rank_by)
    truths = sorted({d.truth for d in sequences})
    if len(truths) > 1:
        raise ValueError(f"sequences: scored against different truth boxes {truths}")
    truth = truths[0] if truths else "body"
    by_id = {d.id: d for d in sequences}
    names: list[str] = []
    init_of: dict[str, str] = {}
    sees_of: dict[str, list] = {}
    recs: dict[tuple[str, str], dict] = {}
    for r in results:
        sid = r["sequence"]["id"]
        if sid not in by_id:
            continue
        name = r["tracker"]
        if name not in names:
            names.append(name)
        if r.get("init") and (name not in init_of or r["status"] == "ok"):
            # a tracker started from nothing that was given the box on some sequences
            # (other objects in view) is labelled "designated"
            if not (init_of.get(name) == "designated" and r["init"] == "none"):
                init_of[name] = r["init"]
        if r.get("sees") and (name not in sees_of or r["status"] == "ok"):
            sees_of[name] = r["sees"]
        recs[(name, sid)] = r
    gate_of = {d.scenario: d.gate for d in sequences}
    seq_rows = [{"id": d.id, "scenario": d.scenario, "seed": d.seed, "gate": d.gate, "n_frames": d.n_frames,
                 "n_present": int(d.present.sum()), "init_frame": d.init_frame,
                 "path": str(d.path)} for d in sequences]
    per_seq, crashed = [], []
    frames_by_tracker: dict[str, list] = {n: [] for n in names}
    for name in names:
        for d in sequences:
            r = recs.get((name, d.id))
            row = {"tracker": name, "sequence": d.id, "scenario": d.scenario, "seed": d.seed}
            if r is None:
                row["status"] = "missing"
            elif r["status"] != "ok":
                row["status"] = "crashed"
                err = r.get("error") or {}
                row["error"] = f"{err.get('type', '?')}: {err.get('message', '')}"
                crashed.append({"tracker": name, "sequence": d.id, "frame": err.get("frame"),
                                "error": row["error"], "traceback": err.get("traceback", "")})
            else:
                row["status"] = "ok"
                row.update(score(r, d, boxes=boxes))
                fs = frame_scores(r, d, boxes=boxes)
                frames_by_tracker[name].append((d, fs))
            per_seq.append(row)

    scenarios = list(dict.fromkeys(d.scenario for d in sequences))
    per_scn = []
    for scn in scenarios:
        for name in names:
            rows = [r for r in per_seq if r["tracker"] == name and r["scenario"] == scn]
            ok = [r for r in rows if r["status"] == "ok"]
            entry = {"tracker": name, "scenario": scn, "gate": gate_of[scn], "n_seeds": len(rows), "n_ok": len(ok),
                     "n_crashed": sum(r["status"] == "crashed" for r in rows),
                     "n_missing": sum(r["status"] == "missing" for r in rows)}
            for m in AGGREGATED:
                entry[m] = _ci([r.get(m) for r in ok])
            per_scn.append(entry)

    overall = []
    for name in names:
        rows = [r for r in per_seq if r["tracker"] == name]
        ok = [r for r in rows if r["status"] == "ok"]
        n_cr = sum(r["status"] == "crashed" for r in rows)
        n_mi = sum(r["status"] == "missing" for r in rows)
        status = "ok"
        if n_cr or n_mi:
            parts = ([f"crashed {n_cr}/{len(rows)}"] if n_cr else []) + (
                [f"missing {n_mi}/{len(rows)}"] if n_mi else [])
            status = "crashed" if n_cr == len(rows) else ", ".join(parts)
        entry = {"tracker": name, "init": init_of.get(name, "none"),
                 "init_label": INIT_LABELS.get(init_of.get(name, "none"), init_of.get(name)),
                 "sees": sees_of.get(name), "sees_label": sees_label(sees_of.get(name)),
                 "status": status, "n_sequences": len(rows), "n_ok": len(ok),
                 "n_crashed": n_cr, "n_missing": n_mi}
        for m in AGGREGATED:
            entry[m] = _ci([r.get(m) for r in ok])
        overall.append(entry)

    overall = rank_in_tiers(overall, per_seq, ranked_by)

    attributes = {}
    for attr, (title, _) in ATTRIBUTES.items():
        rows = []
        for name in names:
            row = {"tracker": name}
            for val in attribute_values(attr):
                cle, iou = [], []
                for d, fs in frames_by_tracker[name]:
                    sel = fs["scored"] & fs["present"] & (d.attributes[attr] == val)
                    cle.append(fs["cle"][sel])
                    iou.append(fs["iou"][sel])
                row[val] = _pooled(np.concatenate(cle) if cle else np.zeros(0),
                                   np.concatenate(iou) if iou else np.zeros(0))
            rows.append(row)
        attributes[attr] = {"title": title, "values": attribute_values(attr), "rows": rows}

    curves = {"precision_thresholds_px": metrics.PRECISION_THRESHOLDS_PX.tolist(),
              "success_thresholds": metrics.SUCCESS_THRESHOLDS.tolist(), "trackers": {}}
    for name in names:
        if not frames_by_tracker[name]:
            continue
        prec, succ, n_fr = [], [], 0
        for _, fs in frames_by_tracker[name]:  # per sequence, then the mean: as the table
            sel = fs["scored"] & fs["present"]
            if sel.any():
                prec.append(metrics.precision_curve(fs["cle"][sel]))
                succ.append(metrics.success_curve(fs["iou"][sel]))
                n_fr += int(sel.sum())
        if not prec:
            continue
        curves["trackers"][name] = {
            "precision": np.mean(prec, axis=0).tolist(), "success": np.mean(succ, axis=0).tolist(),
            "n_sequences": len(prec), "n_frames": n_fr}

    return jsonable({
        "suite": suite, "created_unix": time.time(), "truth": truth,
        "truth_label": TRUTH_LABELS.get(truth, truth), "boxes": boxes,
        "ranking": ranking_rule(rank_by), "ranked_by": list(ranked_by), "tiers": tiers_line(overall),
        "protocol": PROTOCOL,
        "rules": metrics.RULES, "absent_frame_rule": metrics.ABSENT_FRAME_RULE,
        "trackers": names, "sequences": seq_rows, "per_sequence": per_seq,
        "per_scenario": per_scn, "overall": overall, "attributes": attributes,
        "curves": curves, "crashed": crashed,
        "oracle_gated_sequences": sum(d.gate == "oracle" for d in sequences),
    })


# --------------------------------------------------------------------------- output

def fmt_ci(c: dict | None, digits: int = 3) -> str:
    """``mean [low, high]``; just the mean for one value; ``-`` for none."""
    if not c or c.get("mean") is None:
        return "-"
    m = f"{c['mean']:.{digits}f}"
    if c.get("n", 1) <= 1 or c.get("low") is None:
        return m
    return f"{m} [{c['low']:.{digits}f}, {c['high']:.{digits}f}]"


def _digits(metric: str) -> int:
    if metric.endswith("_range_m"):
        return 0
    if metric == "io_ms":
        return 2
    return 1 if metric == "fps" else (2 if metric.endswith("_px") or metric.endswith("_mm") else 3)


def _cell(e: dict, metric: str) -> str:
    if metric.startswith("size_under_") and not e.get(f"size_err_w_{metric.rsplit('_', 1)[-1]}_mm"):
        return "-"  # no size estimate at all (the fraction would read 0)
    return fmt_ci(e[metric], _digits(metric))


def overall_rows(board: dict) -> tuple[list[str], list[list[str]]]:
    """Header and string cells of the overall table (shared by md, rich and HTML)."""
    head = ["rank", "tracker", "init", "sees", "status", "seqs"] + [lab for _, lab in HEADLINE]
    rows = []
    for e in board["overall"]:
        ok = e["status"] != "crashed"
        rows.append([str(e["rank"]), e["tracker"], e["init_label"], e.get("sees_label", "?"), e["status"],
                     f"{e['n_ok']}/{e['n_sequences']}"]
                    + [_cell(e, m) if ok else "crashed" for m, _ in HEADLINE])
    return head, rows


def scenario_rows(board: dict) -> tuple[list[str], list[list[str]]]:
    head = ["scenario", "gate", "tracker", "seeds"] + [lab for _, lab in HEADLINE]
    rank = {e["tracker"]: e["rank"] for e in board["overall"]}
    rows = []
    for e in sorted(board["per_scenario"], key=lambda e: (e["scenario"], rank.get(e["tracker"], 0))):
        seeds = f"{e['n_ok']}/{e['n_seeds']}"
        if e["n_crashed"]:
            seeds += f" ({e['n_crashed']} crashed)"
        cells = ["crashed" if e["n_ok"] == 0 and e["n_crashed"] else _cell(e, m)
                 for m, _ in HEADLINE]
        rows.append([e["scenario"], e.get("gate", "fixed"), e["tracker"], seeds] + cells)
    return head, rows


def attribute_rows(board: dict, attr: str) -> tuple[list[str], list[list[str]]]:
    a = board["attributes"][attr]
    head = ["tracker"] + [f"{v} P@2 / AO (n)" for v in a["values"]]
    rows = []
    rank = {e["tracker"]: e["rank"] for e in board["overall"]}
    for r in sorted(a["rows"], key=lambda r: rank.get(r["tracker"], 0)):
        cells = [r["tracker"]]
        for v in a["values"]:
            c = r[v]
            if not c["n_frames"]:
                cells.append("-")
            else:
                cells.append(f"{c['precision_2px']:.3f} / {c['average_overlap']:.3f} ({c['n_frames']})")
        rows.append(cells)
    return head, rows


def _md_table(head, rows) -> str:
    esc = lambda s: str(s).replace("|", "\\|")  # noqa: E731
    lines = ["| " + " | ".join(map(esc, head)) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(map(esc, r)) + " |" for r in rows]
    return "\n".join(lines)


def to_markdown(board: dict) -> str:
    out = [f"# Leaderboard: suite `{board['suite']}`", "", f"Truth box: **{board['truth_label']}**"
           f" (`--truth body|deployed|imaged`); boxes compared {board['boxes']}; size error "
           "against the body W x H.", "", board["protocol"], "",
           "## Overall (mean over sequences, 95 % bootstrap CI)", "", _md_table(*overall_rows(board)),
           "", board["ranking"], "", board.get("tiers", ""), "", "## By scenario (mean over seeds, 95 % bootstrap CI)", "",
           _md_table(*scenario_rows(board)), "",
           *([f"*{oracle_note(board)}*", ""] if oracle_note(board) else []),
           "## By attribute (present scored frames pooled over sequences)", ""]
    for attr, a in board["attributes"].items():
        out += [f"### {a['title']}", "", _md_table(*attribute_rows(board, attr)), ""]
    if board["crashed"]:
        out += ["## Crashed runs", "", _md_table(
            ["tracker", "sequence", "frame", "error"],
            [[c["tracker"], c["sequence"], str(c["frame"]), c["error"]] for c in board["crashed"]]), ""]
    out += ["## Metric rules", "", "```text", board["rules"].rstrip(), "```", ""]
    return "\n".join(out)


def to_csv(board: dict) -> str:
    """One row per (tracker, scenario), scenario ``ALL`` for overall; mean, low, high."""
    buf = io.StringIO()
    w = csv.writer(buf)
    cols = []
    for m in AGGREGATED:
        cols += [m, f"{m}_low", f"{m}_high", f"{m}_n"]
    w.writerow(["tracker", "scenario", "rank", "init", "sees", "status", "n_sequences", "n_ok", "n_crashed"] + cols)

    def vals(e):
        out = []
        for m in AGGREGATED:
            c = e[m]
            out += ["" if not c else repr(c[k]) for k in ("mean", "low", "high", "n")]
        return out

    for e in board["overall"]:
        w.writerow([e["tracker"], "ALL", e["rank"], e["init"], " ".join(e.get("sees") or []), e["status"], e["n_sequences"],
                    e["n_ok"], e["n_crashed"]] + vals(e))
    rank = {e["tracker"]: e for e in board["overall"]}
    for e in board["per_scenario"]:
        o = rank[e["tracker"]]
        w.writerow([e["tracker"], e["scenario"], o["rank"], o["init"], " ".join(o.get("sees") or []),
                    "ok" if e["n_ok"] == e["n_seeds"] else f"ok {e['n_ok']}/{e['n_seeds']}",
                    e["n_seeds"], e["n_ok"], e["n_crashed"]] + vals(e))
    return buf.getvalue()


def attributes_csv(board: dict) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["attribute", "value", "tracker", "n_frames", "precision_2px", "average_overlap",
                "success_auc", "cle_mean_px"])
    for attr, a in board["attributes"].items():
        for r in a["rows"]:
            for v in a["values"]:
                c = r[v]
                w.writerow([attr, v, r["tracker"], c["n_frames"]] + [
                    "" if c[k] is None else repr(c[k])
                    for k in ("precision_2px", "average_overlap", "success_auc", "cle_mean_px")])
    return buf.getvalue()


def write(board: dict, out) -> dict[str, Path]:
    """Write ``leaderboard.md``, ``leaderboard.csv``, ``leaderboard.json`` and
    ``attributes.csv`` into ``out``; returns their paths by kind."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {"md": out / "leaderboard.md", "csv": out / "leaderboard.csv",
             "json": out / "leaderboard.json", "attributes_csv": out / "attributes.csv"}
    files["md"].write_text(to_markdown(board))
    files["csv"].write_text(to_csv(board))
    files["json"].write_text(json.dumps(board, indent=1, allow_nan=False))
    files["attributes_csv"].write_text(attributes_csv(board))
    return files


TERMINAL_COLUMNS = 100
"""Width of the terminal leaderboard by default [characters]."""
TERMINAL_METRICS = ("precision_2px", "success_auc", "average_overlap", "cle_mean_px", "size_err_body_mm", "fps")
"""The metrics a tracking researcher reads first and the ranked ones (centre error, size
error), printed by default (:func:`print_table`);
every column is in leaderboard.md, .csv and .json, and ``wide=True`` prints them all."""


def _narrow(head: list[str], rows: list[list[str]], keep: tuple[str, ...]) -> tuple[list[str], list[list[str]]]:
    """Only the columns of ``head`` named in ``keep`` (labels), in their order."""
    idx = [i for i, h in enumerate(head) if h in keep]
    return [head[i] for i in idx], [[r[i] for i in idx] for r in rows]


def print_table(board: dict, console=None, *, wide: bool = False) -> None:
    """Print the overall and per-scenario tables (rich; means, the 95 % intervals are in
    leaderboard.md) followed by the protocol and the metric rules.

    By default the tables hold :data:`TERMINAL_METRICS` and fit :data:`TERMINAL_COLUMNS`
    columns; ``wide`` prints every column (:func:`overall_rows`, :func:`scenario_rows`)
    at the console's width (200 when it is not a terminal)."""
    from rich.console import Console

    if console is None:
        console = Console()
        if not console.is_terminal:
            console = Console(width=200 if wide else TERMINAL_COLUMNS)
    width = None if wide else min(console.width, TERMINAL_COLUMNS)
    labels = tuple(lab for m, lab in HEADLINE if m in TERMINAL_METRICS)
    more = "" if wide else "; every column in leaderboard.md/.csv/.json, gmapd bench --wide prints them"
    head, rows = overall_rows(board)
    _print_rich_table(console, f"Leaderboard - suite {board['suite']}, truth {board['truth']} (mean over "
                      f"sequences; 95 % CIs in leaderboard.md{more})", head, rows, 6,
                      None if wide else ("rank", "tracker", "seqs") + labels, width)
    console.print(f"Truth box: {board['truth_label']}.", markup=False, highlight=False, width=width)
    console.print(board["ranking"], markup=False, highlight=False, width=width)
    if board.get("tiers"):
        console.print(board["tiers"], markup=False, highlight=False, width=width)
    head, rows = scenario_rows(board)
    if wide:
        _print_rich_table(console, "By scenario (mean over seeds)", head, rows, 4, None, width)
        return _print_notes(console, board, width)
    for scenario, gate in dict.fromkeys((r[0], r[1]) for r in rows):  # narrow: one table per scenario, its name the title
        _print_rich_table(console, f"{scenario} (mean over seeds; gate {gate})", head[2:],
                          [r[2:] for r in rows if r[0] == scenario], 2, ("tracker", "seeds") + labels, width)
    _print_notes(console, board, width)


def _print_rich_table(console, title: str, head, rows, n_fixed: int, keep: tuple[str, ...] | None, width) -> None:
    """One leaderboard table on ``console``: its first ``n_fixed`` columns as they are, the
    metrics as means (the intervals are in the files); ``keep`` (labels): only those
    columns, numbers right-aligned and whole, crashed cells short (listed below)."""
    from rich import box
    from rich.table import Table

    rows = [r[:n_fixed] + [c.split(" [")[0] for c in r[n_fixed:]] for r in rows]
    if keep is not None:
        head, rows = _narrow(head, rows, keep)
        rows = [[c.split(" (")[0] if h in ("seeds", "seqs") else ("crash" if c == "crashed" else c)
                 for h, c in zip(head, r)] for r in rows]
    t = Table(title=title, box=box.SIMPLE_HEAD, pad_edge=False)
    n_names = sum(1 for h in head if h in ("rank", "tracker", "seqs", "seeds", "scenario", "init", "sees",
                                           "status"))
    for j, h in enumerate(head):
        if j < n_names or keep is None:
            t.add_column(h, overflow="fold")
        else:
            t.add_column(h, justify="right", no_wrap=True)
    for r in rows:
        t.add_row(*r)
    console.print(t, width=width)


def _print_notes(console, board: dict, width) -> None:
    """The oracle-gate note, the protocol, the metric rules and the crashed runs, after the tables."""
    note = oracle_note(board)
    if note:
        console.print(note, markup=False, highlight=False, width=width)
    console.print(board["protocol"], markup=False, highlight=False, width=width)
    console.print(board["rules"], markup=False, highlight=False, width=width)
    for c in board["crashed"]:
        console.print(f"crashed: {c['tracker']} on {c['sequence']} at frame {c['frame']}: "
                      f"{c['error']}", markup=False, highlight=False, soft_wrap=True)  # one line each
