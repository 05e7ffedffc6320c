"""The HTML report is self-contained and renders in headless Chromium with its tables and
images; figures and `gmapd view` outputs are real images."""
import os
import re
import shutil
import subprocess
import tempfile

import numpy as np
import pytest
from PIL import Image

import benchmarks

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _need_chromium():
    if not os.path.exists(CHROMIUM):
        if os.environ.get("CI"):
            pytest.fail("chromium is not installed (make test installs Debian's chromium); "
                        "the browser test must run under CI")
        pytest.skip("chromium not installed (apt-get install -y chromium)")


def _chromium(*args, timeout=180):
    with tempfile.TemporaryDirectory() as profile:
        return subprocess.run([CHROMIUM, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *args],
                              capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def bench_out(drawn, tk, tmp_path):
    stores = [drawn("drawn-s0", n_frames=12, absent=(5,)), drawn("drawn-s1", n_frames=12, seed=1),
              drawn("edge-s0", n_frames=12, name="edge", path_fn=lambda i: ((56.0 + 0.3 * i, 30.0), 5.0 * i))]
    res = benchmarks.run(sequences=stores, out=tmp_path / "out", progress=False,
                         trackers=["oracle", ("shift1", lambda: tk.ShiftedOracle(1.0)),
                                   ("centroid", tk.CentroidBox), ("crash", tk.Crashes)])
    return res


def test_report_is_self_contained(bench_out):
    html = bench_out.files["report"].read_text()
    assert html.startswith("<!DOCTYPE html>")
    assert not re.search(r'(src|href)="(?!data:)', html)  # no external file
    imgs = re.findall(r'<img alt="([^"]+)" src="data:image/png;base64,', html)
    assert {"precision", "success", "size_error", "cle_drawn-s0", "trajectory_edge-s0"} <= set(imgs)
    assert len(imgs) == len(list((bench_out.out / "plots").glob("*.png")))
    assert 'class="overall"' in html and "Metric rules" in html and "crashed" in html


def test_plots_are_pngs(bench_out):
    for name, path in bench_out.files.items():
        if path.suffix == ".png":
            with Image.open(path) as im:
                assert im.format == "PNG" and im.size[0] > 300 and im.size[1] > 200, name
                a = np.asarray(im.convert("L"))
                assert a.std() > 5, f"{name} looks blank"


def test_report_renders_in_headless_chromium(bench_out, tmp_path):
    _need_chromium()
    url = bench_out.files["report"].resolve().as_uri()
    r = _chromium("--dump-dom", url)
    assert r.returncode == 0, r.stderr[-2000:]
    dom = r.stdout
    for cls in ("overall", "scenario", "attribute attr-range", "attribute attr-sbr", "crashed-runs", "sequences"):
        assert f'<table class="{cls}">' in dom, cls
    n_img = len(re.findall(r'<img alt="[^"]+" src="data:image/png;base64,', dom))
    assert n_img == len(list((bench_out.out / "plots").glob("*.png"))) >= 5
    overall = dom.split('<table class="overall">')[1].split("</table>")[0]
    assert overall.count("<tr>") == 5  # header + 4 trackers
    assert ">oracle<" in overall and ">crashed<" in overall
    shot = tmp_path / "shot.png"
    r = _chromium(f"--screenshot={shot}", "--window-size=1200,2000", url)
    assert r.returncode == 0 and shot.is_file(), r.stderr[-2000:]
    with Image.open(shot) as im:
        assert im.size == (1200, 2000)
        a = np.asarray(im.convert("L"), dtype=float)
    assert a.std() > 20  # text and tables drawn, not a blank page
    assert (a < 128).mean() > 0.01


@pytest.mark.parametrize("suffix", [".png", ".gif", ".mp4"])
def test_cli_view(drawn, cli, tmp_path, suffix):
    store = drawn("drawn-s0", n_frames=10, absent=(4,))
    out = tmp_path / f"view{suffix}"
    r = cli("view", store, "--out", out, "--tracker", "oracle")
    if suffix == ".mp4" and r.returncode == 2 and "cannot write MP4" in r.stderr:
        pytest.skip("this OpenCV build has no MP4 writer")
    assert r.returncode == 0, r.stderr
    assert out.is_file() and out.stat().st_size > 1000
    if suffix == ".gif":
        with Image.open(out) as im:
            assert im.n_frames == 10 and im.size == (384, 384)
            im.seek(2)
            rgb = np.asarray(im.convert("RGB"))
            assert (rgb[..., 1] > 200).any() and (rgb[..., 0] > 200).any()  # green truth, red tracker
    if suffix == ".png":
        with Image.open(out) as im:
            assert im.size[0] > 600
    r = cli("view", store, "--out", tmp_path / "v.bmp")
    assert r.returncode == 2 and "suffix must be" in r.stderr
