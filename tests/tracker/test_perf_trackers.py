"""The tracker speed benchmark (benchmarks/perf/trackers.py): a tiny run and the summary logic."""
import pytest

from benchmarks.perf import trackers as perf


def test_run_times_every_tracker_on_a_tiny_sequence():
    rows = perf.run(n_frames=4, repeats=1)
    assert sorted(r["tracker"] for r in rows) == ["camshift-kalman", "improved-meanshift", "kalman",
                                                  "meanshift", "opencv-csrt", "opencv-kcf", "opencv-mil",
                                                  "range-gated"]
    for r in rows:
        assert r["us_per_frame"] > 0 and r["frames_per_s"] == pytest.approx(1e6 / r["us_per_frame"])
        assert r["lost_frames"] == 0
    text = perf.format_table(rows)
    assert "improved-meanshift / camshift-kalman time ratio" in text and "goal 2000" in text


def _row(name, us):
    return {"tracker": name, "us_per_frame": us, "cpu_us_per_frame": us, "frames_per_s": 1e6 / us,
            "n_frames": 10, "repeats": 1, "lost_frames": 0}


def test_summary_by_hand():
    s = perf.summary([_row("improved-meanshift", 400.0), _row("camshift-kalman", 250.0),
                      _row("kalman", 200.0)])
    assert s["fastest"] == "kalman" and not s["paper_claim_lightest_holds"]
    assert s["improved_over_camshift_kalman"] == pytest.approx(1.6)
    assert s["improved_fps"] == pytest.approx(2500.0) and s["improved_meets_goal"]
    s = perf.summary([_row("improved-meanshift", 600.0), _row("camshift-kalman", 900.0)])
    assert s["paper_claim_lightest_holds"] and not s["improved_meets_goal"]


def test_goals_cite_the_quoted_session_and_the_measured_floor():
    row = {"tracker": "range-gated", "scene": "elf4_hover_100m", "frames": 39, "ms_per_frame": 6.0,
           "cpu_ms_per_frame": 5.5, "read_ms_per_frame": 1.0, "read_cpu_ms_per_frame": 0.9, "with_read_ms": 7.0,
           "sees_histogram": True, "repeats": 3, "lost_frames": 0, "one_pass_ms": 0.16, "float64_ms": 1.2,
           "bins": 1638400, "dtype": "uint8"}
    ims = dict(row, tracker="improved-meanshift", sees_histogram=False, ms_per_frame=0.5, cpu_ms_per_frame=0.5)
    for k in ("one_pass_ms", "float64_ms", "bins", "dtype"):
        ims.pop(k)
    g = perf.goals([row, ims])
    rg = g["tracker_range_gated_ms"]
    assert rg["after"] == 6.0 and rg["cpu"] == 5.5 and rg["before"] == 7.0
    assert "floor: one pass over the 1.6 M histogram bins 0.16 ms" in rg["detail"]
    b, a = perf.SESSION5["range-gated"]["elf4_hover_100m"]
    assert f"elf4_hover_100m {b:.2f} -> {a:.2f}" in rg["detail"]
    assert g["tracker_improved_meanshift_ms"]["after"] == 0.5
    assert "numpy/OpenCV calls" in g["tracker_improved_meanshift_ms"]["detail"]


def test_floor_times_one_pass_over_the_histograms():
    import numpy as np

    class F:  # what _floor reads of a frame
        def __init__(self, h):
            self.histogram = h

    rng = np.random.default_rng(0)
    frames = [F(rng.integers(0, 3, (8, 8, 50)).astype(np.uint8)) for _ in range(3)] + [F(None)]
    fl = perf._floor(frames, 2)
    assert fl["bins"] == 8 * 8 * 50 and fl["dtype"] == "uint8"
    assert fl["one_pass_ms"] > 0 and fl["float64_ms"] > 0
    assert perf._floor([F(None)], 2) == {}


def test_side_by_side_times_an_old_commits_package_beside_the_current_one(tmp_path):
    import subprocess

    from pathlib import Path

    root = Path(perf.__file__).resolve().parents[2]
    head = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                          check=True).stdout.strip()
    old = perf.old_tracker_package(head, tmp_path)
    assert old.__name__ == f"tracker_at_{head}" and old.create("range-gated").name == "range-gated"
    assert old.create("range-gated").__class__ is not perf.tracker.create("range-gated").__class__
    frames, box = perf._sequence(6, 0)
    rows = perf.side_by_side(old, frames, names=("range-gated", "improved-meanshift"), repeats=2)
    assert [r["tracker"] for r in rows] == ["range-gated", "improved-meanshift"]
    for r in rows:
        assert r["frames"] == 5 and r["before_cpu_ms"] > 0 and r["after_cpu_ms"] > 0
        assert r["cpu_ratio"] == pytest.approx(r["before_cpu_ms"] / r["after_cpu_ms"])
    with pytest.raises(RuntimeError, match="--against"):
        perf.old_tracker_package("no-such-commit", tmp_path / "x")
