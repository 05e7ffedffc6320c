"""claims.md / claims.json: every measured cell comes from the sequences (change a sequence
and the cell changes; the paper column does not), spread over seeds is the bootstrap of
the per-seed values, and the criteria decide on numbers worked out by hand."""
import json
import math

import numpy as np
import pytest

from benchmarks import claims, harness
from benchmarks.stats import bootstrap_mean_ci

HOVER = "elf4_hover_100m"
LONG = "elf4_long_range"


def _by_id(c):
    return {e["id"]: e for e in c["claims"]}


def _hover_store(drawn, name="hover-s0", **kw):
    kw.setdefault("n_frames", 10)
    return drawn(name, **kw)


def test_measured_cells_come_from_the_run_and_change_with_the_input(drawn):
    clean = _hover_store(drawn, "clean-s0", background=0.5)
    noisy = _hover_store(drawn, "noisy-s0", background=40.0, amplitude=30.0)
    a = claims.evaluate({HOVER: [clean]})
    b = claims.evaluate({HOVER: [noisy]})
    ea, eb = _by_id(a), _by_id(b)
    for cid in ("tracking_centre_below_2px", "wc_beats_max_value", "size_error_w_below_25mm"):
        assert ea[cid]["paper"] == eb[cid]["paper"]  # the typed-in column
        assert ea[cid]["measured"]["mean"] != eb[cid]["measured"]["mean"], cid
    # the measured CLE is the harness's own summary of the same tracker on the same store
    for store, e in ((clean, ea), (noisy, eb)):
        d = harness.load_sequence(store)
        rec = harness.track_sequence(harness.resolve_trackers(["improved-meanshift"])[0], d)
        assert e["tracking_centre_below_2px"]["measured"]["mean"] == pytest.approx(
            rec["summary"]["cle_mean_px"])
    # and claims.md is regenerated from them
    md_a, md_b = claims.to_markdown(a), claims.to_markdown(b)
    row = lambda md: next(ln for ln in md.splitlines() if "`wc_beats_max_value`" in ln)  # noqa: E731
    assert row(md_a) != row(md_b)
    assert claims.measured_cell(ea["wc_beats_max_value"]) in row(md_a)


def test_centre_claims_worked_out_from_the_methods(drawn):
    from tracker.centers import max_value, weighted_centroid
    from tracker.region import target_region

    store = _hover_store(drawn, background=6.0)
    e = _by_id(claims.evaluate({HOVER: [store]}))
    d = harness.load_sequence(store)
    err_wc, err_max = [], []
    for f in d.frames:
        reg = target_region(f.intensity)
        err_wc.append(math.dist(weighted_centroid(f.intensity, reg), f.truth.center_px))
        err_max.append(math.dist(max_value(f.intensity, reg), f.truth.center_px))
    assert e["wc_beats_max_value"]["measured"]["mean"] == pytest.approx(np.mean(err_max) - np.mean(err_wc))
    assert e["centre_wc_below_2px"]["measured"]["mean"] == pytest.approx(np.mean(np.array(err_wc) < 2))
    assert e["wc_beats_max_value"]["holds"] is bool(np.mean(err_max) > np.mean(err_wc))


def test_spread_over_seeds_is_the_bootstrap_of_the_per_seed_values(drawn):
    stores = [_hover_store(drawn, f"hover-s{s}", seed=s, background=8.0) for s in (0, 1, 2)]
    e = _by_id(claims.evaluate({HOVER: stores}))["tracking_centre_below_2px"]
    assert e["sequences"] == ["hover-s0", "hover-s1", "hover-s2"]
    assert len(set(e["per_seed"])) == 3
    ci = bootstrap_mean_ci(e["per_seed"])
    assert e["measured"] == pytest.approx({"mean": ci.mean, "low": ci.low, "high": ci.high, "n": 3})
    assert e["measured"]["low"] <= e["measured"]["mean"] <= e["measured"]["high"]
    assert e["note"] is None or "straddles" in e["note"]


def test_first_frame_claims_and_table1(drawn):
    from sim.sequence import open_sequence

    store = _hover_store(drawn, path_fn=lambda i: ((30.0, 31.0), 0.0), background=0.3, amplitude=80.0)
    c = claims.evaluate({HOVER: [store]})
    e = _by_id(c)
    (t1,) = c["table1"]["measured"]
    assert e["first_frame_range_51m"]["measured"]["mean"] == pytest.approx(t1["range_m"])
    assert e["first_frame_range_51m"]["holds"] is False  # the drawn target is at 100 m
    w_err = abs(t1["size_mm"][0] - t1["body_mm"][0])
    assert e["first_frame_size_error_w_below_25mm"]["measured"]["mean"] == pytest.approx(w_err)
    # body size of the drawn store = its ellipse axes (10 x 6 px) at 100 m
    pix_mm = 1e3 * math.radians(open_sequence(store)[0].ifov_deg) * 100.0
    assert t1["body_mm"] == pytest.approx([10 * pix_mm, 6 * pix_mm], rel=1e-6)
    assert c["table1"]["paper"]["size_mm"] == [298.9, 195.5]
    assert e["first_frame_size_error_w_below_25mm"]["paper"] == "9.4 mm (298.9 - 289.5)"


def test_long_range_detection_and_geometry(drawn):
    bright = drawn("far-bright-s0", n_frames=6, range_m=800.0, amplitude=60.0, background=0.5)
    dark = drawn("far-dark-s0", n_frames=6, range_m=800.0, amplitude=0.0, background=0.5)
    eb = _by_id(claims.evaluate({LONG: [bright]}))
    ed = _by_id(claims.evaluate({LONG: [dark]}))
    k = "single_pixel_detected_beyond_700m"
    assert eb[k]["measured"]["mean"] == 1.0 and eb[k]["holds"] is True and eb[k]["why"] is None
    assert ed[k]["measured"]["mean"] == 0.0 and ed[k]["holds"] is False
    assert "SNR 0" in ed[k]["why"] and "10 W peak" in ed[k]["why"]
    # a 10 x 6 px ellipse covers pi * 5 * 3 px: far more than one pixel
    g = eb["target_within_one_pixel_beyond_700m"]
    assert g["measured"]["mean"] == pytest.approx(math.pi * 5 * 3, rel=0.02)
    assert g["holds"] is False
    assert eb["tracks_between_700m_and_1200m"]["holds"] is True
    assert ed["tracks_between_700m_and_1200m"]["holds"] is False
    assert "reports no target in 100%" in ed["tracks_between_700m_and_1200m"]["why"]


def test_loss_beyond_1200m(drawn):
    lost = drawn("lost-s0", n_frames=12, range_m=1300.0, amplitude=0.0)
    kept = drawn("kept-s0", n_frames=12, range_m=1300.0, amplitude=60.0)
    el = _by_id(claims.evaluate({LONG: [lost]}))["lost_within_few_frames_beyond_1200m"]
    ek = _by_id(claims.evaluate({LONG: [kept]}))["lost_within_few_frames_beyond_1200m"]
    assert el["measured"]["mean"] == 0.0 and el["holds"] is True  # nothing to track: lost at once
    assert ek["measured"]["mean"] == 12.0 and ek["holds"] is False  # tracked to the end
    assert "never lost" in ek["why"]


def test_claims_without_their_scene_are_not_measured(drawn, tmp_path):
    c = claims.evaluate({HOVER: [_hover_store(drawn)]})
    e = _by_id(c)
    for cid in ("single_pixel_detected_beyond_700m", "hough_deviates_at_fov_edge"):
        assert e[cid]["measured"] is None and e[cid]["holds"] is None
        assert e[cid]["why"].startswith("not measured: the suite holds none of")
    files = claims.write(c, tmp_path)
    back = json.loads(files["claims_json"].read_text())  # strict JSON (no NaN)
    assert [x["id"] for x in back["claims"]] == [x.id for x in claims.CLAIMS]
    md = files["claims_md"].read_text()
    assert sum(1 for ln in md.splitlines() if ln.startswith("| ") and "`" in ln) == len(claims.CLAIMS)
    assert "\\|W_est - W_fuselage\\|" in md  # pipes in a cell escaped, table intact


def test_stores_given_as_paths_find_their_scene(drawn):
    from sim.store import read_meta

    store = _hover_store(drawn, name="x-s0")
    c = claims.evaluate([store])  # scene from the store: the drawn scenario's name
    assert read_meta(store)["name"] == "drawn"
    assert all(e["holds"] is None for e in c["claims"])  # no claim is about scene "drawn"


def test_tracks_every_frame_and_why_it_stops(drawn):
    bright = _hover_store(drawn, "bright-s0", amplitude=60.0, background=0.5)
    faint = _hover_store(drawn, "faint-s0", amplitude=1.0, background=2.0)
    eb = _by_id(claims.evaluate({HOVER: [bright]}))["tracks_every_frame"]
    ef = _by_id(claims.evaluate({HOVER: [faint]}))["tracks_every_frame"]
    assert eb["measured"]["mean"] == 1.0 and eb["holds"] is True
    assert ef["measured"]["mean"] == 0.0 and ef["holds"] is False
    # the 'why' quotes the drone's peak against the background, measured on those frames
    assert "reports no target in 100%" in ef["why"] and "too faint" in ef["why"]


def test_profile_scenes_stand_for_their_paper_scene():
    """A paper-profile scene and its reduced ``_fast`` variant are measured and drawn as the
    paper scene they stand for; the oracle-gate twin is not (it is a comparison run)."""
    from benchmarks.figures import FIGURES

    assert claims._base_scene("paper_profile/elf4_long_range_fast") == "elf4_long_range"
    assert claims._base_scene("paper_profile/elf4_hover_100m") == "elf4_hover_100m"
    assert claims._base_scene("elf4_long_range_fast") == "elf4_long_range_fast"
    long_claims = [c for c in claims.CLAIMS if "elf4_long_range" in c.scenes]
    assert long_claims and all("paper_profile/elf4_long_range_fast" in c.scenes for c in long_claims)
    fig = FIGURES["fig22_789m"].scenes
    assert fig[:2] == ("elf4_long_range", "elf4_recede_100m_1500m")   # the paper scenes first
    assert "paper_profile/elf4_long_range_fast" in fig
    assert not any("oracle_gate" in s for c in claims.CLAIMS for s in c.scenes) and not any("oracle_gate" in s for s in fig)
