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
