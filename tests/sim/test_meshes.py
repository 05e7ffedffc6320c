"""The mesh files in meshes/: the exported built-in drone against its generator, the real
quadcopter mesh (3DR Iris) loaded, resolved from a scene by its repository path, and
rendered."""
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

import sim
from sim import targets
from sim.scenario import REPOSITORY_ROOT, resolve_mesh_path

MESHES = Path(__file__).resolve().parents[2] / "meshes"


def read_obj_parts(path: Path) -> list[dict]:
    """The ``o`` objects of an OBJ file written by :func:`sim.targets.write_obj`: name, the
    ``# part`` attributes, vertices (N, 3) and 0-based triangles (F, 3) of each."""
    parts, base = [], 0
    for line in path.read_text().splitlines():
        key, _, rest = line.partition(" ")
        if line.startswith("# part "):
            _, _, name, *kv = line.split()
            parts.append({"name": name, **dict(zip(kv[::2], kv[1::2])), "v": [], "f": [], "base": base})
        elif key == "o":
            assert parts and parts[-1]["name"] == rest
        elif key == "v":
            parts[-1]["v"].append([float(x) for x in rest.split()])
            base += 1
        elif key == "f":
            parts[-1]["f"].append([int(x) - 1 - parts[-1]["base"] for x in rest.split()])
    return [{**p, "v": np.array(p["v"]), "f": np.array(p["f"])} for p in parts]


def test_elf4_obj_is_the_generator_output():
    """meshes/elf4.obj is what ``write_obj(create("elf4"))`` writes: the same parts, in
    order, with their vertices to 1e-9 m, triangles, reflectances, opacities and body
    flags. Regenerate it with that call when the generator changes on purpose."""
    tg = targets.create("elf4")
    got = read_obj_parts(MESHES / "elf4.obj")
    assert [p["name"] for p in got] == [p.name for p in tg.parts]
    for g, part, body in zip(got, tg.flat_parts(0.0), tg.body):
        np.testing.assert_allclose(g["v"], part.mesh.vertices, rtol=0, atol=1e-9, err_msg=part.name)
        np.testing.assert_array_equal(g["f"], part.mesh.faces, err_msg=part.name)
        assert float(g["reflectance"]) == pytest.approx(part.reflectance, abs=1e-6)
        assert float(g["opacity"]) == pytest.approx(part.opacity, abs=1e-6)
        assert g["body"] == str(body).lower()


def test_write_obj_round_trips_through_the_mesh_loader(tmp_path):
    tg = targets.create("elf4", propeller_blur="blades")
    path = targets.write_obj(tg, tmp_path / "e.obj", t_s=0.0021)
    assert targets.write_obj(tg, tmp_path / "f.obj", t_s=0.0021).read_bytes() == path.read_bytes()
    (part,) = targets.load_mesh(path, center=False)  # trimesh: one mesh of every part, duplicates merged
    want = tg.points(0.0021)
    dist = [cKDTree(a).query(b)[0].max() for a, b in ((want, part.mesh.vertices), (part.mesh.vertices, want))]
    assert max(dist) < 1e-9 and len(part.mesh.faces) == sum(len(p.mesh.faces) for p in tg.parts)


def test_iris_mesh_is_in_the_repository_with_its_licence():
    readme = (MESHES / "README.md").read_text()
    assert "Copyright (c) 2015-2017, Dataspeed Inc." in readme and "iris.stl" in readme
    (part,) = targets.load_mesh(MESHES / "iris.stl")
    assert len(part.mesh.faces) == 79996
    assert np.ptp(part.mesh.vertices, axis=0) == pytest.approx([0.299, 0.478, 0.114], abs=0.005)


def test_scene_mesh_paths_resolve_against_the_repository_root(tmp_path, scene_file):
    assert resolve_mesh_path("meshes/iris.stl", tmp_path) == str(REPOSITORY_ROOT / "meshes" / "iris.stl")
    p = scene_file("far.toml", """
        [target]
        mesh = "meshes/iris.stl"
    """)  # a scenario file outside the repository
    assert sim.load_scenario(p).target.mesh == MESHES / "iris.stl"
    bad = scene_file("bad.toml", """
        [target]
        mesh = "meshes/nothing.stl"
    """)
    with pytest.raises(sim.ScenarioError, match=r"target\.mesh: file does not exist: meshes/nothing\.stl \(relative to the repository root"):
        sim.load_scenario(bad)
    scn = sim.catalog.load("validation/iris_hover")
    assert scn.target.mesh == MESHES / "iris.stl"


def test_iris_hover_renders_the_mesh_side_on():
    pytest.importorskip("mitsuba")
    from sim.backend import BackendError, set_variant

    try:
        set_variant("llvm_ad_mono")
    except BackendError as exc:  # pragma: no cover - depends on the machine
        pytest.skip(f"no Mitsuba LLVM backend: {exc}")
    from sim.render import Renderer

    scn = sim.with_overrides(sim.catalog.load("validation/iris_hover"), **{"render.spp": 4})
    res = Renderer(scn, sample_budget=0, coverage_grid=4).render(seed=0)
    t = res.truth
    assert t.visible and t.center_px == pytest.approx([31.5, 31.5], abs=1e-9)
    assert t.range_m == pytest.approx(60.0)
    assert t.size_body_m == pytest.approx([0.478, 0.114], abs=0.005)  # its 0.48 m side across the image
    cols = np.flatnonzero(t.coverage.sum(axis=0) > 0)
    assert len(cols) == pytest.approx(0.478 / (60.0 * scn.sensor.ifov_rad), abs=2)  # ~16 px wide
    assert res.signal_photons.sum() > 0
