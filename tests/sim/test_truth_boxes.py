"""The three truth boxes (sim/truth_boxes.py): closed forms on drawn coverage maps, and the
renderer's boxes against the geometry recomputed for old stores (sim/truth_rescore.py)."""
import numpy as np
import pytest

from sim.truth_boxes import IMAGED_MIN_COVERAGE, box_centers, check_truth, imaged_box


def _sides(box):
    return sorted(np.linalg.norm(np.roll(box, -1, axis=0) - box, axis=1)[:2])


def test_imaged_box_is_the_pixels_at_least_half_covered():
    cov = np.zeros((16, 16), np.float32)
    cov[5:8, 3:9] = 1.0          # rows 5..7, cols 3..8 full
    cov[4, 3:9] = 0.5            # a half-covered row above: counts (>= half a full pixel)
    cov[8, 3:9] = 0.49           # just under half below: does not
    cov[5:8, 9] = 0.2            # a faint edge: does not
    box = imaged_box(cov)
    assert _sides(box) == pytest.approx([4.0, 6.0])   # rows 4..7, cols 3..8 as unit squares
    assert box_centers(box) == pytest.approx([5.5, 5.5])
    assert box.min(axis=0) == pytest.approx([2.5, 3.5]) and box.max(axis=0) == pytest.approx([8.5, 7.5])
    assert IMAGED_MIN_COVERAGE == 0.5


def test_imaged_box_of_a_subpixel_target_and_of_nothing():
    cov = np.zeros((8, 8), np.float32)
    cov[2, 5], cov[2, 6] = 0.3, 0.1
    box = imaged_box(cov)   # no pixel reaches half: the most-covered pixel's square
    assert _sides(box) == pytest.approx([1.0, 1.0]) and box_centers(box) == pytest.approx([5.0, 2.0])
    assert np.isnan(imaged_box(np.zeros((8, 8)))).all()
    with pytest.raises(ValueError, match="truth: must be one of body, deployed, imaged"):
        check_truth("hull")


def test_rendered_boxes_match_the_geometry_of_old_stores():
    """The renderer's body box is what sim.truth_rescore recomputes from the scenario
    (how stores without it are rescored); the body is inside the deployed box and
    narrower than it (the propeller discs), and the imaged box is the coverage's."""
    pytest.importorskip("mitsuba")
    from sim.backend import BackendError, set_variant

    try:
        set_variant("llvm_ad_mono")
    except BackendError as exc:  # pragma: no cover - depends on the machine
        pytest.skip(f"no Mitsuba LLVM backend: {exc}")
    from sim import catalog
    from sim.pipeline import FrameSimulator
    from sim.scenario import with_overrides
    from sim.truth_rescore import body_boxes_from_scenario

    scn = with_overrides(catalog.load("elf4_hover_100m"), **{"run.frames": 3, "render.spp": 1})
    fs = FrameSimulator(scn)
    r = fs.render(2)
    t = r.result.truth
    body = body_boxes_from_scenario(scn, scn.run.seed, [r.time_s])[0]
    np.testing.assert_allclose(body, t.corners_body_px, atol=1e-9)
    np.testing.assert_allclose(t.corners_imaged_px, imaged_box(t.coverage))
    wb, wd = max(_sides(t.corners_body_px)), max(_sides(t.corners_px))
    assert 10.0 < wb < 13.0 and wd > 1.4 * wb   # ~11.3 px body, ~19 px with the discs at 51 m
    assert np.linalg.norm(box_centers(t.corners_body_px) - t.center_px) < 0.5
