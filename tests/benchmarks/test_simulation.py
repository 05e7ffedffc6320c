"""benchmarks.simulation: where a [servo] scenario's tracker name is checked and its
in-loop tracker created; open or closed loop chosen for the CLI, the suites and datasets."""
import pytest

import tracker
from benchmarks.simulation import check_loop_tracker, loop_tracker
from sim import catalog
from sim.scenario import ScenarioError, scenario_from_dict, with_overrides

BASE = {"sensor": {}, "laser": {}, "detector": {}, "atmosphere": {}, "target": {"model": "elf4"}}


def test_unknown_loop_tracker_names_the_field():
    scn = scenario_from_dict({**BASE, "name": "s", "servo": {"tracker": "nope"}})  # the simulator accepts any name
    with pytest.raises(ScenarioError, match=r"^s: servo\.tracker: unknown tracker 'nope'; known: .*improved-meanshift"):
        check_loop_tracker(scn)
    with pytest.raises(ScenarioError, match=r"servo\.tracker: unknown tracker 'nope'"):
        loop_tracker(scn)
    check_loop_tracker(scenario_from_dict(dict(BASE)))  # open loop: nothing to check


def test_loop_tracker_is_a_fresh_instance_of_the_named_one():
    scn = with_overrides(catalog.load("elf4_cross_sky_servo"), **{"servo.tracker": "improved-meanshift"})
    a, b = loop_tracker(scn), loop_tracker(scn)
    assert type(a) is type(tracker.create("improved-meanshift")) and a is not b


def bad_servo_scene(tmp_path):
    """elf4_cross_sky_servo with an unregistered in-loop tracker."""
    src = (catalog.SCENES_DIR / "elf4_cross_sky_servo.toml").read_text()
    assert 'tracker = "' in src
    bad = tmp_path / "bad.toml"
    bad.write_text("\n".join('tracker = "nope"' if line.startswith("tracker =") else line
                             for line in src.splitlines()))
    return bad


def test_cli_unknown_loop_tracker_exits_2_before_writing(tmp_path, cli):
    r = cli("simulate", bad_servo_scene(tmp_path), "--out", tmp_path / "out", "--frames", "2", "--quiet")
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1
    assert r.stderr.startswith("error: bad: servo.tracker: unknown tracker 'nope'; known: ")
    assert not (tmp_path / "out").exists()


def test_dataset_checks_the_loop_tracker_before_writing(tmp_path, cli):
    from sim.dataset import make_dataset

    spec = tmp_path / "ds.toml"
    spec.write_text(f'sequences = 2\nframes = 2\nseed = 0\nscenes = ["{bad_servo_scene(tmp_path)}"]\n')
    with pytest.raises(ScenarioError, match=r"servo\.tracker: unknown tracker 'nope'"):
        make_dataset(spec, tmp_path / "out", loop_tracker=loop_tracker, progress=False)
    with pytest.raises(ValueError, match=r"sequence 0 \(scene .*bad.toml\): servo: a closed-loop scene needs "
                                         r"its in-loop tracker"):
        make_dataset(spec, tmp_path / "out", progress=False)
    assert not (tmp_path / "out").exists()
    r = cli("dataset", spec, "--out", tmp_path / "out", "--quiet")
    assert r.returncode == 2 and "servo.tracker: unknown tracker 'nope'" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()
