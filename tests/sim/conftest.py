"""Helpers shared by the tests of sim/."""
import textwrap

import pytest

REQUIRED_SECTIONS = "[sensor]\n[laser]\n[detector]\n[atmosphere]\n"


@pytest.fixture
def scene_file(tmp_path):
    """``write(name, body)``: a scenario TOML ``tmp_path / name`` holding the empty required
    sections then ``body`` (dedented: ``[target]`` and the rest), with a unit box mesh
    ``box.stl`` beside it (for a relative ``mesh = "box.stl"``); returns its path."""
    import trimesh

    def write(name: str, body: str):
        trimesh.creation.box(extents=(1.0, 1.0, 1.0)).export(tmp_path / "box.stl")
        p = tmp_path / name
        p.write_text(REQUIRED_SECTIONS + textwrap.dedent(body).lstrip("\n"))
        return p

    return write
