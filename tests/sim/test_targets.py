"""Targets: the paper's Elf 4 sizes, spinning propellers and their swept disc, the other
vehicles, external meshes."""
import math
from pathlib import Path

import numpy as np
import pytest

from sim import targets
from sim.camera import Camera
from sim.pose import apply, rotation_ypr, transform
from sim.scenario import SensorConfig, TargetConfig
from sim.targets import ELF4_BODY_SIDE_M, ELF4_DEPLOYED_SIDE_M, side_extent_m

IRIS = Path(__file__).resolve().parents[2] / "meshes" / "iris.stl"  # meshes/README.md
SIDE_ON = rotation_ypr(-90.0, 0.0, 0.0)  # nose east: the default sensor (looking north) sees the right side


@pytest.fixture(scope="module", params=["disc", "blades"])
def elf4(request):
    return targets.create("elf4", propeller_blur=request.param)


def test_registry_lists_the_vehicles():
    assert {"plate", "sphere", "elf4", "fixed-wing", "bird", "balloon"} <= set(targets.names())
    with pytest.raises(ValueError, match="target.model: unknown target 'ufo'"):
        targets.create("ufo")


def test_elf4_side_view_is_the_papers_size(elf4):
    # docs/physics.md#targets-and-reflectance: body 289.5 x 180 mm, with propellers 490 x 194 mm, seen from the side
    W, H = side_extent_m(elf4.points(0.0, which="body"))
    assert (W, H) == pytest.approx(ELF4_BODY_SIDE_M, abs=1e-3)
    assert (W, H) == pytest.approx((0.2895, 0.180), abs=1e-3)
    assert elf4.extent_deployed_m == pytest.approx((0.490, 0.194), abs=1e-3)
    # the body's side box is centred on the reference point
    p = elf4.points(0.0, which="body")
    assert p[:, 1].min() + p[:, 1].max() == pytest.approx(0, abs=1e-6)
    assert p[:, 2].min() + p[:, 2].max() == pytest.approx(0, abs=1e-6)


def test_elf4_image_extent_side_on_equals_the_side_view(elf4):
    pose = transform(SIDE_ON, (0.0, 51.0, 50.0))
    W, H, theta = elf4.image_extent_m(0.0, pose, (0.0, 0.0, 50.0), which="body")
    assert (W, H) == pytest.approx(ELF4_BODY_SIDE_M, abs=1e-3) and theta == pytest.approx(0, abs=1e-9)
    W, H, _ = elf4.image_extent_m(0.0, pose, (0.0, 0.0, 50.0), which="deployed")
    assert (W, H) == pytest.approx(ELF4_DEPLOYED_SIDE_M, abs=1e-3)
    # pitching 20 deg nose down turns the box in the image, not its size
    pose = transform(rotation_ypr(-90.0, -20.0, 0.0), (0.0, 51.0, 50.0))
    W, H, theta = elf4.image_extent_m(0.0, pose, (0.0, 0.0, 50.0), which="body")
    assert (W, H) == pytest.approx(ELF4_BODY_SIDE_M, abs=1e-3)
    assert math.degrees(theta) == pytest.approx(20.0, abs=1e-6)  # up axis leans towards the nose (image right)


def _pixel_span(target, range_m, which="body"):
    sensor = SensorConfig()
    p = np.array([0.0, range_m, 50.0])
    px, _ = Camera.from_sensor(sensor).project(apply(transform(SIDE_ON, p), target.points(0.0, which=which)))
    return np.ptp(px[:, 0]), np.ptp(px[:, 1])


def test_elf4_pixel_size_at_51_m(elf4):
    ifov = math.radians(1.8) / 64
    w, h = _pixel_span(elf4, 51.0)
    assert 11 < w < 12 and 7 < h < 8
    # 11.56 x 7.19 px; the near pods sit 0.145 m closer (perspective, +0.3 %)
    assert w == pytest.approx(0.2895 / (51 * ifov), rel=5e-3)
    assert h == pytest.approx(0.180 / (51 * ifov), rel=5e-3)
    wd, hd = _pixel_span(elf4, 51.0, "deployed")
    assert wd == pytest.approx(0.490 / (51 * ifov), rel=5e-3)


@pytest.mark.parametrize("range_m", [700.0, 1000.0, 1500.0])
def test_elf4_beyond_700_m_is_at_most_one_pixel(range_m):
    w, h = _pixel_span(targets.create("elf4"), range_m)
    assert w < 1.0 and h < 1.0


def _rotor_angles(target):
    """Blade angle [deg] of each propeller part, from its transform (about the rotor axis)."""
    names = [f"prop_{r}" for r in target.info["rotors"]]

    def at(t):
        return np.array([math.degrees(math.atan2(T[1, 0], T[0, 0]))
                         for p, T in zip(target.parts, target.transforms(t)) if p.name in names])
    return at


def test_elf4_propellers_spin_and_counter_rotate():
    rpm = 3000.0
    tg = targets.create("elf4", propeller_blur="blades", propeller_rpm=rpm)
    ang = _rotor_angles(tg)
    dt = 1e-3  # 18 deg at 3000 rpm
    step = (ang(0.0101 + dt) - ang(0.0101) + 180) % 360 - 180
    expect = 360 * rpm / 60 * dt
    # fr, fl, rl, rr: DJI's numbering, fr and rl anticlockwise from above
    assert step == pytest.approx([expect, -expect, expect, -expect], abs=1e-9)
    assert np.allclose(targets.blade_angles_deg(tg, 0.0) % 360, [0, 45, 90, 135])
    # the blade tips move: a tip vertex of rotor fr turns about the rotor axis
    i = [p.name for p in tg.parts].index("prop_fr")
    tip = tg.parts[i].mesh.vertices[np.argmax(tg.parts[i].mesh.vertices[:, 0])]
    a0, a1 = (apply(tg.transforms(t)[i], tip[None])[0] for t in (0.0, dt))
    axis = np.array(tg.info["rotor_axes_m"][0])
    r0, r1 = a0[:2] - axis[:2], a1[:2] - axis[:2]
    turned = math.degrees(math.atan2(r0[0] * r1[1] - r0[1] * r1[0], r0 @ r1))
    assert turned == pytest.approx(expect, abs=1e-6)
    assert np.linalg.norm(r0) == pytest.approx(0.120, abs=1e-4)  # tip radius, 240 mm props


def test_spinning_propellers_stay_between_body_and_deployed_size():
    tg = targets.create("elf4", propeller_blur="blades")
    Ws, Hs = zip(*(side_extent_m(tg.points(t)) for t in np.linspace(0.0, 0.011, 23)))
    assert min(Ws) >= ELF4_BODY_SIDE_M[0] - 1e-9 and max(Ws) <= ELF4_DEPLOYED_SIDE_M[0] + 1e-9
    assert min(Hs) >= ELF4_BODY_SIDE_M[1] - 1e-9 and max(Hs) <= ELF4_DEPLOYED_SIDE_M[1] + 1e-9
    assert np.ptp(Ws) > 0.02  # it changes as the blades turn
    # disc model: the swept disc is the deployed envelope, whatever the time
    disc = targets.create("elf4")
    assert side_extent_m(disc.points(0.0)) == pytest.approx(ELF4_DEPLOYED_SIDE_M, abs=1e-3)
    assert all(np.allclose(a, b) for a, b in zip(disc.transforms(0.0), disc.transforms(0.0037)))


def _covered(tri2d, pts):
    """Points (P, 2) inside any triangle (F, 3, 2): sign tests, independent of shapely."""
    a, b, c = tri2d[:, 0], tri2d[:, 1], tri2d[:, 2]

    def side(p, q, r):
        return (q[:, None, 0] - p[:, None, 0]) * (r[None, :, 1] - p[:, None, 1]) - \
               (q[:, None, 1] - p[:, None, 1]) * (r[None, :, 0] - p[:, None, 0])

    s1, s2, s3 = side(a, b, pts), side(b, c, pts), side(c, a, pts)
    inside = ((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0))
    return inside.any(axis=0)


def test_swept_disc_opacity_is_the_blades_time_average():
    tg = targets.create("elf4", propeller_blur="blades")
    blades = tg.parts[[p.name for p in tg.parts].index("prop_fr")].mesh  # rotor frame
    R = 0.120
    z_lo, z_hi = blades.vertices[:, 2].min(), blades.vertices[:, 2].max()
    rng = np.random.default_rng(1)
    # edge-on: random points of the rim's side rectangle, random blade angles
    pts = np.c_[rng.uniform(-R, R, 4000), rng.uniform(z_lo, z_hi, 4000)]
    side = []
    for psi in np.linspace(0, 180, 12, endpoint=False):
        tri = blades.triangles @ rotation_ypr(psi, 0, 0).T
        side.append(_covered(tri[:, :, 1:], pts).mean())
    # plan view: random points of the disc
    r, a = R * np.sqrt(rng.uniform(0, 1, 4000)), rng.uniform(0, 2 * np.pi, 4000)
    plan = _covered(blades.triangles[:, :, :2], np.c_[r * np.cos(a), r * np.sin(a)]).mean()
    disc = targets.create("elf4")
    by = {p.name: p for p in disc.parts}
    assert by["prop_rim_fr"].opacity == pytest.approx(np.mean(side), abs=0.03)
    assert by["prop_disc_fr"].opacity == pytest.approx(plan, abs=0.015)
    assert 0.05 < by["prop_disc_fr"].opacity < 0.15  # solidity of a two-blade prop
    assert by["prop_rim_fr"].effective_reflectance == pytest.approx(0.40 * by["prop_rim_fr"].opacity)
    # the static API bakes the opacity into an opaque part
    flat = {p.name: p for p in targets.build("elf4")}
    assert flat["prop_rim_fr"].opacity == 1 and flat["prop_rim_fr"].reflectance == pytest.approx(
        by["prop_rim_fr"].effective_reflectance)
    # the swept volume spans the blades' axial extent, at the tip radius
    rim = by["prop_rim_fr"].mesh.vertices
    assert np.hypot(rim[:, 0], rim[:, 1]) == pytest.approx(R)
    assert (rim[:, 2].min(), rim[:, 2].max()) == pytest.approx((z_lo, z_hi))


@pytest.mark.parametrize("name", ["elf4", "fixed-wing", "bird", "balloon"])
def test_topology_is_fixed_and_parts_only_move(name):
    tg = targets.create(name)
    v0 = [p.mesh.vertices.copy() for p in tg.parts]
    pose = transform(rotation_ypr(30, 5, -4), (3.0, 80.0, 45.0))
    for t in (0.0, 0.013, 0.2):
        placed = tg.placed(t, pose)
        assert [p.name for p, _ in placed] == [p.name for p in tg.parts]
        for (p, T), v, L in zip(placed, v0, tg.transforms(t)):
            assert T.shape == (4, 4) and np.allclose(T, pose @ L)
            assert np.array_equal(p.mesh.vertices, v)  # meshes are never mutated
    # body parts do not move
    for b, T in zip(tg.body, tg.transforms(0.3)):
        if b:
            assert np.allclose(T, np.eye(4))


def test_build_keeps_the_flat_list_api():
    parts = targets.build("elf4")
    assert [p.name for p in parts][:3] == ["fuselage", "motors", "camera"]
    pts = np.vstack([p.mesh.vertices for p in parts])
    assert side_extent_m(pts) == pytest.approx(ELF4_DEPLOYED_SIDE_M, abs=1e-3)
    (plate,) = targets.build("plate", size_m=2.0)
    assert np.ptp(plate.mesh.vertices, axis=0) == pytest.approx([2.0, 0.0, 2.0])


def test_other_vehicles_have_their_sizes():
    fw = targets.create("fixed-wing")
    span = np.ptp(fw.points(0.0, which="body")[:, 0])
    assert 1.2 <= span <= 2.0
    assert fw.extent_deployed_m[0] > fw.extent_body_m[0]  # the nose propeller
    bird = targets.create("bird")
    assert 0.6 <= bird.info["span_m"] <= 1.0
    assert 0.6 <= np.ptp(bird.points(0.0)[:, 0]) <= 1.0
    bal = targets.create("balloon")
    body = bal.points(0.0, which="body")
    assert 0.3 <= np.ptp(body[:, 0]) <= 0.5 and 0.3 <= np.ptp(body[:, 2]) <= 0.5
    assert np.ptp(bal.points(0.0)[:, 2]) == pytest.approx(0.44 + 0.02 + 1.0, abs=0.02)  # with the string
    assert len(targets.create("balloon", string_m=0).parts) == 1


def test_bird_flaps_at_its_frequency():
    f = 5.0
    bird = targets.create("bird", flap_hz=f)
    i = [p.name for p in bird.parts].index("wing_r")

    v = bird.parts[i].mesh.vertices
    tip = v[v[:, 0] >= v[:, 0].max() - 1e-9]

    def tip_z(t):
        return apply(bird.transforms(t)[i], tip)[:, 2].mean()

    up, down = tip_z(0.25 / f), tip_z(0.75 / f)
    assert up > 0.2 and down < -0.05  # +45 deg / -25 deg of a 0.36 m wing
    assert tip_z(0.25 / f + 1 / f) == pytest.approx(up)  # periodic
    assert targets.flap_angle_deg(bird, 0.25 / f) == pytest.approx(45.0)
    left = [p.name for p in bird.parts].index("wing_l")
    vl = bird.parts[left].mesh.vertices
    zl = apply(bird.transforms(0.25 / f)[left], vl[vl[:, 0] <= vl[:, 0].min() + 1e-9])[:, 2].mean()
    assert zl == pytest.approx(up)  # the wings beat together


def test_from_config_applies_the_target_fields():
    cfg = TargetConfig(model="elf4", body_reflectance=0.6, propeller_reflectance=0.3, propeller_rpm=4000,
                       propeller_blur="blades")
    tg = targets.from_config(cfg)
    by = {p.name: p for p in tg.parts}
    assert by["fuselage"].reflectance == 0.6 and by["prop_fr"].reflectance == 0.3
    assert tg.info["propeller_rpm"] == 4000
    plate = targets.from_config(TargetConfig(model="plate", size_m=0.5, reflectance=0.8))
    assert plate.parts[0].reflectance == 0.8 and plate.extent_body_m == pytest.approx((0.0, 0.5))


def test_iris_mesh_loads_in_metres():
    (part,) = targets.load_mesh(IRIS)
    ext = np.sort(np.ptp(part.mesh.vertices, axis=0))
    assert ext == pytest.approx([0.114, 0.299, 0.478], abs=0.005)  # meshes/README.md: 0.30 x 0.48 x 0.11 m
    assert np.allclose(part.mesh.bounds.mean(axis=0), 0, atol=1e-9)
    (mm,) = targets.load_mesh(IRIS, unit="mm", scale=2.0)
    assert np.ptp(mm.mesh.vertices, axis=0) == pytest.approx(np.ptp(part.mesh.vertices, axis=0) * 2e-3)
    tg = targets.from_config(TargetConfig(mesh=IRIS))
    assert tg.body == (True,) and tg.extent_body_m == pytest.approx(tg.extent_deployed_m)


def test_load_mesh_rejects_bad_input(tmp_path):
    bad = tmp_path / "x.stl"
    bad.write_text("not a mesh")
    with pytest.raises(ValueError, match="target.mesh"):
        targets.load_mesh(bad)
    with pytest.raises(ValueError, match="target.propeller_blur"):
        targets.create("elf4", propeller_blur="smear")
