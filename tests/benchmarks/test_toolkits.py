"""The official GOT-10k toolkit (``got10k`` 0.1.3, a test dependency) reads our exported
dataset roots unmodified and, on the same result files, gives our numbers.

Same box convention: the toolkits score axis-aligned ``x,y,w,h`` boxes, so ours are
compared with ``boxes="axis-aligned"`` (:data:`benchmarks.metrics.BOX_CONVENTIONS`).
GOT-10k scores the frames after the first with the target visible (``cover > 0``): our
protocol exactly, since an exported sequence starts at the first present frame. The OTB
toolkit also scores the first frame (with the truth put in) and has no absent frames:
there we compare on its frames. Its loader only knows the 100 OTB-2015 names, so the
root is exported with ``otb_names`` (``sequence_names.tsv`` maps them back), and its
experiment is built without download (the toolkit would fetch the 99 sequences it does
not find).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from got10k.datasets import GOT10k, OTB
from got10k.experiments import ExperimentGOT10k, ExperimentOTB
import got10k.experiments.otb as otb_experiment

from benchmarks import boxes, harness, importer, leaderboard, metrics


def _turning(i):
    """A box turning 4 deg/frame (not axis-aligned: the conventions differ), inside the image."""
    return (22.0 + 0.8 * i, 30.0 + 3.0 * math.sin(i / 3.0)), 20.0 + 4.0 * i


@pytest.fixture
def scored(drawn, tk, tmp_path):
    store = drawn("drawn-s0", n_frames=14, absent=(0, 1), path_fn=_turning)
    data = harness.load_sequence(store)
    log = harness.evaluate([data], [("centroid", tk.CentroidBox), "oracle"], tmp_path / "results")
    return store, data, {r["tracker"]: r for r in log.results}


def _write_result(rec, path, f0, convention):
    xywh = boxes.result_boxes_xywh(rec, convention=convention)[f0:]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(boxes.format_boxes(xywh, none="0,0,0,0"))


def test_got10k_toolkit_reads_export_and_agrees(scored, tmp_path):
    store, data, recs = scored
    root = importer.export_dataset(store, tmp_path / "got", fmt="got10k")
    ds = GOT10k(str(root), subset="val", return_meta=True)
    assert ds.seq_names == ["drawn-s0"]
    img_files, anno, meta = ds[0]
    f0 = data.init_frame
    assert len(img_files) == len(anno) == data.n_frames - f0 and np.isfinite(anno[0]).all()
    assert meta["resolution"] == "(64, 64)" and (meta["cover"] > 0).all()
    res = tmp_path / "tk" / "GOT-10k"
    for name, rec in recs.items():
        _write_result(rec, res / name / "drawn-s0" / "drawn-s0_001.txt", f0, "got10k")
        (res / name / "drawn-s0" / "drawn-s0_time.txt").write_text("0.01\n" * (data.n_frames - f0))
    exp = ExperimentGOT10k(str(root), subset="val", result_dir=str(tmp_path / "tk"),
                           report_dir=str(tmp_path / "rep"))
    perf = exp.report(list(recs))
    imported = importer.import_results(res, [data])  # the same files, read by us
    board = leaderboard.build(imported, [data], boxes="axis-aligned")
    ours = {e["tracker"]: e for e in board["overall"]}
    for name in recs:
        tk_seq = perf[name]["seq_wise"]["drawn-s0"]
        assert ours[name]["average_overlap"]["mean"] == pytest.approx(tk_seq["ao"], abs=1e-9)
        assert ours[name]["success_rate_50"]["mean"] == pytest.approx(tk_seq["sr"], abs=1e-9)
        assert perf[name]["overall"]["ao"] == pytest.approx(tk_seq["ao"], abs=1e-12)
        # and the built-in run, under the same convention, to the files' 6 decimals
        built = harness.score(recs[name], data, boxes="axis-aligned")
        assert built["average_overlap"] == pytest.approx(tk_seq["ao"], abs=1e-5)
    assert 0.3 < perf["centroid"]["overall"]["ao"] < 0.99  # an imperfect tracker
    # the rotated convention differs on this turning box: why the convention is named
    assert harness.score(recs["oracle"], data)["average_overlap"] == pytest.approx(1.0)
    assert perf["oracle"]["overall"]["ao"] == pytest.approx(1.0)


def test_otb_toolkit_reads_export_and_agrees(scored, tmp_path, monkeypatch):
    store, data, recs = scored
    root = importer.export_dataset(store, tmp_path / "otb", fmt="otb", otb_names=True)
    assert importer.read_names(root / importer.NAMES_FILE) == {"Basketball": "drawn-s0"}
    ds = OTB(str(root), version=2015, download=False)
    assert ds.seq_names == ["Basketball"]
    img_files, anno = ds[0]
    f0 = data.init_frame
    assert len(img_files) == len(anno) == data.n_frames - f0
    res = tmp_path / "tk" / "OTB2015"
    for name, rec in recs.items():
        _write_result(rec, res / name / "Basketball.txt", f0, "otb")
        (res / name / "times").mkdir()
        (res / name / "times" / "Basketball_time.txt").write_text("0.01\n" * (data.n_frames - f0))
    # the experiment asks for download=True; the toolkit's own dataset class, not downloading
    monkeypatch.setattr(otb_experiment, "OTB", lambda root, version, download: OTB(root, version, download=False))
    exp = ExperimentOTB(str(root), version=2015, result_dir=str(tmp_path / "tk"),
                        report_dir=str(tmp_path / "rep"))
    perf = exp.report(list(recs))
    names = importer.read_names(root / importer.NAMES_FILE)  # Basketball -> drawn-s0
    imported = {r["tracker"]: r for r in importer.import_results(res, [data], names=names)}
    for name in recs:
        # OTB's frames: from the first present frame, which it scores with the truth put in
        rec = imported[name]
        p = harness.comparable(rec, data, "axis-aligned")
        s = slice(f0, data.n_frames)
        pc, pk = p["center_px"][s].copy(), p["corners_px"][s].copy()
        pc[0], pk[0] = p["true_center_px"][f0], p["true_corners_px"][f0]
        lost = p["lost"][s].copy()
        lost[0] = False
        ours = metrics.summarise(
            pred_center_px=pc, pred_corners_px=pk, pred_size_m=p["size_m"][s],
            lost=lost,
            true_center_px=p["true_center_px"][s], true_corners_px=p["true_corners_px"][s],
            size_body_m=data.size_body_m[s], size_deployed_m=data.size_deployed_m[s],
            present=data.present[s], frame_time_s=np.ones(len(pc)))
        tk_seq = perf[name]["seq_wise"]["Basketball"]
        assert ours["success_auc"] == pytest.approx(tk_seq["success_score"], abs=1e-9)
        assert ours["success_rate_50"] == pytest.approx(tk_seq["success_rate"], abs=1e-9)
        assert ours["precision_2px"] == pytest.approx(tk_seq["precision_curve"][2], abs=1e-9)
        assert tk_seq["speed_fps"] == pytest.approx(100.0)


def test_vot_toolkit_reads_export(scored, tmp_path):
    """vot-toolkit 0.9 imports only with ``attributee==0.1.9`` pinned (0.1.10 breaks its
    dataclasses); it is not in the test extra (it brings its own numba, OpenCV and
    matplotlib), so this runs where it is installed: ``pip install vot-toolkit==0.9.0
    attributee==0.1.9``. The VOT layout carries the rotated truth box as a polygon."""
    store, data, _ = scored
    root = importer.export_dataset(store, tmp_path / "vot", fmt="vot")
    seq_dir = root / "drawn-s0"
    gt = np.loadtxt(seq_dir / "groundtruth.txt", delimiter=",")
    f0 = data.init_frame
    np.testing.assert_allclose(gt.reshape(-1, 4, 2) - boxes.OFFSET_PX["got10k"], data.corners_px[f0:], atol=1e-9)
    vot_dataset = pytest.importorskip("vot.dataset")
    ds = vot_dataset.load_dataset(str(root))
    (seq,) = list(ds)
    assert seq.name == "drawn-s0" and len(seq) == data.n_frames - f0 and (seq.width, seq.height) == (64, 64)
    poly = np.asarray(seq.groundtruth(1).points())
    np.testing.assert_allclose(poly - 0.5, data.corners_px[f0 + 1], atol=1e-5)
