"""Leaderboard: attributes worked out by hand, aggregation over seeds with bootstrap
intervals, ranking, the written files and the printed rules."""
import csv
import io
import json
import math

import numpy as np
import pytest

from benchmarks import attributes, harness, leaderboard, metrics
from benchmarks.stats import bootstrap_mean_ci


def _box(cx, cy, w, h, ang_deg):
    th = math.radians(ang_deg)
    u = np.array([math.cos(th), math.sin(th)]) * w / 2
    v = np.array([-math.sin(th), math.cos(th)]) * h / 2
    c = np.array([cx, cy])
    return np.array([c - u - v, c + u - v, c + u + v, c - u + v])


def test_frame_attributes_by_hand():
    # 5 frames on a 64 x 64 image; frame 3 absent
    centers = np.array([[10.0, 32.0], [10.6, 32.8], [13.6, 36.8], [np.nan, np.nan], [60.0, 32.0]])
    corners = np.stack([_box(10, 32, 8, 4, 0), _box(10.6, 32.8, 8, 4, 0.5), _box(13.6, 36.8, 8, 4, 179.5),
                        np.full((4, 2), np.nan), _box(60, 32, 5, 5, 30)])
    rng = np.array([100.0, 149.9, 150.0, 900.0, 700.0])
    present = np.array([True, True, True, False, True])
    cov = np.zeros((5, 64, 64))
    cov[:, 30:34, 8:12] = 1.0
    cov[3] = 0
    sig = np.full((5, 64, 64), 0.5)   # per covered pixel: 16 * 0.5 = 8
    bg = np.full((5, 64, 64), 0.05)   # 16 * 0.05 = 0.8 -> SBR 10 (high)
    bg[1] = 1.0                       # 16 -> SBR 0.5 (low)
    bg[2] = 0.25                      # 4 -> SBR 2 (medium)
    a = attributes.frame_attributes(center_px=centers, corners_px=corners, true_range_m=rng,
                                     coverage=cov, signal_photons=sig, background_pe=bg,
                                     present=present, time_s=np.arange(5) * 0.1)
    assert list(a["range"]) == ["<150 m", "<150 m", "150-700 m", "", "700-1200 m"]
    # speed: frame 0 uses the next frame (1 px), 1: 1 px, 2: 5 px, 4: after a gap and no next -> undefined
    assert a["speed_px"][:3] == pytest.approx([1.0, 1.0, 5.0])
    assert np.isnan(a["speed_px"][3]) and np.isnan(a["speed_px"][4])
    assert list(a["speed"]) == ["moderate 0.5-2 px/f", "moderate 0.5-2 px/f", "fast >=2 px/f", "", ""]
    # attitude, 0.1 s apart: 0 -> 0.5 deg is 5 deg/s, 0.5 -> 179.5 deg a 1 deg turn (mod 180)
    # = 10 deg/s; constant aspect; frame 4 has no neighbour to compare with
    assert a["rotation_deg_s"][:3] == pytest.approx([5.0, 5.0, 10.0])
    assert a["aspect_rate_per_s"][:3] == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)
    turning = attributes.ATTITUDE_LABELS[1]
    assert list(a["attitude"]) == ["steady", "steady", turning, "", ""]
    # a yaw seen from the side: same angle, aspect 2 -> 8/4.4 in 0.1 s = ln(1.1)/0.1 = 0.95 /s
    b = attributes.frame_attributes(
        center_px=centers[:2], corners_px=np.stack([_box(10, 32, 8, 4, 0), _box(10, 32, 8, 4.4, 0)]),
        true_range_m=rng[:2], coverage=cov[:2], signal_photons=sig[:2], background_pe=bg[:2],
        present=present[:2], time_s=[0.0, 0.1])
    assert b["aspect_rate_per_s"] == pytest.approx([math.log(1.1) / 0.1] * 2)
    assert b["rotation_deg_s"] == pytest.approx([0.0, 0.0])
    assert list(b["attitude"]) == [turning, turning]
    # edge: x = 10 is 10.5 px from the left border (interior); x = 60 is 3.5 px from the right one
    assert a["edge_dist_px"][[0, 4]] == pytest.approx([10.5, 3.5])
    assert list(a["edge"]) == ["interior", "interior", "interior", "", "near edge <8 px"]
    assert a["sbr_value"][[0, 1, 2, 4]] == pytest.approx([10.0, 0.5, 2.0, 10.0])
    assert list(a["sbr"]) == ["high >=10", "low <1", "medium 1-10", "", "high >=10"]


def _run(drawn, tk, tmp_path, **kw):
    stores = [drawn("drawn-s0", n_frames=10, seed=0), drawn("drawn-s1", n_frames=10, seed=1),
              drawn("drawn-s2", n_frames=10, seed=2, absent=(4, 5)),
              drawn("far-s0", n_frames=10, name="far", range_m=900.0)]
    data = [harness.load_sequence(s) for s in stores]
    log = harness.evaluate(data, ["oracle", ("shift1", lambda: tk.ShiftedOracle(1.0)),
                                  ("always", tk.AlwaysReports), ("crash", tk.Crashes)],
                           tmp_path / "res")
    return data, log, leaderboard.build(log.results, data, suite="t")


def test_aggregation_over_seeds_and_ranking(drawn, tk, tmp_path):
    data, log, board = _run(drawn, tk, tmp_path)
    per = {(e["tracker"], e["scenario"]): e for e in board["per_scenario"]}
    e = per[("always", "drawn")]
    assert e["n_seeds"] == 3 and e["n_ok"] == 3
    sa = [r["summary"]["state_accuracy"] for r in log.results
          if r["tracker"] == "always" and r["sequence"]["scenario"] == "drawn"]
    assert sorted(sa) == pytest.approx([7 / 9, 1.0, 1.0])  # seed 2: 2 of 9 scored frames absent
    ci = bootstrap_mean_ci(sa)
    assert e["state_accuracy"] == pytest.approx({"mean": ci.mean, "low": ci.low, "high": ci.high, "n": 3})
    assert e["state_accuracy"]["mean"] == pytest.approx((7 / 9 + 2) / 3)
    assert per[("shift1", "drawn")]["cle_mean_px"] == pytest.approx({"mean": 1, "low": 1, "high": 1, "n": 3})
    assert per[("oracle", "far")]["n_seeds"] == 1
    assert per[("crash", "far")]["n_crashed"] == 1 and per[("crash", "far")]["precision_2px"] is None
    ranks = [e["tracker"] for e in board["overall"]]
    assert ranks == ["oracle", "always", "shift1", "crash"]  # AUC tie broken by state accuracy
    assert board["overall"][-1]["status"] == "crashed"
    init = {e["tracker"]: e["init_label"] for e in board["overall"]}
    assert init["oracle"].startswith("truth") and init["shift1"] == "true first box"


def test_attribute_breakdown_pools_present_scored_frames(drawn, tk, tmp_path):
    data, log, board = _run(drawn, tk, tmp_path)
    rows = {r["tracker"]: r for r in board["attributes"]["range"]["rows"]}
    # drawn seeds: 9 + 9 + 7 present scored frames at 100 m; far: 9 frames at 900 m
    assert rows["oracle"]["<150 m"]["n_frames"] == 25
    assert rows["oracle"]["700-1200 m"]["n_frames"] == 9
    assert rows["oracle"]["150-700 m"]["n_frames"] == 0
    assert rows["oracle"][">=1200 m"]["n_frames"] == 0
    # lock range: the oracle stays on target, so its farthest in-lock range per scenario
    lock = sorted(e["lock_range_m"]["mean"] for e in board["per_scenario"] if e["tracker"] == "oracle")
    assert lock == pytest.approx([100.0, 900.0], abs=1.0)
    assert rows["shift1"]["<150 m"]["precision_2px"] == 1.0
    assert rows["oracle"]["<150 m"]["average_overlap"] == pytest.approx(1.0)
    assert rows["crash"]["<150 m"]["n_frames"] == 0
    n_present = sum(int(d.present[1:].sum()) for d in data)
    for attr in ("speed", "edge", "sbr"):
        r = {x["tracker"]: x for x in board["attributes"][attr]["rows"]}["oracle"]
        assert sum(r[v]["n_frames"] for v in board["attributes"][attr]["values"]) <= n_present
    assert sum(rows["oracle"][v]["n_frames"] for v in board["attributes"]["range"]["values"]) == n_present
    c = board["curves"]["trackers"]["shift1"]
    t = np.asarray(board["curves"]["precision_thresholds_px"])
    assert c["precision"] == pytest.approx(np.where(t >= 1.0, 1.0, 0.0))


def test_written_files_and_printed_rules(drawn, tk, tmp_path):
    from rich.console import Console

    data, log, board = _run(drawn, tk, tmp_path)
    files = leaderboard.write(board, tmp_path / "out")
    md = files["md"].read_text()
    assert "## Overall" in md and "## By scenario" in md and "### true range" in md
    assert metrics.RULES.strip() in md  # the rules are printed with the results
    assert "starts from nothing" in md  # the protocol note on improved-meanshift
    j = json.loads(files["json"].read_text())  # strict JSON (no NaN)
    assert j["overall"][0]["tracker"] == "oracle" and j["rules"] == metrics.RULES
    rows = list(csv.DictReader(io.StringIO(files["csv"].read_text())))
    oracle_all = [r for r in rows if r["tracker"] == "oracle" and r["scenario"] == "ALL"][0]
    assert float(oracle_all["precision_2px"]) == 1.0 and oracle_all["rank"] == "1"
    assert {r["scenario"] for r in rows} == {"ALL", "drawn", "far"}
    assert files["attributes_csv"].read_text().startswith("attribute,value,tracker")
    buf = io.StringIO()
    leaderboard.print_table(board, console=Console(file=buf, width=220))
    text = buf.getvalue()
    assert "Leaderboard" in text and "oracle" in text and "crashed" in text
    assert "Metric rules" in text and "Absent frames" in text and "One-pass evaluation" in text


def test_terminal_table_fits_100_columns_and_wide_prints_every_column(drawn, tk, tmp_path):
    from rich.console import Console

    stores = [drawn("elf4_recede_100m_1500m_10kw-s0", n_frames=8, name="elf4_recede_100m_1500m_10kw"),
              drawn("elf4_crossing_drones-s1", n_frames=8, name="elf4_crossing_drones", seed=1)]
    data = [harness.load_sequence(s) for s in stores]
    log = harness.evaluate(data, ["oracle", ("improved-meanshift-like-name", lambda: tk.ShiftedOracle(1.0)),
                                  ("crash", tk.Crashes)], tmp_path / "res")
    board = leaderboard.build(log.results, data, suite="t")

    def printed(**kw):
        buf = io.StringIO()
        leaderboard.print_table(board, console=Console(file=buf, width=220), **kw)
        return buf.getvalue()

    text = printed()
    assert max(len(line) for line in text.splitlines()) <= leaderboard.TERMINAL_COLUMNS
    tables = text.split("One-pass evaluation")[0]
    for label in ("rank", "tracker", "P@2px", "AUC", "AO", "CLE px", "size mm", "FPS"):
        assert label in tables, label
    for label in ("lock m", "in view", "on tgt", "size<25mm"):
        assert label not in tables, label
    assert "elf4_recede_100m_1500m_10kw (mean over seeds; gate" in tables and " crash " in tables and "Absent frames" in text
    assert "leaderboard.md/.csv/.json" in tables
    wide = printed(wide=True)
    assert max(len(line) for line in wide.splitlines()) > leaderboard.TERMINAL_COLUMNS
    for label in ("lock m", "in view", "on tgt", "size<25mm", "init"):
        assert label in wide.split("One-pass evaluation")[0], label


def test_fmt_ci():
    assert leaderboard.fmt_ci(None) == "-"
    assert leaderboard.fmt_ci({"mean": 0.5, "low": 0.25, "high": 0.75, "n": 3}) == "0.500 [0.250, 0.750]"
    assert leaderboard.fmt_ci({"mean": 0.5, "low": 0.5, "high": 0.5, "n": 1}) == "0.500"


# ------------------------------------------------------------ truth boxes and ranking

class _OffCentre:
    """The truth box moved 2.5 px: the right size, the wrong place (P@2px 0, AO ~0.5)."""

    needs_box = True

    def init(self, frame, box=None):
        return self.update(frame)

    def update(self, frame):
        from tracker.base import TrackState

        t = frame.truth
        if not t.visible:
            return TrackState.lost_state()
        k = np.asarray(t.corners_body_px) + [2.5, 0.0]
        return TrackState(k.mean(axis=0), k, None, False, 1.0)


class _BigBox:
    """The right centre and a box twice the size (P@2px 1, AO 0.25), body size estimate."""

    needs_box = True

    def init(self, frame, box=None):
        _BigBox.first_box = None if box is None else np.asarray(box, float)
        return self.update(frame)

    def update(self, frame):
        from tracker.base import TrackState

        t = frame.truth
        if not t.visible:
            return TrackState.lost_state()
        k = np.asarray(t.corners_body_px)
        c = k.mean(axis=0)
        return TrackState(c, c + 2.0 * (k - c), np.asarray(t.size_body_m), False, 1.0)


def test_ranking_follows_centre_error_then_size(drawn, tmp_path):
    store = drawn("drawn-s0", n_frames=10)
    data = harness.load_sequence(store)
    log = harness.evaluate([data], [("off-centre", _OffCentre), ("big-box", _BigBox)], tmp_path / "r")
    board = leaderboard.build(log.results, [data])
    rows = {e["tracker"]: e for e in board["overall"]}
    assert rows["big-box"]["precision_2px"]["mean"] == 1.0 and rows["off-centre"]["precision_2px"]["mean"] == 0.0
    assert rows["big-box"]["average_overlap"]["mean"] == pytest.approx(0.25)
    assert rows["off-centre"]["success_auc"]["mean"] > rows["big-box"]["success_auc"]["mean"]
    assert [e["tracker"] for e in board["overall"]] == ["big-box", "off-centre"]  # centre error first
    assert rows["big-box"]["size_err_body_mm"]["mean"] == pytest.approx(0.0)
    by_auc = leaderboard.build(log.results, [data], rank_by="AUC")
    assert [e["tracker"] for e in by_auc["overall"]] == ["off-centre", "big-box"]
    assert by_auc["ranking"].startswith("Ranked by success_auc (--rank-by)")
    md = leaderboard.to_markdown(board)
    assert "Truth box: **body" in md
    table_end = md.index("## By scenario")
    assert md.rindex(board["ranking"], 0, table_end) > md.index("| rank |")  # the rule under the table
    with pytest.raises(ValueError, match="rank-by: unknown column 'speed'"):
        leaderboard.build(log.results, [data], rank_by="speed")
    # the figures' curves average the sequences as the table does
    cur = board["curves"]["trackers"]["big-box"]
    assert np.mean(cur["success"]) == pytest.approx(rows["big-box"]["success_auc"]["mean"])


def test_truth_choice_scores_and_initialises_with_that_box(drawn, tmp_path, cli):
    """A store whose deployed box is wider than its body (propeller discs): the scored box
    and the first box handed to a tracker follow --truth."""
    def wider(i, arrays):  # deployed: 1.6 x wider along x
        k = arrays["corners_px"]
        c = k.mean(axis=0, keepdims=True)
        arrays["corners_px"] = c + (k - c) * [1.6, 1.0]

    store = drawn("drawn-s0", n_frames=8, path_fn=lambda i: ((20.0 + i, 30.0), 0.0), edit=wider)
    res = {}
    for truth in ("body", "deployed"):
        data = harness.load_sequence(store, truth=truth)
        rec = harness.track_sequence(harness.TrackerSpec("big-box", _BigBox), data)
        np.testing.assert_allclose(_BigBox.first_box, data.boxes[truth][0])
        oracle = harness.track_sequence(harness.resolve_trackers(["oracle"])[0], data)
        assert oracle["summary"]["average_overlap"] == pytest.approx(1.0)
        res[truth] = leaderboard.build([rec, oracle], [data])
        assert res[truth]["truth"] == truth
    big = {t: {e["tracker"]: e for e in b["overall"]}["big-box"] for t, b in res.items()}
    assert big["body"]["average_overlap"]["mean"] == pytest.approx(0.25)
    assert big["deployed"]["average_overlap"]["mean"] == pytest.approx(1.6 / 4)  # inside the 2 x 2 box
    r = cli("bench", "--sequence", store, "--trackers", "oracle", "--truth", "hull", "--out", tmp_path / "o")
    assert r.returncode == 2 and r.stderr.startswith("error: --truth")


def _rows(table: dict) -> tuple[list[dict], list[dict]]:
    """Overall and per-sequence rows of ``table`` ({tracker: [(P@2px, CLE), ...] per sequence})."""
    per_seq, overall = [], []
    for name, vals in table.items():
        for i, (p, c) in enumerate(vals):
            per_seq.append({"tracker": name, "sequence": f"s{i}", "status": "ok",
                            "precision_2px": p, "cle_mean_px": c, "size_err_body_mm": None})
        overall.append({"tracker": name, "n_ok": len(vals), "n_sequences": len(vals),
                        "precision_2px": {"mean": float(np.mean([p for p, _ in vals]))},
                        "cle_mean_px": {"mean": float(np.mean([c for _, c in vals]))},
                        "size_err_body_mm": None})
    return overall, per_seq


def test_ranking_tiers_are_differences_beyond_chance():
    # B is 0.025 below A on P@2px from one sequence of four: the paired bootstrap interval
    # of the mean difference, [0, 0.1 x 3/4 ...], includes 0, a tie, broken by CLE (B's 0.5 px
    # beats A's 2 px); C is below both on every sequence: a tier of its own, whatever its CLE.
    overall, per_seq = _rows({"A": [(1.0, 2.0)] * 4, "B": [(1.0, 0.5)] * 3 + [(0.9, 0.5)],
                              "C": [(0.5, 0.1)] * 4})
    ranked = leaderboard.rank_in_tiers(overall, per_seq, leaderboard.DEFAULT_RANKING)
    assert [(e["tracker"], e["tier"], e["rank"]) for e in ranked] == [("B", 1, 1), ("A", 1, 2), ("C", 2, 3)]
    assert leaderboard.tiers_line(ranked) == "Tiers: 1 = B, A; 2 = C."
    # one sequence: its difference is the interval, so any difference separates the tiers
    overall, per_seq = _rows({"A": [(1.0, 2.0)], "B": [(0.9, 0.5)], "C": [(1.0, 1.0)]})
    ranked = leaderboard.rank_in_tiers(overall, per_seq, leaderboard.DEFAULT_RANKING)
    assert [(e["tracker"], e["tier"]) for e in ranked] == [("C", 1), ("A", 1), ("B", 2)]
    # a difference on every sequence but below the practical difference (0.01) is a tie
    overall, per_seq = _rows({"A": [(1.0, 2.0)] * 4, "B": [(0.995, 0.5)] * 4, "C": [(0.98, 0.1)] * 4})
    ranked = leaderboard.rank_in_tiers(overall, per_seq, leaderboard.DEFAULT_RANKING)
    assert [(e["tracker"], e["tier"]) for e in ranked] == [("B", 1), ("A", 1), ("C", 2)]
