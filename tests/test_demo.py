"""`gmapd demo` end to end: the smoke suite in CI, the real default suite marked slow."""
import json

import pytest


def _check(out, stdout):
    assert "Leaderboard" in stdout or "leaderboard" in stdout.lower()
    for name in ("leaderboard.md", "leaderboard.csv", "leaderboard.json", "report.html", "claims.md", "claims.json"):
        assert (out / name).is_file(), name
    board = json.loads((out / "leaderboard.json").read_text())
    assert board  # non-empty
    html = (out / "report.html").read_text()
    assert html.count("<img") >= 3 and "<table" in html
    assert any((out / "figures").glob("*.png"))


def test_demo_smoke_suite(tmp_path, cli):
    out = tmp_path / "out"
    r = cli("demo", "--out", out, "--suite", "smoke", timeout=1200)
    assert r.returncode == 0, r.stderr[-3000:]
    _check(out, r.stdout)
    assert "improved-meanshift" in r.stdout


@pytest.mark.slow
def test_demo_default_suite(tmp_path, cli):
    out = tmp_path / "out"
    r = cli("demo", "--out", out, timeout=1200)
    assert r.returncode == 0, r.stderr[-3000:]
    _check(out, r.stdout)


def test_a_figure_the_sequence_cannot_show_is_skipped_not_fatal(tmp_path):
    from benchmarks.figures import draw_all

    # 4-frame sequences: the fov-edge figure shows frames 40-60, which do not exist
    res = draw_all(tmp_path / "out", suite="default", frames=4, seeds=[0],
                   only=["fig13_fov_edge", "fig20_range"], progress=False)
    assert "fig13_fov_edge" in res.skipped and "range(40, 61)" in res.skipped["fig13_fov_edge"]
    assert "fig20_range" in res.figures and res.figures["fig20_range"].is_file()
