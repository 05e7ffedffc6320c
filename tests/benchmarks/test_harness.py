"""One-pass harness on drawn stores whose answer is known: the oracle is perfect, the
absent-frame rule costs exactly what it says, reruns skip finished pairs, crashes are
isolated, the protocol hands out the right first box."""
import json

import numpy as np
import pytest

import benchmarks
from benchmarks import boxes, harness


def _summary(log, name, seq):
    (rec,) = [r for r in log.results if r["tracker"] == name and r["sequence"]["id"] == seq]
    return rec


def test_oracle_is_perfect_and_not_a_registered_tracker(drawn, tmp_path):
    import tracker.base

    store = drawn("drawn-s0", n_frames=12)
    log = harness.evaluate([harness.load_sequence(store)], ["oracle"], tmp_path / "res")
    s = _summary(log, "oracle", "drawn-s0")["summary"]
    assert s["n_frames"] == 11  # frame 0 initialises, frames 1..11 are scored
    assert s["cle_mean_px"] == 0.0 and s["cle_median_px"] == 0.0
    assert s["precision_2px"] == 1.0
    assert s["average_overlap"] == pytest.approx(1.0, abs=1e-12)
    assert s["success_auc"] == pytest.approx(20 / 21)  # IoU > 1 never holds (metrics.RULES)
    assert s["state_accuracy"] == pytest.approx(1.0)
    assert s["size_err_w_body_mm"] == 0.0 and s["size_under_25mm_body"] == 1.0
    assert s["track_loss_frame"] is None
    assert harness.ORACLE not in tracker.base.names()
    import tracker as tracker_pkg

    if hasattr(tracker_pkg, "names"):
        assert harness.ORACLE not in tracker_pkg.names()


def test_reporting_on_absent_frames_costs_exactly_the_rule(drawn, tk, tmp_path):
    # 20 frames, init on frame 0, 19 scored; 4 of them absent (5..8).
    store = drawn("drawn-s0", n_frames=20, absent=(5, 6, 7, 8))
    log = harness.evaluate([harness.load_sequence(store)],
                           ["oracle", ("always", tk.AlwaysReports)], tmp_path / "res")
    o = _summary(log, "oracle", "drawn-s0")["summary"]
    a = _summary(log, "always", "drawn-s0")["summary"]
    assert o["n_present"] == a["n_present"] == 15
    # present frames: IoU 1 for both; absent frames: 1 for "no target", 0 for a report
    assert o["state_accuracy"] == pytest.approx(19 / 19)
    assert a["state_accuracy"] == pytest.approx(15 / 19)
    # absent frames are excluded from everything else: identical centre and overlap scores
    for k in ("cle_mean_px", "precision_2px", "average_overlap", "success_auc"):
        assert a[k] == pytest.approx(o[k])


def test_shifted_oracle_scores_worked_out_by_hand(drawn, tk, tmp_path):
    # axis-aligned 10 x 6 px box shifted by 1 px along its width: IoU = (10-1)/(10+1)
    store = drawn("drawn-s0", n_frames=8, path_fn=lambda i: ((20.0 + i, 30.0), 0.0))
    log = harness.evaluate([harness.load_sequence(store)], [("shift1", lambda: tk.ShiftedOracle(1.0))],
                           tmp_path / "res")
    s = _summary(log, "shift1", "drawn-s0")["summary"]
    assert s["cle_mean_px"] == pytest.approx(1.0)
    assert s["precision_2px"] == 1.0
    assert s["average_overlap"] == pytest.approx(9 / 11)
    # IoU 9/11 = 0.818 > t for t = 0, 0.05, ..., 0.80: 17 of 21 thresholds
    assert s["success_auc"] == pytest.approx(17 / 21)
    assert s["size_err_w_body_mm"] != s["size_err_w_body_mm"]  # NaN: no size estimate


def test_protocol_first_box_and_frames_before_the_target(drawn, tk, tmp_path):
    seen = {}

    class Recorder:
        needs_box = True

        def init(self, frame, box=None):
            seen["frame"], seen["box"] = frame.index, np.asarray(box)
            seen["hist_shape"] = frame.histogram.shape  # lazily read from the store
            return self.update(frame)

        def update(self, frame):
            return harness.OracleTracker().update(frame)

    store = drawn("drawn-s0", n_frames=10, absent=(0, 1))
    data = harness.load_sequence(store)
    log = harness.evaluate([data], [("rec", Recorder), ("nobox", tk.NoBox)], tmp_path / "res")
    assert data.init_frame == 2 and seen["frame"] == 2
    np.testing.assert_array_equal(seen["box"], data.corners_px[2])
    assert seen["hist_shape"] == (64, 64, 10)
    assert tk.NoBox.seen_box is None  # improved-meanshift-style trackers get no box
    rec = _summary(log, "rec", "drawn-s0")
    assert rec["init"] == "true-box" and _summary(log, "nobox", "drawn-s0")["init"] == "none"
    assert rec["init_frame"] == 2 and rec["scored_from"] == 3
    assert rec["frames"]["lost"][:2] == [True, True] and rec["frames"]["time_s"][:2] == [None, None]
    assert all(t is not None and t >= 0 for t in rec["frames"]["time_s"][2:])
    assert rec["summary"]["n_frames"] == 7 and rec["summary"]["fps"] > 0


def test_result_files_layout(drawn, tmp_path):
    store = drawn("drawn-s0", n_frames=6, absent=(3,))
    harness.evaluate([harness.load_sequence(store)], ["oracle"], tmp_path / "res")
    d = tmp_path / "res" / "oracle"
    assert sorted(p.name for p in d.iterdir()) == ["drawn-s0.json", "drawn-s0.txt", "drawn-s0_state.txt",
                                                   "drawn-s0_time.txt"]
    text = (d / "drawn-s0.json").read_text()
    assert "NaN" not in text  # strict JSON
    rec = json.loads(text)
    assert rec["format"] == "gmapd-track-result" and rec["status"] == "ok"
    assert len(rec["frames"]["center_px"]) == 6 and rec["frames"]["center_px"][3] is None
    lines = (d / "drawn-s0.txt").read_text().splitlines()
    assert len(lines) == 6 and lines[3] == "0,0,0,0"  # no target: a miss for the toolkits
    states = boxes.read_states(d / "drawn-s0_state.txt")
    assert states.shape == (6, 12) and np.isnan(states[3]).all() and np.isfinite(states[4, :10]).all()
    assert len((d / "drawn-s0_time.txt").read_text().splitlines()) == 6
    assert not list(d.glob(".*tmp"))


def test_rerun_skips_finished_pairs(drawn, tk, tmp_path):
    calls = {"n": 0}  # calls in this process: jobs=1

    class Counting(tk.ShiftedOracle):
        def init(self, frame, box=None):
            calls["n"] += 1
            return super().init(frame, box)

    stores = [drawn("drawn-s0", n_frames=6), drawn("drawn-s1", n_frames=6, seed=1)]
    trk = ["oracle", ("counting", Counting)]
    first = benchmarks.run(sequences=stores, trackers=trk, out=tmp_path / "out", plots=False,
                           report=False, progress=False, jobs=1)
    assert calls["n"] == 2 and len(first.ran) == 4 and first.skipped == []
    res = tmp_path / "out" / "results"
    mtimes = {p: p.stat().st_mtime_ns for p in res.rglob("*.json")}
    second = benchmarks.run(sequences=stores, trackers=trk, out=tmp_path / "out", plots=False,
                            report=False, progress=False, jobs=1)
    assert calls["n"] == 2 and second.ran == []
    assert sorted(second.skipped) == sorted(first.ran)
    assert {p: p.stat().st_mtime_ns for p in res.rglob("*.json")} == mtimes
    assert second.board["overall"] == first.board["overall"]  # same scores from the files
    # a changed store (new fingerprint) or force reruns
    forced = benchmarks.run(sequences=stores[:1], trackers=trk, out=tmp_path / "out", plots=False,
                            report=False, progress=False, force=True, jobs=1)
    assert calls["n"] == 3 and len(forced.ran) == 2


def test_half_written_result_is_not_finished(drawn, tmp_path):
    store = drawn("drawn-s0", n_frames=6)
    data = harness.load_sequence(store)
    path = harness.result_path(tmp_path / "res", "oracle", "drawn-s0")
    path.parent.mkdir(parents=True)
    path.write_text('{"format": "gmapd-track-result", "status": "ok", "fram')  # killed mid-write
    log = harness.evaluate([data], ["oracle"], tmp_path / "res")
    assert log.ran == [("oracle", "drawn-s0")]


def test_crashing_tracker_is_isolated(drawn, tk, tmp_path):
    class BadState:
        needs_box = False

        def init(self, frame, box=None):
            return self.update(frame)

        def update(self, frame):
            from tracker.base import TrackState
            return TrackState(np.zeros(3), None, None, False, 1.0)  # centre of shape (3,)

    def broken_constructor():
        raise ImportError("missing dependency")

    stores = [drawn("drawn-s0", n_frames=8), drawn("drawn-s1", n_frames=8, seed=1)]
    res = benchmarks.run(sequences=stores, out=tmp_path / "out", plots=False, report=True,
                         progress=False,
                         trackers=[("crash", tk.Crashes), "oracle", ("badstate", BadState),
                                   ("noctor", broken_constructor)])
    assert sorted(res.log.crashed) == sorted(
        (n, s) for n in ("crash", "badstate", "noctor") for s in ("drawn-s0", "drawn-s1"))
    rec = harness.read_result(tmp_path / "out" / "results" / "crash" / "drawn-s0.json")
    assert rec["status"] == "crashed" and rec["summary"] is None
    assert rec["error"]["frame"] == 3 and rec["error"]["type"] == "RuntimeError"
    assert "boom at frame 3" in rec["error"]["traceback"]
    assert rec["frames"]["center_px"][2] is not None and rec["frames"]["center_px"][3] is None
    assert harness.read_result(tmp_path / "out" / "results" / "noctor" / "drawn-s0.json")["error"]["frame"] == -1
    board = {e["tracker"]: e for e in res.board["overall"]}
    assert board["oracle"]["status"] == "ok" and board["oracle"]["rank"] == 1
    assert board["crash"]["status"] == "crashed"
    assert board["oracle"]["average_overlap"]["mean"] == pytest.approx(1.0)
    md = (tmp_path / "out" / "leaderboard.md").read_text()
    assert "| crash |" in md and "boom at frame 3" in md
    assert "crashed" in (tmp_path / "out" / "report.html").read_text()
    # a crashed pair is run again on the next run (the tracker may have been fixed)
    again = benchmarks.run(sequences=stores, out=tmp_path / "out", plots=False, report=False,
                           progress=False, trackers=[("crash", tk.Crashes), "oracle"])
    assert sorted(again.ran) == [("crash", "drawn-s0"), ("crash", "drawn-s1")]


def test_unknown_tracker_is_an_input_error():
    with pytest.raises(ValueError, match="unknown tracker 'nosuch'.*oracle"):
        harness.resolve_trackers(["nosuch"])
    with pytest.raises(ValueError, match="given twice"):
        harness.resolve_trackers(["oracle", "oracle"])
    with pytest.raises(ValueError, match="file name"):
        harness.TrackerSpec("a/b", lambda: None)


def test_cli_bench_and_track(drawn, cli, tmp_path):
    store = drawn("drawn-s0", n_frames=8)
    r = cli("bench", "--sequence", store, "--trackers", "oracle", "--out", tmp_path / "out")
    assert r.returncode == 0, r.stderr
    assert "Metric rules" in r.stdout and "oracle" in r.stdout
    for name in ("leaderboard.md", "leaderboard.csv", "leaderboard.json", "report.html",
                 "results/oracle/drawn-s0.json", "plots/precision.png"):
        assert (tmp_path / "out" / name).is_file(), name
    r = cli("bench", "--sequence", store, "--trackers", "oracle", "--out", tmp_path / "out")
    assert r.returncode == 0 and "cached, not run" in r.stderr
    r = cli("track", store, "--tracker", "oracle", "--out", tmp_path / "t" / "o.json")
    assert r.returncode == 0, r.stderr
    assert "precision_2px" in r.stdout and (tmp_path / "t" / "o.txt").is_file()
    assert json.loads((tmp_path / "t" / "o.json").read_text())["summary"]["precision_2px"] == 1.0
    for args, needle in ((("bench", "--sequence", store, "--trackers", "nosuch", "--out", tmp_path / "x"),
                          "unknown tracker 'nosuch'"),
                         (("track", tmp_path / "nowhere", "--tracker", "oracle"), "does not exist"),
                         (("bench", "--seeds", "a,b", "--out", tmp_path / "x"), "--seeds"),
                         (("bench", "--sequence", store, "--jobs", "0", "--out", tmp_path / "x"), "--jobs"),
                         (("bench", "--sequence", store, "--jobs", "-1", "--out", tmp_path / "x"), "--jobs")):
        r = cli(*args)
        assert r.returncode == 2, (args, r.stderr)
        assert r.stderr.startswith("error: ") and needle in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x" / "leaderboard.md").exists()


def test_suite_sequences_are_simulated_once(tk, tmp_path, monkeypatch):
    """A suite's (scene, seed) pairs become stores <scene>-s<seed> under --data, simulated
    only when missing; a store holding another sequence is refused. (The simulation is
    stood in for by drawn stores carrying the real scenario's record.)"""
    from benchmarks import bench
    from sim.simulate import store_record
    from sim.store import StoreError

    calls = []

    def fake_simulate(scn, out, *, resume=False, progress=True, **kw):
        calls.append((scn.name, scn.run.seed, scn.run.frames, resume))
        tk.make_store(out, n_frames=scn.run.frames, seed=scn.run.seed, name=scn.name, scn=scn,
                      record=store_record(scn))

    monkeypatch.setattr(bench, "simulate_scenario", fake_simulate)
    kw = dict(suite="default", trackers=["oracle"], out=tmp_path / "out", frames=3, seeds=[0],
              plots=False, report=False, progress=False)
    first = benchmarks.run(**kw)
    ids = sorted(s for _, s in first.ran)
    assert ids == sorted(["elf4_hover_100m-s0", "elf4_fov_edge-s0", "elf4_turn_left-s0",
                          "elf4_turn_right-s0", "elf4_long_range-s0"])
    assert sorted(c[0] for c in calls) == sorted(i[:-3] for i in ids)
    assert all(c[1:] == (0, 3, False) for c in calls)
    assert (tmp_path / "out" / "sequences" / "elf4_hover_100m-s0" / "zarr.json").is_file()
    assert {e["scenario"] for e in first.board["per_scenario"]} == {i[:-3] for i in ids}
    second = benchmarks.run(**kw)
    assert len(calls) == 5 and second.ran == [] and len(second.skipped) == 5
    with pytest.raises(StoreError, match="holds a different sequence"):
        benchmarks.run(**{**kw, "frames": 4})


def test_end_to_end_on_a_simulated_sequence(tmp_path):
    """A few frames of a real simulated sequence: every registered tracker runs (or is
    isolated), the oracle is perfect, the outputs and the OTB round trip exist."""
    import tracker
    from sim import catalog
    from sim.simulate import simulate

    from benchmarks import importer

    store = tmp_path / "elf4_hover_100m-s0"
    simulate(catalog.load("elf4_hover_100m"), store, frames=4, seed=0, progress=False)
    res = benchmarks.run(sequences=[store], trackers=["oracle", *tracker.names()],
                         out=tmp_path / "out", progress=False)
    assert sorted(res.ran) == sorted((n, store.name) for n in ["oracle", *tracker.names()])
    by = {r["tracker"]: r for r in res.log.results}
    s = by["oracle"]["summary"]
    assert s["n_frames"] == 3 and s["n_present"] == 3
    assert s["cle_mean_px"] == 0.0 and s["precision_2px"] == 1.0
    assert s["average_overlap"] == pytest.approx(1.0) and s["state_accuracy"] == pytest.approx(1.0)
    assert res.board["overall"][0]["tracker"] == "oracle"
    for name in tracker.names():
        assert by[name]["status"] in ("ok", "crashed")
        assert by[name]["init"] == ("true-box" if tracker.create(name).needs_box else "none")
    for f in ("md", "csv", "json", "report", "precision", "success"):
        assert res.files[f].is_file(), f
    data = harness.load_sequence(store)
    imported = {r["tracker"]: r for r in importer.import_results(tmp_path / "out" / "results", [data])}
    for name, r in by.items():
        if r["status"] == "ok":
            assert imported[name]["summary"]["n_reported"] == r["summary"]["n_reported"]


class _SeesHistogram:
    """Reads the frame's TDC histogram: its centre is the pixel with the most detections in
    the histogram; ``writes`` tries to change the array it was handed."""

    needs_box = True
    sees = ("intensity", "histogram")

    def __init__(self, writes=False):
        self.writes = writes

    def init(self, frame, box=None):
        return self.update(frame)

    def update(self, frame):
        h = frame.histogram
        if self.writes:
            h[0, 0, 0] = 1
        y, x = np.unravel_index(np.argmax(h.sum(-1)), h.shape[:2])
        return harness.TrackState(np.array([float(x), float(y)]), None, None, False, 1.0)


def test_one_pass_reads_each_histogram_once_for_every_tracker(drawn, tk, tmp_path, monkeypatch):
    from sim.sequence import Sequence

    store = drawn("drawn-s0", n_frames=9)
    data = harness.load_sequence(store)
    reads = []
    real = Sequence._frame_array

    def counting(self, name, i):
        if name == "histogram":
            reads.append(i)
        return real(self, name, i)

    monkeypatch.setattr(Sequence, "_frame_array", counting)
    specs = [("hist-a", _SeesHistogram), ("hist-b", _SeesHistogram), ("centroid", tk.CentroidBox)]
    log = harness.evaluate([data], specs, tmp_path / "res")
    assert sorted(reads) == list(range(9))  # frame by frame, once, for both histogram trackers
    a, b, c = (_summary(log, n, "drawn-s0") for n in ("hist-a", "hist-b", "centroid"))
    assert a["status"] == b["status"] == c["status"] == "ok"
    # the read is the I/O of the trackers that see the histogram, none of the others'
    assert all(t is not None and t > 0 for t in a["frames"]["io_s"])
    assert a["frames"]["io_s"] == b["frames"]["io_s"]
    assert c["frames"]["io_s"] == [0.0] * 9
    # side by side or alone: the same tracks
    alone = harness.track_sequence(harness.resolve_trackers([("hist-a", _SeesHistogram)])[0], data)
    for k in ("center_px", "corners_px", "lost", "score"):
        assert alone["frames"][k] == a["frames"][k]


def test_shared_histogram_is_read_only_a_writer_crashes_alone(drawn, tmp_path):
    store = drawn("drawn-s0", n_frames=6)
    log = harness.evaluate([harness.load_sequence(store)],
                           [("writer", lambda: _SeesHistogram(writes=True)), ("reader", _SeesHistogram)],
                           tmp_path / "res")
    w, r = _summary(log, "writer", "drawn-s0"), _summary(log, "reader", "drawn-s0")
    assert w["status"] == "crashed" and w["error"]["frame"] == 0 and w["error"]["type"] == "ValueError"
    assert r["status"] == "ok" and r["summary"]["n_frames"] == 5
    assert log.crashed == [("writer", "drawn-s0")]
