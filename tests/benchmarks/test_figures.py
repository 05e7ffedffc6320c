"""The paper figures: each one drawn from a tiny simulated sequence (a test per figure), the
numbers they show checked against values worked out by hand or computed independently,
and `gmapd figures` end to end on a two-scene suite."""
import json
import math
import shutil

import numpy as np
import pytest
from PIL import Image

import sim
from benchmarks import figures
from benchmarks import analysis, metrics
from benchmarks.analysis import as_data
from benchmarks.figures import common

HOVER_FRAMES = 4
LONG_FRAMES = 3


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    """Tiny simulated stores, written where a suite run would cache them
    (``<data>/<scene>-s0``), so that `draw_all` finds them instead of simulating."""
    from sim import catalog

    data = tmp_path_factory.mktemp("figs") / "sequences"
    out = {}
    for scene, n in (("elf4_hover_100m", HOVER_FRAMES), ("elf4_long_range", LONG_FRAMES)):
        path = data / f"{scene}-s0"
        sim.simulate(catalog.load(scene), path, frames=n, seed=0, progress=False)
        out[scene] = path
    out["data"] = data
    return out


@pytest.fixture(scope="module")
def hover(stores):
    return as_data(stores["elf4_hover_100m"])


@pytest.fixture(scope="module")
def long_range(stores):
    return as_data(stores["elf4_long_range"])


def _check_png(path, min_w=500, min_h=250):
    with Image.open(path) as im:
        assert im.format == "PNG"
        assert im.size[0] >= min_w and im.size[1] >= min_h, im.size
        a = np.asarray(im.convert("L"), dtype=float)
    assert a.std() > 20, f"{path.name} looks blank"
    return a


# ------------------------------------------------------------------- one test per figure

HOVER_FIGS = {
    "fig04_centers_frame": {},
    "fig12_centers_100frames": {},
    "fig13_fov_edge": {"frames": range(0, HOVER_FRAMES)},  # frames 40-60 need a longer run
    "fig14_cle": {},
    "fig15_rectangle_left": {},
    "fig16_rectangle_right": {},
    "fig17_tracking_montage": {},
    "fig18_trajectories": {},
    "fig19_first_frame": {},
    "fig20_range": {},
    "table1_box": {},
}
LONG_FIGS = ["fig22_789m", "fig23_949m", "fig24_beyond_1200m", "fig25_long_montage"]


def test_every_registered_figure_has_a_test_here():
    assert set(figures.names()) == set(HOVER_FIGS) | set(LONG_FIGS)


@pytest.mark.parametrize("name", list(HOVER_FIGS))
def test_hover_figure(name, hover, tmp_path):
    fig = figures.FIGURES[name]
    path = fig.draw(hover, tmp_path / f"{name}.png", **HOVER_FIGS[name])
    assert path == tmp_path / f"{name}.png"
    _check_png(path)


@pytest.mark.parametrize("name", LONG_FIGS)
def test_long_range_figure(name, long_range, tmp_path):
    fig = figures.FIGURES[name]
    _check_png(fig.draw(long_range, tmp_path / f"{name}.png", **fig.options))


@pytest.mark.parametrize("returns, colourbar, says", [
    ((), False, "no pixel has a significant return"),
    (((3, 40),), True, "none on the target: it is a false alarm"),
    (((31, 31), (32, 31), (3, 40)), True, "2 on the target (median 701.0 m), 1 elsewhere"),
])
def test_long_range_range_panel_shows_its_data_or_says_why(long_range, returns, colourbar, says):
    """Fig. 22-24 (d): the returns drawn (and a colour bar) or, with none, no colour bar and
    the reason on the panel."""
    import types

    from benchmarks.analysis import return_budget
    from benchmarks.figures.common import plt
    from benchmarks.figures.fig22_24_long_range import _range_panel

    f0 = long_range.frames[0]
    rng = np.full(f0.intensity.shape, np.nan)
    cov = np.zeros(f0.intensity.shape)
    cov[31, 30:33] = 0.2  # the target's covered pixels (row 31)
    for x, y in returns:
        rng[y, x] = 701.0 if cov[y, x] > 0 else 712.5
    f = types.SimpleNamespace(range_m=rng, gate_start_m=f0.gate_start_m, truth=types.SimpleNamespace(coverage=cov))
    fig, ax = plt().subplots()
    _range_panel(ax, f, return_budget(f0, f0.pulses))
    assert (len(fig.axes) == 2) == colourbar
    assert says in " ".join(t.get_text() for t in ax.texts)
    assert ax.get_title().startswith(f"(d) range image: {len(returns)} pixel")
    plt().close(fig)


def test_figure_accepts_a_store_path_and_reuses_results(stores, hover, tmp_path):
    from benchmarks.analysis import tracker_result

    rec = tracker_result(hover, "improved-meanshift")
    marked = json.loads(json.dumps(rec))
    marked["frames"]["center_px"] = [[1.0, 1.0]] * hover.n_frames  # a result the figure must use
    p = figures.FIGURES["fig17_tracking_montage"].draw(stores["elf4_hover_100m"], tmp_path / "a.png",
                                                      results=[marked])
    _check_png(p)
    assert tracker_result(hover, "improved-meanshift", [marked]) is marked
    assert tracker_result(hover, "improved-meanshift", {"x": rec})["frames"] == rec["frames"]


def test_bad_inputs_name_the_field(hover, tmp_path):
    with pytest.raises(ValueError, match="path: figures are PNG"):
        figures.FIGURES["fig14_cle"].draw(hover, tmp_path / "x.jpg")
    with pytest.raises(ValueError, match="frames: none of"):
        figures.FIGURES["fig14_cle"].draw(hover, tmp_path / "x.png", frames=range(40, 60))
    released = as_data(hover.path)
    released.release_images()
    with pytest.raises(ValueError, match="images were released"):
        figures.FIGURES["fig04_centers_frame"].draw(released, tmp_path / "y.png")


# --------------------------------------------------------- what the figures compute

def test_centre_table_is_the_tracker_methods_on_one_shared_region(hover):
    from tracker.centers import METHODS
    from tracker.region import target_region

    tab = analysis.centre_table(hover, range(HOVER_FRAMES))
    err = analysis.centre_errors(hover, range(HOVER_FRAMES), tab)
    for i in range(HOVER_FRAMES):
        img = hover.frames[i].intensity
        reg = target_region(img)
        for m, fn in METHODS.items():
            c = fn(img, reg)
            if c is None:
                assert np.isnan(tab[m][i]).all()
            else:
                assert tab[m][i] == pytest.approx(c)
                assert err[m][i] == pytest.approx(math.dist(c, hover.center_px[i]))
    # the simulated drone at 51 m is resolved: the weighted centroid is within the paper's 2 px
    assert np.all(err["weighted-centroid"] < 2.0)


def test_corner_error_ignores_corner_order():
    box = np.array([[0, 0], [4, 0], [4, 2], [0, 2]], float)
    assert metrics.corner_error(box, box) == 0.0
    assert metrics.corner_error(box[::-1], box) == 0.0
    assert metrics.corner_error(np.roll(box, 1, axis=0), box) == 0.0
    assert metrics.corner_error(box + [1.0, 0.0], box) == pytest.approx(1.0)
    assert metrics.corner_error(box * [1.5, 1.0], box) == pytest.approx((0 + 2 + 2 + 0) / 4)
    assert math.isnan(metrics.corner_error(np.full((4, 2), np.nan), box))


def test_return_budget_worked_out_by_hand():
    from types import SimpleNamespace

    s = np.zeros((5, 5), np.float32)
    s[2, 3] = 0.01
    f = SimpleNamespace(signal_photons=s, background_pe=np.ones((5, 5), np.float32))
    b = analysis.return_budget(f, 1000)
    # excess = M e^-b (1 - e^-s); noise = sqrt(M p (1 - p)), p = 1 - e^-b
    assert b["pixel"] == (3.0, 2.0)
    assert b["excess"] == pytest.approx(1000 * math.exp(-1) * (1 - math.exp(-0.01)))
    p = 1 - math.exp(-1)
    assert b["noise"] == pytest.approx(math.sqrt(1000 * p * (1 - p)))
    assert b["snr"] == pytest.approx(b["excess"] / b["noise"])


def test_frame_nearest_range_and_first_beyond(long_range):
    r = np.array([f.truth.range_m for f in long_range.frames])
    assert np.all(np.diff(r) > 0)  # receding
    assert common.frame_nearest_range(long_range, r[1] + 0.01) == 1
    assert common.frame_nearest_range(long_range, r[0] + 0.01, beyond=True) == 1
    # a range the short sequence never reaches: its farthest frame
    assert common.frame_nearest_range(long_range, 1200.0, beyond=True) == LONG_FRAMES - 1


def test_first_frame_box_on_a_drawn_ellipse(drawn, tk):
    """A 10 x 6 px ellipse at 100 m rotated by 20 deg: Table 1's numbers come back."""
    from benchmarks.analysis import first_frame_box
    from benchmarks.figures.table1_box import table_rows
    from sim.sequence import open_sequence

    store = drawn("ellipse-s0", n_frames=3, path_fn=lambda i: ((30.0, 31.0), 20.0),
                  amplitude=80.0, background=0.3)
    b = first_frame_box(store)
    assert b["frame"] == 0
    assert b["center_px"] == pytest.approx([30.0, 31.0], abs=0.2)
    assert b["w_px"] == pytest.approx(tk.AXES_PX[0], abs=1.0)
    assert b["h_px"] == pytest.approx(tk.AXES_PX[1], abs=1.0)
    assert b["theta_deg"] == pytest.approx(20.0, abs=6.0)
    assert b["range_m"] == pytest.approx(100.0, abs=0.3)
    pix_mm = 1e3 * 100.0 * 2 * math.tan(math.radians(open_sequence(store)[0].ifov_deg) / 2)  # Eq. 28, 1 px
    assert b["size_mm"][0] == pytest.approx(b["w_px"] * pix_mm, rel=1e-3)
    rows = {r[0]: r for r in table_rows(b)}
    assert rows["w (long side) [px]"][1:3] == ["11.94", f"{b['w_px']:.2f}"]  # paper | measured
    assert rows["range L [m]"][3] == "100.00"


def test_most_oblique_frame_picks_the_largest_rotation(drawn):
    from benchmarks.figures.fig15_16_rectangle import box_angle_deg, most_oblique_frame

    angles = [5.0, 30.0, -60.0, 170.0, 12.0]  # long side from the x axis: 5, 30, 60, 10, 12
    store = drawn("turn-s0", n_frames=5, path_fn=lambda i: ((30.0, 30.0), angles[i]))
    d = as_data(store)
    assert most_oblique_frame(d) == 2
    assert box_angle_deg(d.corners_px[2]) == pytest.approx(-60.0)
    assert box_angle_deg(d.corners_px[3]) == pytest.approx(-10.0)
    assert most_oblique_frame(d, frames=[0, 3, 4]) == 4


def test_loss_frame_follows_the_metric(drawn):
    from benchmarks.analysis import loss_frame

    d = as_data(drawn("loss-s0", n_frames=12))
    rec = {"frames": {"center_px": [list(c) for c in d.center_px], "corners_px": [None] * 12,
                      "size_m": [None] * 12, "lost": [False] * 12, "score": [1.0] * 12,
                      "time_s": [0.01] * 12}}
    assert loss_frame(d, rec) is None
    for i in range(6, 12):  # 4 px off from frame 6 on: lost at 6 (5 frames above 3 px)
        rec["frames"]["center_px"][i] = [d.center_px[i][0] + 4.0, d.center_px[i][1]]
    assert loss_frame(d, rec) == 6


# ------------------------------------------------------------------- gmapd figures

@pytest.fixture
def tiny_suite(stores, tmp_path, monkeypatch):
    """A suite of the two tiny stores (their scenes copied into a scenes dir of its own)."""
    from sim import catalog

    scenes = tmp_path / "scenes"
    (scenes / "suites").mkdir(parents=True)
    for s in ("elf4_hover_100m", "elf4_long_range"):
        shutil.copy(catalog.SCENES_DIR / f"{s}.toml", scenes / f"{s}.toml")
    (scenes / "suites" / "tiny.toml").write_text(
        f'[[sequence]]\nscene = "elf4_hover_100m"\nframes = {HOVER_FRAMES}\n'
        f'[[sequence]]\nscene = "elf4_long_range"\nframes = {LONG_FRAMES}\n')
    monkeypatch.setattr(catalog, "SCENES_DIR", scenes)
    return stores["data"]


def test_draw_all_figures_claims_and_report(tiny_suite, tmp_path):
    out = tmp_path / "out"
    only = ["fig04_centers_frame", "table1_box", "fig13_fov_edge", "fig22_789m"]
    res = figures.draw_all(out, suite="tiny", cache_dir=tiny_suite, only=only, progress=False)
    assert set(res.figures) == {"fig04_centers_frame", "table1_box", "fig22_789m"}
    assert "elf4_fov_edge" in res.skipped["fig13_fov_edge"]
    for p in res.figures.values():
        assert p.parent == out / "figures"
        _check_png(p)
    c = json.loads((out / "claims.json").read_text())
    ids = {e["id"]: e for e in c["claims"]}
    assert ids["hough_deviates_at_fov_edge"]["holds"] is None  # no fov-edge scene in the suite
    assert ids["tracking_centre_below_2px"]["sequences"] == ["elf4_hover_100m-s0"]
    assert (out / "claims.md").read_text().startswith("# The paper's claims")
    html = (out / "report.html").read_text()
    assert "<h2>Paper claims</h2>" in html and '<table class="claims">' in html
    for name in res.figures:
        assert f'<img alt="{name}" src="data:image/png;base64,' in html
    assert (out / "results" / "improved-meanshift" / "elf4_hover_100m-s0.json").is_file()
    # the stores were reused, not simulated again
    assert sorted(p.name for p in tiny_suite.iterdir()) == ["elf4_hover_100m-s0", "elf4_long_range-s0"]


def test_draw_all_rejects_bad_input(tmp_path):
    with pytest.raises(ValueError, match="frames: must be >= 2"):
        figures.draw_all(tmp_path, frames=1, progress=False)
    with pytest.raises(ValueError, match="only: unknown figure 'fig99'"):
        figures.draw_all(tmp_path, only=["fig99"], progress=False)
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("args, msg", [
    (["--frames", "1"], "error: --frames: must be >= 2, got 1"),
    (["--suite", "nosuch"], "error: suite: unknown suite 'nosuch'"),
    (["--only", "fig99"], "error: only: unknown figure 'fig99'"),
])
def test_cli_figures_bad_input_exits_2(cli, tmp_path, args, msg):
    r = cli("figures", "--out", tmp_path / "o", *args)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(msg), r.stderr
    assert not (tmp_path / "o" / "report.html").exists()
