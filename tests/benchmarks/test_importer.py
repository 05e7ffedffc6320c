"""Outside trackers: box conventions, export in the OTB / GOT-10k layout, and imported
results that reproduce a built-in tracker's scores."""
import json

import cv2
import numpy as np
import pytest

import benchmarks
from benchmarks import boxes, harness, importer
from tracker.grey8 import to_grey8


@pytest.mark.parametrize("conv, x, centre", [
    ("otb", 1.0, 0.0),      # 1-based: the box over pixel column 0 alone has x = 1
    ("got10k", 0.0, 0.0),   # 0-based: x = 0
    ("otb", 11.0, 12.0),    # columns 10..14 (w = 5): centre 12
    ("got10k", 10.0, 12.0),
])
def test_box_conventions(conv, x, centre):
    w = 1.0 if centre == 0.0 else 5.0
    b = np.array([[x, x, w, w]])
    assert boxes.xywh_to_centers(b, conv)[0] == pytest.approx([centre, centre])
    k = boxes.xywh_to_corners(b, conv)[0]
    assert k.min(axis=0) == pytest.approx([centre - w / 2] * 2)  # pixel edges at half-integers
    assert boxes.corners_to_xywh(k[None], conv)[0] == pytest.approx(b[0])


def test_no_target_and_centre_only_lines(tmp_path):
    p = tmp_path / "r.txt"
    p.write_text("1,2,3,4\nNaN,NaN,NaN,NaN\n0,0,0,0\n5.5\t6.5\t0\t0\n 7 8 2 2 \n\n")
    b = boxes.read_boxes(p)
    assert b.shape == (5, 4)
    c = boxes.xywh_to_centers(b, "got10k")
    assert np.isnan(c[1]).all() and np.isnan(c[2]).all()
    assert c[3] == pytest.approx([5.0, 6.0])  # centre without a box
    assert np.isnan(boxes.xywh_to_corners(b, "got10k")[3]).all()
    p.write_text("1,2,3\n")
    with pytest.raises(ValueError, match=r"r.txt:1: expected 4 values"):
        boxes.read_boxes(p)
    p.write_text("1,2,3,x\n")
    with pytest.raises(ValueError, match=r"r.txt:1: not a number"):
        boxes.read_boxes(p)


def _built_in_and_imported(drawn, tk, tmp_path, **store_kw):
    store = drawn("drawn-s0", n_frames=24, absent=(9, 10), **store_kw)
    data = harness.load_sequence(store)
    log = harness.evaluate([data], [("centroid", tk.CentroidBox), "oracle"], tmp_path / "results")
    return data, log


def _same_scores(a, b):
    for k, v in a.items():
        if isinstance(v, float) and np.isnan(v):
            assert np.isnan(b[k]), k
        elif k == "fps":
            assert b[k] == pytest.approx(v, rel=1e-5)  # times exported with 1 ns resolution
        elif k == "io_ms":
            assert np.isnan(b[k])  # the time files hold the tracker's time only
        else:
            assert b[k] == pytest.approx(v, abs=1e-6), k


def test_imported_otb_result_reproduces_built_in_scores(drawn, tk, tmp_path):
    data, log = _built_in_and_imported(drawn, tk, tmp_path)
    built = {r["tracker"]: r for r in log.results}
    # the harness already exported every result: results/<tracker>/<seq>.txt + _state.txt
    imported = {r["tracker"]: r for r in importer.import_results(
        tmp_path / "results", [data], taken={"centroid", "oracle"})}
    assert set(imported) == {"centroid-imported", "oracle-imported"}
    assert imported["centroid-imported"]["init"] == "imported"
    assert built["centroid"]["summary"]["average_overlap"] > 0.5  # a real, imperfect tracker
    for name in ("centroid", "oracle"):  # the state side file makes the round trip exact
        _same_scores(built[name]["summary"], imported[f"{name}-imported"]["summary"])
    # without it the text box is all there is: the oracle's rotated box becomes its hull
    (tmp_path / "results" / "oracle" / "drawn-s0_state.txt").unlink()
    (oi,) = [r["summary"] for r in importer.import_results(tmp_path / "results" / "oracle", [data])]
    assert oi["cle_mean_px"] == pytest.approx(0.0, abs=1e-5) and oi["precision_2px"] == 1.0
    assert oi["average_overlap"] < built["oracle"]["summary"]["average_overlap"]


def test_otb_toolkit_times_folder_and_names(drawn, tk, tmp_path):
    """The OTB toolkit's layout: <tracker>/<name>.txt, <tracker>/times/<name>_time.txt,
    the name taken from the export's sequence_names.tsv."""
    data, log = _built_in_and_imported(drawn, tk, tmp_path)
    src = tmp_path / "results" / "centroid"
    d = tmp_path / "otbres" / "centroid"
    (d / "times").mkdir(parents=True)
    (d / "Basketball.txt").write_text((src / "drawn-s0.txt").read_text())
    (d / "times" / "Basketball_time.txt").write_text("0.02\n" * data.n_frames)
    (tmp_path / "otbres" / importer.NAMES_FILE).write_text("Basketball\tdrawn-s0\n")
    (imp,) = importer.import_results(tmp_path / "otbres", [data])
    assert imp["tracker"] == "centroid" and imp["summary"]["fps"] == pytest.approx(50.0)
    assert imp["summary"]["precision_2px"] == pytest.approx(
        log.results[0]["summary"]["precision_2px"])


def test_imported_got10k_layout_reproduces_built_in_scores(drawn, tk, tmp_path):
    data, log = _built_in_and_imported(drawn, tk, tmp_path)
    rec = [r for r in log.results if r["tracker"] == "centroid"][0]
    d = tmp_path / "got" / "outsider" / "drawn-s0"
    d.mkdir(parents=True)
    (d / "drawn-s0_001.txt").write_text(boxes.format_boxes(boxes.result_boxes_xywh(rec, convention="got10k")))
    (d / "drawn-s0_time.txt").write_text("\n".join("0.01" for _ in range(data.n_frames)))
    (imp,) = importer.import_results(tmp_path / "got", [data])
    assert imp["tracker"] == "outsider" and imp["params"]["convention"] == "got10k"
    for k in ("cle_mean_px", "precision_2px", "average_overlap", "success_auc", "state_accuracy"):
        assert imp["summary"][k] == pytest.approx(rec["summary"][k], abs=1e-5), k
    assert imp["summary"]["fps"] == pytest.approx(100.0)


def test_import_errors(drawn, tk, tmp_path):
    data, log = _built_in_and_imported(drawn, tk, tmp_path)
    with pytest.raises(FileNotFoundError, match="no such directory"):
        importer.import_results(tmp_path / "nowhere", [data])
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no result file"):
        importer.import_results(tmp_path / "empty", [data])
    bad = tmp_path / "bad" / "short"
    bad.mkdir(parents=True)
    (bad / "drawn-s0.txt").write_text("1,1,2,2\n" * 5)
    with pytest.raises(ValueError, match="has 5 boxes, sequence 'drawn-s0' has 24 frames"):
        importer.import_results(tmp_path / "bad", [data])


def test_bench_import_ranks_outside_tracker(drawn, tk, tmp_path):
    store = drawn("drawn-s0", n_frames=12)
    data = harness.load_sequence(store)
    log = harness.evaluate([data], [("centroid", tk.CentroidBox)], tmp_path / "outside")
    res = benchmarks.run(sequences=[store], trackers=["oracle"], out=tmp_path / "out",
                         import_dir=tmp_path / "outside", plots=False, progress=False)
    rows = {e["tracker"]: e for e in res.board["overall"]}
    assert set(rows) == {"oracle", "centroid"}
    assert rows["centroid"]["init_label"].startswith("outside tracker")
    assert rows["centroid"]["average_overlap"]["mean"] == pytest.approx(
        log.results[0]["summary"]["average_overlap"], abs=1e-5)
    assert "centroid" in (tmp_path / "out" / "report.html").read_text()


@pytest.mark.parametrize("fmt", ["otb", "got10k"])
def test_export_dataset_layout(drawn, tmp_path, fmt, cli):
    store = drawn("drawn-s0", n_frames=6, absent=(0, 3), path_fn=lambda i: ((20.0 + i, 30.0), 0.0))
    data = harness.load_sequence(store)
    out = tmp_path / f"exp-{fmt}"
    r = cli("export", store, "--format", fmt, "--out", out)
    assert r.returncode == 0, r.stderr
    base = out / "val" if fmt == "got10k" else out
    assert (base / "list.txt").read_text() == "drawn-s0\n"
    seq = base / "drawn-s0"
    meta = json.loads((seq / "meta.json").read_text())
    assert meta["first_frame"] == 1 and meta["n_frames"] == 5 and meta["truth"] == "body"
    img = seq / "img" if fmt == "otb" else seq
    jpgs, pngs = sorted(img.glob("*.jpg")), sorted(img.glob("*.png"))
    assert [p.name for p in jpgs][:2] == (["0001.jpg", "0002.jpg"] if fmt == "otb" else
                                           ["00000001.jpg", "00000002.jpg"])
    assert len(jpgs) == len(pngs) == 5  # from the first present frame
    im = cv2.imread(str(pngs[2]), cv2.IMREAD_UNCHANGED)  # store frame 3
    assert im.dtype == np.uint8 and im.shape == (64, 64)
    want = to_grey8(data.frames[3].intensity, meta["pulses_per_frame"])  # the harness's 8-bit image
    assert meta["intensity_scale"] == pytest.approx(255.0 / meta["pulses_per_frame"])
    np.testing.assert_array_equal(im, want)
    gt = boxes.read_boxes(seq / ("groundtruth_rect.txt" if fmt == "otb" else "groundtruth.txt"))
    assert np.isfinite(gt[0]).all() and np.isnan(gt[2]).all()  # first box given; frame 3 absent
    ok = data.present[1:]
    assert boxes.xywh_to_centers(gt[ok], fmt) == pytest.approx(data.center_px[1:][ok])
    iou = benchmarks.metrics.rotated_iou(boxes.xywh_to_corners(gt[ok], fmt), data.corners_px[1:][ok])
    assert iou == pytest.approx(1.0)  # the drawn box is axis-aligned here
    rot = np.loadtxt(seq / "rotated_groundtruth.txt", delimiter=",").reshape(-1, 4, 2)
    assert boxes.corners_to_xywh(rot[ok] - boxes.OFFSET_PX[fmt], fmt) == pytest.approx(gt[ok])
    assert (seq / "absence.label").read_text().split() == ["0", "0", "1", "0", "0"]
    assert (seq / "cover.label").read_text().split() == ["8", "8", "0", "8", "8"]
    assert "resolution: (64, 64)" in (seq / "meta_info.ini").read_text()
    r = cli("export", store, "--format", fmt, "--out", out)
    assert r.returncode == 2 and "exists and is not empty" in r.stderr
    r = cli("export", store, "--format", "mot", "--out", tmp_path / "v")
    assert r.returncode == 2 and r.stderr.startswith("error: --format")
    r = cli("export", store, "--format", fmt, "--truth", "hull", "--out", tmp_path / "h")
    assert r.returncode == 2 and r.stderr.startswith("error: --truth")


def test_built_in_trackers_round_trip_through_otb(drawn, tmp_path):
    """Every registered tracker: its OTB export with its state side file, imported,
    gives back every score of the built-in run."""
    import tracker

    store = drawn("drawn-s0", n_frames=30, absent=(14, 15))
    data = harness.load_sequence(store)
    log = harness.evaluate([data], tracker.names(), tmp_path / "results")
    assert not log.crashed
    imported = {r["tracker"]: r for r in importer.import_results(tmp_path / "results", [data])}
    for rec in log.results:
        _same_scores(rec["summary"], imported[rec["tracker"]]["summary"])


def test_bench_checks_the_import_folder_before_running(drawn, tmp_path):
    store = drawn("drawn-s0", n_frames=6)
    (tmp_path / "empty" / "tracker-x").mkdir(parents=True)
    (tmp_path / "empty" / "tracker-x" / "other-seq.txt").write_text("1,1,2,2\n")
    with pytest.raises(ValueError, match="no result file for any of the sequences"):
        benchmarks.run(sequences=[store], trackers=["oracle"], out=tmp_path / "out",
                       import_dir=tmp_path / "empty", plots=False, report=False, progress=False)
    assert not (tmp_path / "out" / "results").exists()  # no built-in tracker ran
