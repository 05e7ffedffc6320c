"""Fixtures of the fault-injection tests (helpers in tests/faults/helpers.py): an intact
store of the tiny scene made once per session, copies of it to damage."""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from tests.faults.helpers import TINY, TINY_EVENTS, gmapd


@pytest.fixture(scope="session")
def intact(tmp_path_factory) -> Path:
    """A complete, uninterrupted store of the tiny scene (read-only: copy it to change it)."""
    out = tmp_path_factory.mktemp("intact") / "tiny"
    res = gmapd("simulate", TINY, "--out", out, "--quiet")
    assert res.returncode == 0, res.stderr
    return out


@pytest.fixture(scope="session")
def intact_events(tmp_path_factory) -> Path:
    """A complete store of the tiny scene in events mode (read-only: copy it to change it)."""
    out = tmp_path_factory.mktemp("intact_events") / "tiny_events"
    res = gmapd("simulate", TINY_EVENTS, "--out", out, "--quiet")
    assert res.returncode == 0, res.stderr
    return out


@pytest.fixture
def copy_of(tmp_path):
    """``copy_of(store, name)``: a copy of a store under tmp_path."""

    def make(store, name="s"):
        dst = tmp_path / name
        shutil.copytree(store, dst)
        return dst

    return make

