"""benchmarks.perf.pipeline: its rows (a real, short run: slow) and the goals rows its
``goals()`` gives (the process pipeline as after, the thread pipeline as before)."""
import pytest

from benchmarks.perf import pipeline


@pytest.fixture(scope="module")
def row():
    return pipeline.pipeline_rows(3, repeats=1)[0]


@pytest.mark.slow
def test_pipeline_rows_time_the_process_and_the_thread_pipeline(row):
    assert row["pipeline"] == "process" and row["frames"] == 3
    assert row["pipeline_fps"] > 0 and row["thread_pipeline_fps"] > 0 and row["render_alone_fps"] > 0
    assert row["child_cpu_ms_per_frame"] > 0, "the finishing processes' CPU was not measured"
    assert row["cpu_bound_fps"] == pytest.approx(
        row["cores"] * 1e3 / (row["pipeline_cpu_ms_per_frame"] + row["child_cpu_ms_per_frame"]))
    g = pipeline.goals([row])
    assert set(g) == {"pipeline_over_render", "pipeline_fps_hover"}


def _row(scene, **kw):
    base = {"benchmark": "pipeline", "scene": scene, "frames": 20, "pipeline": "process", "pipeline_fps": 12.0,
            "thread_pipeline_fps": 11.0, "render_alone_fps": 20.0, "pipeline_over_render": 1.6,
            "thread_over_render": 1.9, "process_over_thread": 0.85, "serial_over_render": 2.8,
            "cpu_over_render": 1.5, "thread_cpu_over_render": 1.7, "drjit_threads": 2, "pipeline_drjit_threads": 1,
            "render_cpu_ms_per_frame": 61.0, "render_pt_cpu_ms_per_frame": 44.0, "pipeline_cpu_ms_per_frame": 49.0,
            "child_cpu_ms_per_frame": 45.0, "cpu_bound_fps": 21.3, "startup_s": 3.8, "detector_ms_per_frame": 31.0,
            "reconstruct_ms_per_frame": 22.0, "encode_ms_per_frame": 3.0, "cores": 2, "load_avg_1min_start": 5.3,
            "load_avg_1min": 4.3}
    return {**base, **kw}


def test_goals_report_the_process_pipeline_with_the_thread_one_as_before():
    g = pipeline.goals([_row("elf4_hover_100m"), _row("elf4_long_range_oracle_gate", pipeline_fps=5.7,
                                                      thread_pipeline_fps=3.1),
                        {"benchmark": "scale", "speedup_2_over_1": 1.5}])
    assert set(g) == {"pipeline_over_render", "pipeline_fps_hover", "pipeline_fps_long_range"}
    assert g["pipeline_over_render"]["after"] == 1.6 and g["pipeline_over_render"]["before"] == 1.9
    assert g["pipeline_over_render"]["cpu"] == 1.5
    assert g["pipeline_fps_long_range"]["after"] == 5.7 and g["pipeline_fps_long_range"]["before"] == 3.1
    assert "load average 5.3-4.3" in g["pipeline_fps_hover"]["detail"]
    assert pipeline.goal_fps("elf4_long_range_oracle_gate") == 20.0 and pipeline.goal_fps("elf4_hover_100m") == 30.0


def test_too_few_frames_for_a_steady_state_is_refused():
    with pytest.raises(ValueError, match="frames: .* >= 3"):
        pipeline.pipeline_rows(2, repeats=1)
