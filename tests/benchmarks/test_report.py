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


_PROBE = """<script>
window.addEventListener('load', () => {
  const nb = [...document.querySelectorAll('span.nb')];
  const out = document.createElement('pre'); out.id = 'probe';
  out.textContent = JSON.stringify({
    n_nb: nb.length, wrapped: nb.filter(s => s.getClientRects().length > 1).map(s => s.textContent),
    page: [document.documentElement.scrollWidth, window.innerWidth],
    wide: Object.fromEntries([...document.querySelectorAll('div.wide')].map(d => [d.firstChild.className, [d.scrollWidth, d.clientWidth]])),
    imgs_out: [...document.images].filter(i => i.getBoundingClientRect().right > window.innerWidth + 1).length});
  (window.parent === window ? document.body : window.parent.document.body).appendChild(out);
});
</script>"""


@pytest.mark.parametrize("width", [390, 1280])
def test_report_reads_on_a_phone_and_a_laptop(bench_out, tmp_path, width):
    """The viewport tag; at a phone's 390 px and at 1280 px no confidence interval wraps
    inside its cell, the page never scrolls sideways (a wide table scrolls in its own box)
    and no image overflows."""
    import json

    _need_chromium()
    html = bench_out.files["report"].read_text()
    assert '<meta name="viewport" content="width=device-width, initial-scale=1">' in html
    page = tmp_path / "probe.html"
    page.write_text(html.replace("</body>", _PROBE + "</body>"))
    # headless Chromium's window is at least 500 px wide: a 390 px iframe gives the phone's viewport
    frame = tmp_path / "phone.html"
    frame.write_text(f'<!DOCTYPE html><html><body style="margin:0"><iframe src="{page.name}" '
                     f'style="width:{width}px;height:900px;border:0"></iframe></body></html>')
    r = _chromium("--allow-file-access-from-files", f"--window-size={max(width, 500) + 20},900",
                  "--virtual-time-budget=5000", "--dump-dom", frame.as_uri())
    assert r.returncode == 0, r.stderr[-2000:]
    m = re.search(r'<pre id="probe">([^<]*)</pre>', r.stdout)
    assert m, r.stdout[-2000:]
    got = json.loads(m.group(1))
    assert got["page"][1] == width
    assert got["n_nb"] > 20 and got["wrapped"] == []
    assert got["page"][0] <= width and got["imgs_out"] == 0
    if width < 500:  # the overall table is wider than a phone: it scrolls in its box, not the page
        sw, cw = got["wide"]["overall"]
        assert sw > cw


@pytest.mark.parametrize("suffix", [".png", ".gif", ".mp4"])
def test_cli_view(drawn, cli, tmp_path, suffix):
    store = drawn("drawn-s0", n_frames=10, absent=(4,))
    out = tmp_path / f"view{suffix}"
    r = cli("view", store, "--out", out, "--tracker", "oracle")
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


_PLAY_PAGE = """<!DOCTYPE html><html><body><pre id="out">pending</pre>
<video id="v" muted playsinline preload="auto" src="%s"></video>
<script>
const v = document.getElementById('v'), out = document.getElementById('out');
v.addEventListener('error', () => { out.textContent = 'error ' + (v.error && v.error.code); });
v.addEventListener('loadeddata', () => {
  const c = document.createElement('canvas'); c.width = v.videoWidth; c.height = v.videoHeight;
  const g = c.getContext('2d'); g.drawImage(v, 0, 0);
  const d = g.getImageData(0, 0, c.width, c.height).data;
  let s = 0, red = 0;
  for (let i = 0; i < d.length; i += 4) { s += d[i] + d[i+1] + d[i+2]; if (d[i] > 150 && d[i+1] < 100) red++; }
  out.textContent = JSON.stringify({readyState: v.readyState, duration: v.duration, videoWidth: v.videoWidth,
    videoHeight: v.videoHeight, mean: s / (d.length / 4 * 3), red: red});
});
</script></body></html>"""


def test_view_mp4_is_h264_that_chromium_plays(drawn, cli, tmp_path):
    """`gmapd view --out x.mp4` writes H.264 (yuv420p, even size, index first) and headless
    Chromium decodes it: ready, its duration and size, and the first frame's pixels
    (its mean level and the red tracker box as PyAV decodes them)."""
    import json

    import av

    store = drawn("drawn-s0", n_frames=10, absent=(4,))
    out = tmp_path / "view.mp4"
    r = cli("view", store, "--out", out, "--tracker", "oracle")
    assert r.returncode == 0, r.stderr
    head = out.read_bytes()[:4096]
    assert head[4:8] == b"ftyp" and b"moov" in head  # +faststart: the index before the data
    with av.open(str(out)) as c:
        st = c.streams.video[0]
        assert st.codec_context.name == "h264" and st.pix_fmt == "yuv420p"
        assert (st.width, st.height) == (384, 384) and st.width % 2 == 0 == st.height % 2
        first = next(c.decode(st)).to_ndarray(format="rgb24").astype(float)
        red = int(((first[..., 0] > 150) & (first[..., 1] < 100)).sum())
        n = 1 + sum(1 for _ in c.decode(st))
    assert n == 10
    _need_chromium()
    page = tmp_path / "play.html"
    page.write_text(_PLAY_PAGE % out.name)
    r = _chromium("--allow-file-access-from-files", "--virtual-time-budget=10000", "--dump-dom", page.as_uri())
    assert r.returncode == 0, r.stderr[-2000:]
    m = re.search(r'<pre id="out">([^<]*)</pre>', r.stdout)
    assert m and m.group(1).startswith("{"), (m and m.group(1), r.stderr[-2000:])
    got = json.loads(m.group(1))
    assert got["readyState"] >= 2 and got["videoWidth"] == 384 and got["videoHeight"] == 384
    assert got["duration"] == pytest.approx(10 / 12.0, abs=0.05)
    assert got["mean"] == pytest.approx(first.mean(), abs=1.5)
    assert red > 50 and got["red"] == pytest.approx(red, rel=0.2)
