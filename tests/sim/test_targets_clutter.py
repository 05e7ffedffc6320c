"""Static clutter targets (``building``, ``tree-line``): extents, materials, seeding."""
import numpy as np
import pytest

from sim import targets
from sim.scenario import TargetConfig


def test_building_facade_extents_and_windows():
    t = targets.create("building", width_m=30.0, height_m=21.0)
    wall, glass = t.parts
    assert (wall.name, glass.name) == ("wall", "glass")
    assert wall.reflectance == 0.30 and glass.reflectance == 0.05
    lo, hi = wall.mesh.bounds
    np.testing.assert_allclose(lo, [-15.0, 0.0, 0.0])
    np.testing.assert_allclose(hi, [15.0, 0.5, 21.0])
    # one window per 3 m bay on each 3.5 m floor: 10 x 6, two triangles each, facing the sensor (-y)
    assert t.info["windows"] == 60 and len(glass.mesh.faces) == 120
    np.testing.assert_allclose(glass.mesh.face_normals, np.tile([0.0, -1.0, 0.0], (120, 1)), atol=1e-12)
    glo, ghi = glass.mesh.bounds
    assert glo[1] == ghi[1] == pytest.approx(-0.02)  # 2 cm proud of the wall
    assert glo[2] == pytest.approx(0.9) and ghi[2] == pytest.approx(5 * 3.5 + 0.9 + 1.8)
    assert ghi[0] - glo[0] == pytest.approx(9 * 3.0 + 1.5)
    assert all(t.body)
    assert sum(len(p.mesh.faces) for p in t.parts) < 1000


def test_tree_line_extents_and_seeding():
    t = targets.create("tree-line", width_m=40.0, height_m=10.0, layout_seed=3)
    trunks, crowns = t.parts
    assert crowns.reflectance == 0.45 and trunks.reflectance == 0.30
    assert t.info["trees"] == 8
    h = np.array(t.info["height_m"])
    assert np.all((h >= 8.0) & (h <= 12.0))
    lo, hi = np.vstack([p.mesh.bounds for p in t.parts]).min(0), np.vstack([p.mesh.bounds for p in t.parts]).max(0)
    assert lo[2] == pytest.approx(0.0) and hi[2] == pytest.approx(h.max())  # feet on the ground, tallest crown top
    assert -20.0 - 1.0 - 0.22 * 12 * 1.15 < lo[0] < -15.0 and 15.0 < hi[0] < 20.0 + 1.0 + 0.22 * 12 * 1.15
    assert -1.5 - 0.22 * 12 * 1.15 < lo[1] and hi[1] < 1.5 + 0.22 * 12 * 1.15
    assert 1000 < sum(len(p.mesh.faces) for p in t.parts) < 6000
    again = targets.create("tree-line", width_m=40.0, height_m=10.0, layout_seed=3)
    np.testing.assert_array_equal(again.parts[1].mesh.vertices, crowns.mesh.vertices)
    other = targets.create("tree-line", width_m=40.0, height_m=10.0, layout_seed=4)
    assert not np.array_equal(other.info["height_m"], t.info["height_m"])


def test_clutter_from_config():
    b = targets.from_config(TargetConfig(model="building", width_m=12.0, height_m=9.0, body_reflectance=0.4))
    assert b.parts[0].reflectance == 0.4
    assert np.ptp(b.points()[:, 0]) == pytest.approx(12.0) and np.ptp(b.points()[:, 2]) == pytest.approx(9.0)
    tl = targets.from_config(TargetConfig(model="tree-line", width_m=10.0, layout_seed=1))
    assert tl.info["trees"] == 2 and tl.info["layout_seed"] == 1


@pytest.mark.parametrize("name,params,message", [
    ("building", {"width_m": 0.0}, "width_m"),
    ("building", {"glass_reflectance": 1.5}, "glass_reflectance"),
    ("building", {"window_m": (3.5, 1.8)}, "do not fit"),
    ("tree-line", {"height_m": -1.0}, "height_m"),
])
def test_clutter_rejects_bad_parameters(name, params, message):
    with pytest.raises(ValueError, match=message):
        targets.create(name, **params)
