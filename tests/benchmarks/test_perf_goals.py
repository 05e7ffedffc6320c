"""The `gmapd perf` goals table (benchmarks/perf/goals.py, suite.py) from rows made by hand:
every row of the issue in its order, before measured or quoted, met worked out, a module's
goals() plugging its rows in, and the JSON."""
import json

import pytest

from benchmarks.perf import goals, suite


def _stored(name, ms, cpu, read, hist):
    return {"tracker": name, "scene": "elf4_hover_100m", "frames": 39, "ms_per_frame": ms, "cpu_ms_per_frame": cpu,
            "read_ms_per_frame": read, "read_cpu_ms_per_frame": read / 2, "with_read_ms": ms + (read if hist else 0),
            "sees_histogram": hist, "repeats": 3, "lost_frames": 0}


RESULTS = {
    "trackers_stored": [_stored("range-gated", 3.0, 2.5, 6.0, True), _stored("improved-meanshift", 0.25, 0.2, 6.0, False)],
    "render": [{"target": "elf4", "mode": "crop", "window_px": 24, "spp": 64, "build_s": 1.0, "first_frame_s": 2.0,
                "steady_frame_s": 0.011, "steady_min_s": 0.010, "frames": 10}],
    "memory": [{"benchmark": "memory", "scene": "recede", "peak_rss_mib_100_frames": 300.0,
                "peak_rss_mib_400_frames": 345.0, "peak_ratio": 1.15}],
    "meta": [{"cpu_count": 2, "load_avg_1min_start": 1.0, "load_avg_1min": 2.0, "seconds": 10.0, "cpu_seconds": 9.0}],
}


def test_every_issue_row_in_order_before_quoted_or_measured_and_met():
    rows = suite.goal_table(RESULTS)
    assert [r.key for r in rows] == [g.key for g in goals.GOALS]
    by = {r.key: r for r in rows}
    rg = by["tracker_range_gated_ms"]
    assert (rg.after, rg.cpu, rg.before, rg.before_quoted, rg.met) == (3.0, 2.5, 9.0, False, False)
    assert rg.source == "trackers" and "9 ms" in rg.before_text and "quoted" not in rg.before_text
    ims = by["tracker_improved_meanshift_ms"]
    assert ims.met is True and ims.before == 0.36 and ims.before_quoted and ims.before_text == "0.36 ms (quoted)"
    ren = by["render_steady_ms"]  # render.py has no goals(): read from its rows
    assert ren.after == pytest.approx(11.0) and ren.met and ren.before == 38.0 and ren.before_quoted
    mem = by["memory_peak_ratio"]
    assert mem.after == pytest.approx(1.15) and mem.met is False and "345 MiB" in mem.detail
    for k in ("pipeline_over_render", "bench_paper_s", "dask_2_over_1", "simulate_paper_s"):
        assert by[k].after is None and by[k].met is None and by[k].after_text == "not run"
    assert by["bench_paper_s"].before_text == "? (quoted)"
    assert by["simulate_paper_s"].before_text == "54.0 min (quoted)"


def test_a_modules_goals_plug_in_and_a_bound_is_inclusive(monkeypatch):
    from benchmarks.perf import render

    monkeypatch.setattr(render, "goals", lambda rows: {"render_steady_ms": {"after": 12.0, "before": 30.0,
                                                                             "detail": "frozen"}}, raising=False)
    r = {x.key: x for x in suite.goal_table(RESULTS)}["render_steady_ms"]
    assert (r.after, r.before, r.before_quoted, r.met, r.detail) == (12.0, 30.0, False, True, "frozen")


def test_table_text_and_json(tmp_path):
    rows = suite.goal_table(RESULTS)
    text = suite.format_table(rows, RESULTS["meta"][0])
    for g in goals.GOALS:
        assert g.measure[:30] in text
    assert "not run" in text and "NO" in text and "load average" in text
    suite.write_json(tmp_path / "p.json", RESULTS, rows)
    d = json.loads((tmp_path / "p.json").read_text())
    assert [g["key"] for g in d["goals"]] == [g.key for g in goals.GOALS]
    assert d["goals"][5]["after"] == 3.0 and d["results"]["memory"][0]["peak_ratio"] == 1.15


def test_a_failed_module_is_a_row_that_says_so():
    res = dict(RESULTS, memory=[{"benchmark": "memory", "error": "ValueError: closed loop"}])
    r = {x.key: x for x in suite.goal_table(res)}["memory_peak_ratio"]
    assert r.after is None and r.met is None and r.detail == "memory failed: ValueError: closed loop"


def test_pipeline_rows_as_the_pipeline_module_writes_them():
    row = {"benchmark": "pipeline", "scene": "elf4_hover_100m", "frames": 20, "pipeline_fps": 31.0,
           "render_alone_fps": 40.0, "pipeline_over_render": 1.29, "serial_over_render": 1.6, "cpu_over_render": 1.4,
           "drjit_threads": 2, "pipeline_cpu_ms_per_frame": 50.0}
    by = {x.key: x for x in suite.goal_table(dict(RESULTS, pipeline=[row]))}
    assert by["pipeline_fps_hover"].met and by["pipeline_over_render"].met
    assert by["simulate_paper_s"].after == pytest.approx(10050 / 31.0)  # long range at the hover rate
    assert "lower bound" in by["simulate_paper_s"].detail


def test_long_range_pipeline_row_fills_its_goal_and_the_simulate_estimate():
    hover = {"benchmark": "pipeline", "scene": "elf4_hover_100m", "frames": 20, "pipeline_fps": 20.0,
             "render_alone_fps": 25.0, "pipeline_over_render": 1.25, "serial_over_render": 1.6, "cpu_over_render": 1.4,
             "drjit_threads": 2}
    lr = dict(hover, scene=suite.LONG_RANGE_SCENE, pipeline_fps=8.0)
    by = {x.key: x for x in suite.goal_table(dict(RESULTS, pipeline=[hover], pipeline_long_range=[lr]))}
    assert by["pipeline_fps_long_range"].after == 8.0 and by["pipeline_fps_long_range"].met is False
    assert by["simulate_paper_s"].after == pytest.approx(5250 / 20.0 + 4800 / 8.0)
    assert "hover rate" not in by["simulate_paper_s"].detail and "closed loop" in by["simulate_paper_s"].detail
    failed = dict(RESULTS, pipeline=[hover], pipeline_long_range=[{"benchmark": "pipeline", "error": "boom"}])
    r = {x.key: x for x in suite.goal_table(failed)}["pipeline_fps_long_range"]
    assert r.after is None and r.detail == "pipeline_long_range failed: boom"
