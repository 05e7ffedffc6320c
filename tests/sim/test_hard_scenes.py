"""The hard scenes (scenes/hard/, suite ``hard``): several objects end to end."""
import numpy as np
import pytest

import sim
from sim import catalog

HARD = ["hard/elf4_crossing_drones", "hard/elf4_with_bird", "hard/elf4_building", "hard/elf4_trees"]
CONTROL = "hard/elf4_control_100m"  # the same drone alone


def test_hard_scenes_and_suite_load():
    assert set(HARD) <= set(catalog.scene_names())
    suite = catalog.load_suite("hard")
    assert sorted(e["scene"] for e in suite["entries"]) == sorted(HARD + [CONTROL])
    assert not catalog.load(CONTROL).objects
    for name in HARD:
        scn = catalog.load(name)
        assert scn.objects and scn.description
        det = scn.detector
        assert det.gate_mode == "oracle-truth" and det.gate_width_m == 30.0
        # every object starts inside the 30 m gate centred on the tracked drone
        from sim.pipeline import object_trajectories
        from sim.flight import trajectory

        r0 = trajectory(scn).pose(0.0).range_m
        for o, tr in zip(scn.objects, object_trajectories(scn, 0)):
            y = tr.pose(0.0).position_m[1]  # the sensor looks north: y is the range along the axis
            assert abs(y - r0) < 15.0, (name, o.name)


pytest.importorskip("mitsuba")


def test_crossing_drones_end_to_end(tmp_path):
    seq = sim.simulate(catalog.load("hard/elf4_crossing_drones"), out=tmp_path / "x", frames=3, seed=0, progress=False)
    assert len(seq) == 3
    c = seq.array("objects_center_px")
    r = seq.array("objects_range_m")
    assert c.shape == (3, 1, 2) and r.shape == (3, 1)
    assert r[0, 0] == pytest.approx(95.0, abs=0.5) and seq.array("true_range_m")[0] == pytest.approx(100.0, abs=0.5)
    assert c[0, 0, 0] == pytest.approx(54.0, abs=1.0) and seq.array("center_px")[0, 0] == pytest.approx(12.0, abs=1.0)
    f = seq[2]
    np.testing.assert_array_equal(f.extras["objects_center_px"], c[2])
    assert f.truth.visible
    # the other drone returns light but is not target coverage: signal where the truth says none
    assert f.signal_photons[f.truth.coverage == 0].sum() > 0.5 * f.signal_photons[f.truth.coverage > 0].sum()
    from sim.summary import render_text, summary

    info = summary(tmp_path / "x")
    assert info["scenario"]["objects"] == [{"name": "elf4_b", "role": "distractor", "model": "elf4"}]
    assert "elf4_b (elf4, distractor)" in render_text(info)
    # frame 2 alone, from a fresh simulator, gives the stored bytes (same seed, same bytes)
    from sim.pipeline import FrameSimulator

    data, _ = FrameSimulator(seq.scenario, seed=0).frame(2)
    for k in ("intensity", "histogram", "coverage", "objects_center_px", "signal_photons"):
        np.testing.assert_array_equal(data[k], seq.array(k)[2], err_msg=k)


def test_smoke_every_tracker_runs_on_a_hard_scene_scored_against_the_drone(tmp_path):
    """Smoke test of the pipeline (simulate -> harness -> every tracker -> score) on a scene
    with clutter; the one claim checked beyond "it runs" is that the truth the trackers are
    scored against is the drone's alone, with the facade returning light around it."""
    import math

    from benchmarks import harness

    sim.simulate(catalog.load("hard/elf4_building"), out=tmp_path / "b", frames=3, seed=1, progress=False)
    data = harness.load_sequence(tmp_path / "b")
    for f in data.frames:
        t = f.truth
        # the Elf 4 alone is covered (measured 11.5 px at 100 m), not the 40 m facade behind
        # it, which returns signal into nearly every pixel (measured 99.9 %)
        assert t.visible and 5.0 < t.coverage.sum() < 30.0
        assert (f.signal_photons > 0).mean() > 0.5 and (f.signal_photons[~t.mask] > 0).sum() > 1000
    for spec in harness.resolve_trackers(None):
        s = harness.score(harness.track_sequence(spec, data), data)
        assert {"success_auc", "precision_2px"} <= set(s), spec.name
        assert 0.0 <= s["success_auc"] <= 1.0 and not math.isnan(s["success_auc"]), spec.name
