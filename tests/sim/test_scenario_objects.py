"""Scenario ``[[objects]]`` (distractors, clutter): validation names the field path, and
scenarios without objects dump (and fingerprint) as before."""

import pytest

import sim
from sim.scenario import scenario_from_dict

GOOD = {"sensor": {}, "laser": {}, "detector": {}, "atmosphere": {}, "target": {"model": "plate"}}
DRONE = {"target": {"model": "elf4", "position_m": [1.0, 95.0, 50.0]}}


def make(objects):
    return {**{k: dict(v) for k, v in GOOD.items()}, "objects": objects}


def test_no_objects_leaves_the_dump_as_before():
    scn = scenario_from_dict(dict(GOOD))
    assert scn.objects == ()
    dump = scn.model_dump(mode="json")
    assert "objects" not in dump
    assert not {"width_m", "height_m", "layout_seed"} & set(dump["target"])
    # a stored scenario without the key reads back the same
    assert scenario_from_dict(dump) == scn


def test_objects_round_trip_through_the_dump():
    scn = scenario_from_dict(make([DRONE, {"name": "wall", "role": "clutter",
                                           "target": {"model": "building", "width_m": 20.0, "position_m": [0, 110, 0]}}]))
    assert [o.target.model for o in scn.objects] == ["elf4", "building"]
    assert scn.objects[0].flight is None and scn.objects[0].role == "distractor"
    dump = scn.model_dump(mode="json")
    assert dump["objects"][1]["target"]["width_m"] == 20.0
    assert "height_m" not in dump["objects"][1]["target"]
    assert scenario_from_dict(dump) == scn


BAD = [
    ([DRONE, {"target": {"model": "elf4"}, "flight": {"kind": "drift", "end_px": [3, 4]}}],
     "objects[1].flight.speed_m_s: required for flight kind 'drift'"),
    ([{"target": {"model": "elf4"}, "flight": {"kind": "hover", "speed_m_s": -1}}],
     "objects[0].flight.speed_m_s: must be > 0, got -1"),
    ([{"target": {"model": "ufo"}}], "objects[0].target.model: unknown target model 'ufo'"),
    ([{"flight": {"kind": "hover"}}], "objects[0].target: required field is missing"),
    ([DRONE, {"target": {"model": "elf4"}, "colour": "red"}], "objects[1].colour: unknown key"),
    ([{"target": {"model": "elf4"}, "role": "friend"}], "objects[0].role"),
    ([{"target": {"model": "building", "width_m": -3}}], "objects[0].target.width_m: must be > 0, got -3"),
    ([DRONE, {"target": {"model": "elf4", "width_m": 3.0}}],
     "objects[1].target.width_m: only used by models building, tree-line, got model 'elf4'"),
    ([{"target": {"model": "building", "layout_seed": 2}}],
     "objects[0].target.layout_seed: only used by model tree-line, got model 'building'"),
    ([{"target": {"model": "elf4"}, "flight": {"kind": "hover", "follow_lag_s": 0.1}}],
     "objects[0].flight.follow_lag_s: the sensor pointing follows the primary target's [flight] only"),
    ([{"target": {"model": "elf4"}, "flight": {"kind": "hover", "look_at_schedule": [[0, 0, 51, 50]]}}],
     "objects[0].flight.look_at_schedule: the sensor pointing follows the primary target's [flight] only"),
    ("elf4", "objects: input should be a valid tuple"),
]


@pytest.mark.parametrize("objects,message", BAD, ids=[m.split(":")[0] + str(i) for i, (_, m) in enumerate(BAD)])
def test_malformed_objects_name_the_field(objects, message):
    with pytest.raises(sim.ScenarioError) as exc:
        scenario_from_dict(make(objects))
    assert message in str(exc.value)


def test_toml_objects_and_relative_mesh(tmp_path, scene_file):
    p = scene_file("two.toml", """
        [target]
        model = "elf4"
        [[objects]]
        name = "other"
        target = { model = "elf4", position_m = [0.5, 95.0, 50.0] }
        flight = { kind = "drift", end_px = [10.0, 30.0], range_m = 95.0, speed_m_s = 2.0 }
        [[objects]]
        role = "clutter"
        [objects.target]
        mesh = "box.stl"
        position_m = [0.0, 110.0, 50.0]
    """)
    scn = sim.load_scenario(p)
    assert scn.objects[0].name == "other" and scn.objects[0].flight.kind == "drift"
    assert scn.objects[1].target.mesh == tmp_path / "box.stl"


def test_preflight_names_the_object():
    from sim.pipeline import preflight

    scn = scenario_from_dict(make([DRONE, {"target": {"model": "elf4"},
                                           "flight": {"kind": "drift", "start_px": [3, 4], "end_px": [3, 4], "speed_m_s": 1}}]))
    with pytest.raises(sim.ScenarioError, match=r"objects\[1\]\.flight\.end_px: must differ from start_px"):
        preflight(scn)


def test_preflight_names_the_object_whose_mesh_cannot_be_read(tmp_path, scene_file, monkeypatch):
    # an OSError building an object's target (a mesh gone or unreadable after validation)
    # names the object too, not only a ValueError
    from sim import targets
    from sim.pipeline import preflight

    scn = sim.load_scenario(scene_file("m.toml", """
        [target]
        model = "elf4"
        [[objects]]
        target = { mesh = "box.stl", position_m = [0.0, 110.0, 50.0] }
    """))
    real = targets.from_config

    def from_config(cfg):
        if cfg.mesh is not None:
            raise FileNotFoundError(2, "No such file or directory", str(cfg.mesh))
        return real(cfg)

    monkeypatch.setattr(targets, "from_config", from_config)
    with pytest.raises(sim.ScenarioError, match=r"^m: objects\[0\]\.target: \[Errno 2\] No such file or directory: .*box\.stl"):
        preflight(scn)

