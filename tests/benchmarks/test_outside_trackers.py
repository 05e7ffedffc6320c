"""Outside trackers with the GOT-10k interface, run unmodified with --tracker-module, score
exactly what the got10k toolkit scores for them on the exported sequence."""
import json
import textwrap

import numpy as np
import pytest

from benchmarks import harness, importer
from benchmarks.app.cli import main
from tracker.got10k_adapter import GOT10kAdapter, box_to_got10k, got10k_to_state, load_tracker_class

got10k = pytest.importorskip("got10k")
from got10k.trackers import IdentityTracker  # noqa: E402
from got10k.utils.metrics import center_error, rect_iou  # noqa: E402

N = 12

# A small GOT-10k tracker that reads the image: the grey-weighted centroid of the pixels
# brighter than the window's median, in a window twice the box around the last box.
MY_TRACKER = textwrap.dedent('''
    import numpy as np
    from got10k.trackers import Tracker

    class Centroid(Tracker):
        def __init__(self):
            super().__init__(name="Centroid", is_deterministic=True)

        def init(self, image, box):
            assert image.mode == "RGB" and image.size == (64, 64), (image.mode, image.size)
            self.box = np.asarray(box, dtype=float)

        def update(self, image):
            a = np.asarray(image, dtype=float)[:, :, 0]
            x, y, w, h = self.box
            x0, y0 = int(max(x - w / 2, 0)), int(max(y - h / 2, 0))
            win = a[y0:int(y + 1.5 * h), x0:int(x + 1.5 * w)]
            wgt = np.clip(win - np.median(win), 0, None)
            ys, xs = np.mgrid[0:win.shape[0], 0:win.shape[1]]
            cx = x0 + (wgt * xs).sum() / wgt.sum() + 0.5
            cy = y0 + (wgt * ys).sum() / wgt.sum() + 0.5
            self.box = np.array([cx - w / 2, cy - h / 2, w, h])
            return self.box

    class Crashes(Centroid):
        def update(self, image):
            raise RuntimeError("boom in update")

    class ReturnsNaN(Centroid):
        def update(self, image):
            return [float("nan")] * 4

    class WrongShape(Centroid):
        def update(self, image):
            return [1.0, 2.0, 3.0]

    class NoUpdate:
        def init(self, image, box):
            pass
''')


def _straight(i):
    """Axis-aligned truth (angle 0): the toolkit's axis-aligned IoU is ours exactly."""
    return (16.0 + 1.5 * i, 30.0 + 0.5 * i), 0.0


@pytest.fixture
def setup(drawn, tmp_path):
    store = drawn("drawn-s0", n_frames=N, path_fn=_straight)
    (tmp_path / "my_trackers.py").write_text(MY_TRACKER)
    return store, tmp_path


def _toolkit_run(tracker, export_dir):
    """The toolkit's own loop (Tracker.track: PIL open, convert RGB, init, update) and
    its GOT-10k scores (ExperimentGOT10k.report: rect_iou from frame 1, bounded by the
    resolution, on frames with the target in view)."""
    anno = np.loadtxt(export_dir / "groundtruth.txt", delimiter=",")
    files = sorted(str(p) for p in export_dir.glob("*.png"))
    boxes, _ = tracker.track(files, anno[0])
    cover = 1 - np.loadtxt(export_dir / "absence.label")
    ious = rect_iou(boxes[1:].copy(), anno[1:].copy(), bound=(64, 64))[cover[1:] > 0]
    return boxes, anno, ious


def test_identity_and_own_tracker_score_what_the_toolkit_scores(setup, cli, monkeypatch):
    store, tmp = setup
    monkeypatch.chdir(tmp)
    out = tmp / "out"
    r = cli("bench", "--sequence", store, "--trackers", "oracle", "--out", out, "--quiet",
            "--tracker-module", "got10k.trackers:IdentityTracker",
            "--tracker-module", "my_trackers:Centroid", cwd=tmp)
    assert r.returncode == 0, r.stderr
    r2 = cli("export", store, "--format", "got10k", "--out", tmp / "export")
    assert r2.returncode == 0, r2.stderr
    board = json.loads((out / "leaderboard.json").read_text())
    by = {e["tracker"]: e for e in board["overall"]}
    data = harness.load_sequence(store)
    for name, inner in (("IdentityTracker", IdentityTracker()),
                        ("Centroid", load_tracker_class("my_trackers:Centroid")())):
        assert by[name]["init"] == "true-box" and by[name]["sees"] == ["intensity-8bit"]
        # our result file (OTB, 1-based) in the toolkit's 0-based convention
        ours = importer.read_boxes(out / "results" / name / "drawn-s0.txt") - [1, 1, 0, 0]
        boxes, anno, ious = _toolkit_run(inner, tmp / "export" / "val" / "drawn-s0")
        # the same boxes: same first box, same images (the Centroid reads them)
        assert np.abs(ours - boxes).max() < 2e-6, name
        # the toolkit's metrics on our boxes are its metrics on its own run
        our_ious = rect_iou(ours[1:].copy(), anno[1:].copy(), bound=(64, 64))
        assert np.abs(our_ious - ious).max() < 1e-5
        assert np.abs(center_error(ours[1:], anno[1:]) - center_error(boxes[1:], anno[1:])).max() < 1e-5
        # and our leaderboard's AO and CLE are the toolkit's AO and centre error
        assert by[name]["average_overlap"]["mean"] == pytest.approx(float(np.mean(ious)), abs=1e-5)
        assert by[name]["cle_mean_px"]["mean"] == pytest.approx(
            float(np.mean(center_error(boxes[1:], anno[1:]))), abs=1e-5)
        assert np.isfinite(by[name]["fps"]["mean"]) and by[name]["io_ms"]["mean"] > 0
    # the IdentityTracker keeps the first box on a target moving 1.6 px/frame
    assert by["IdentityTracker"]["average_overlap"]["mean"] < by["Centroid"]["average_overlap"]["mean"]
    assert by["Centroid"]["average_overlap"]["mean"] > 0.6
    rec = harness.read_result(out / "results" / "Centroid" / "drawn-s0.json")
    assert rec["params"]["tracker_module"] == "my_trackers:Centroid" and rec["params"]["source_sha256"]
    assert data.n_frames == N


@pytest.mark.parametrize("cls, message", [
    ("Crashes", "RuntimeError: boom in update"),
    ("ReturnsNaN", "ValueError: returned a box with non-finite values"),
    ("WrongShape", "ValueError: returned a box of shape (3,)"),
])
def test_a_bad_outside_tracker_is_isolated(setup, monkeypatch, capsys, cls, message):
    store, tmp = setup
    monkeypatch.chdir(tmp)
    rc = main(["bench", "--sequence", str(store), "--trackers", "oracle", "--out", str(tmp / "out"),
               "--tracker-module", f"my_trackers:{cls}", "--quiet"])
    assert rc == 0  # the run goes on; the crash is reported
    printed = capsys.readouterr().out
    lines = [ln for ln in printed.splitlines() if ln.startswith(f"crashed: {cls} on drawn-s0 at frame 1: ")]
    assert len(lines) == 1 and message in lines[0], printed[-2000:]
    board = json.loads((tmp / "out" / "leaderboard.json").read_text())
    by = {e["tracker"]: e for e in board["overall"]}
    assert by[cls]["status"] == "crashed" and by["oracle"]["status"] == "ok"


@pytest.mark.parametrize("spec, message", [
    ("no_such_pkg.mod:Tracker", "cannot import module 'no_such_pkg.mod': ModuleNotFoundError"),
    ("my_trackers:NoUpdate", "class NoUpdate has no update method"),
    ("my_trackers:Missing", "module 'my_trackers' has no 'Missing'"),
    ("my_trackers", "expected 'package.module:Class'"),
])
def test_bad_tracker_module_exits_2_with_one_line(setup, monkeypatch, capsys, spec, message):
    store, tmp = setup
    monkeypatch.chdir(tmp)
    rc = main(["bench", "--sequence", str(store), "--out", str(tmp / "out"), "--tracker-module", spec])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("error: --tracker-module") and message in err[0], err
    assert not (tmp / "out").exists()  # nothing ran, nothing written


def test_suite_file_tracker_module_key(tmp_path, monkeypatch):
    from sim import catalog
    from sim.scenario import ScenarioError

    d = tmp_path / "suites"
    d.mkdir()
    (d / "mine.toml").write_text('tracker_module = ["got10k.trackers:IdentityTracker"]\n'
                                 '[[sequence]]\nscene = "elf4_hover_100m"\nframes = 3\n')
    (d / "bad.toml").write_text('tracker_module = "IdentityTracker"\n[[sequence]]\nscene = "elf4_hover_100m"\n')
    real = catalog.SCENES_DIR
    for f in ("elf4_hover_100m.toml",):
        (tmp_path / f).write_text((real / f).read_text())
    monkeypatch.setattr(catalog, "SCENES_DIR", tmp_path)
    assert catalog.load_suite("mine")["tracker_modules"] == ["got10k.trackers:IdentityTracker"]
    with pytest.raises(ScenarioError, match="tracker_module: must be a list"):
        catalog.load_suite("bad")
    monkeypatch.setattr(catalog, "SCENES_DIR", real)
    assert all(catalog.load_suite(s)["tracker_modules"] == [] for s in catalog.suite_names())


def test_box_convention_round_trip():
    """Our (x, y, w, h) with pixel centres at integers -> the toolkit's 0-based box and back."""
    b = box_to_got10k((9.5, 19.5, 5, 3))  # covers pixel columns 10..14, rows 20..22
    assert b.tolist() == [10.0, 20.0, 5.0, 3.0]
    s = got10k_to_state(b)
    assert s.center_px.tolist() == [12.0, 21.0] and s.corners_px[0].tolist() == [9.5, 19.5]
    assert got10k_to_state([0, 0, 0, 0]).lost
    assert got10k_to_state((3.5, 4.5, 0, 0)).corners_px is None
    with pytest.raises(ValueError, match="negative side"):
        got10k_to_state([1, 1, -2, 3])


def test_adapter_feeds_a_pil_rgb_image_of_the_8bit_frame():
    from PIL import Image

    from tracker.base import FrameView

    seen = []

    class Probe:
        def init(self, image, box):
            seen.append((image, np.array(box)))

        def update(self, image):
            seen.append((image, None))
            return [1, 2, 3, 4]

    img = np.zeros((64, 64), np.float32)
    img[10, 20] = 100.0
    a = GOT10kAdapter(Probe())
    a.init(FrameView(img, None, 1.8 / 64, 200), box=(19.5, 9.5, 1, 1))
    s = a.update(FrameView(img, None, 1.8 / 64, 200))
    im, box = seen[0]
    assert isinstance(im, Image.Image) and im.mode == "RGB" and im.size == (64, 64)
    assert np.asarray(im)[10, 20].tolist() == [128, 128, 128]  # rint(255 * 100 / 200)
    assert box.tolist() == [20.0, 10.0, 1.0, 1.0] and box.dtype == np.float64
    assert s.center_px.tolist() == [2.0, 3.5]
