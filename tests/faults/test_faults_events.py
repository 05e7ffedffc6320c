"""Events mode: each frame's raw event arrays (``events/<frame>/<name>``) are in the chunk
manifest and verified before they are decoded, like the frame's other arrays. A damaged
events chunk or metadata file makes ``inspect`` exit 2 with one line naming the store,
frame and array, the Python reader raise StoreError, and ``--resume`` re-render the frame
bit-exact."""
from __future__ import annotations

import json
import signal

import numpy as np
import pytest
import zarr

from sim.sequence import open_sequence
from sim.store import StoreError

from tests.faults.helpers import (FRAMES, TINY_EVENTS, gmapd, gmapd_popen, kill_after, one_error_line, snapshot,
                                  truncate)

BAD = 2  # the damaged frame


def _events_dir(store, frame: int, name: str):
    return store / "events" / str(frame) / name


def damage_events(store, how: str, name: str = "pulse") -> None:
    d = _events_dir(store, BAD, name)
    c = d / "c" / "0"
    if how == "truncated":
        truncate(c)
    elif how == "swapped":  # the same array of another frame: a valid zstd chunk
        c.write_bytes((_events_dir(store, BAD + 1, name) / "c" / "0").read_bytes())
    elif how == "deleted":
        c.unlink()
    elif how == "retyped":  # metadata edited: same item size, another dtype (decodes "fine")
        meta = json.loads((d / "zarr.json").read_text())
        assert meta["data_type"] == "uint32"
        meta["data_type"] = "int32"
        (d / "zarr.json").write_text(json.dumps(meta))
    elif how == "group-deleted":  # the frame's whole events group
        import shutil

        shutil.rmtree(store / "events" / str(BAD))
    else:  # pragma: no cover
        raise ValueError(how)


def test_events_are_in_the_manifest_and_read_back_exactly(intact_events):
    """The record's manifest names every events array; the verified reader returns what
    zarr itself decodes (dtype, shape, values), and ``inspect`` finds the store intact."""
    meta = zarr.open_group(str(intact_events), mode="r").attrs["gmapd"]
    assert [k for k in meta["chunk_manifest"] if k.startswith("events/")] == [
        "events/col", "events/pulse", "events/row", "events/tdc_bin"]
    seq = open_sequence(intact_events)
    g = zarr.open_group(str(intact_events), mode="r")
    for i in range(FRAMES):
        ev = seq.events(i)
        assert set(ev) == {"col", "pulse", "row", "tdc_bin"}
        for k, v in ev.items():
            ref = g["events"][str(i)][k]
            assert v.dtype == ref.dtype and np.array_equal(v, ref[...]), (i, k)
        assert ev["pulse"].size > 0  # the plate is seen: real events, not empty arrays
    res = gmapd("inspect", intact_events, "--quiet")
    assert res.returncode == 0, res.stderr
    assert "all written frames match the manifest" in res.stdout


@pytest.mark.parametrize("how,problem", [
    ("truncated", "does not match its SHA-256"), ("retyped", "does not match its SHA-256"),
    ("group-deleted", "events array missing"),
    pytest.param("swapped", "does not match its SHA-256", marks=pytest.mark.slow),
    pytest.param("deleted", "chunk file missing", marks=pytest.mark.slow)])
def test_damaged_events_fail_inspect_and_the_reader(intact_events, copy_of, how, problem):
    s = copy_of(intact_events)
    damage_events(s, how)
    res = gmapd("inspect", s, "--quiet")
    name = "col" if how == "group-deleted" else "pulse"  # the first array named, in manifest order
    one_error_line(res, str(s), f"frame {BAD}, array 'events/{name}'", problem, "1 bad frame")
    seq = open_sequence(s)
    with pytest.raises(StoreError, match=f"frame {BAD}, array 'events/{name}'"):
        seq.events(BAD)
    assert seq.events(BAD + 1)["pulse"].size > 0  # the other frames still read


def test_resume_rerenders_damaged_events_bit_exact(intact_events, copy_of):
    s = copy_of(intact_events)
    damage_events(s, "truncated")
    damage_events(s, "retyped", "tdc_bin")
    res = gmapd("simulate", TINY_EVENTS, "--out", s, "--resume", "--quiet")
    assert res.returncode == 0, res.stderr
    assert "wrote 1 frames" in res.stdout, res.stdout
    assert snapshot(s) == snapshot(intact_events)
    assert gmapd("inspect", s, "--quiet").returncode == 0


def _drop_events_from_manifest(store) -> None:
    """Make the store one written before events were in the manifest (format 2, events
    on disk, manifest rows of the other arrays only)."""
    root = json.loads((store / "zarr.json").read_text())
    rec = root["attributes"]["gmapd"]
    keep = [j for j, k in enumerate(rec["chunk_manifest"]) if not k.startswith("events/")]
    rec["chunk_manifest"] = [rec["chunk_manifest"][j] for j in keep]
    (store / "zarr.json").write_text(json.dumps(root))
    meta_p = store / "chunk_sha256" / "zarr.json"
    meta = json.loads(meta_p.read_text())
    meta["shape"][1] = meta["chunk_grid"]["configuration"]["chunk_shape"][1] = len(keep)
    meta_p.write_text(json.dumps(meta))
    for i in range(FRAMES):
        c = store / "chunk_sha256" / "c" / str(i) / "0" / "0"
        c.write_bytes(np.frombuffer(c.read_bytes(), np.uint8).reshape(-1, 32)[keep].tobytes())


def test_events_outside_the_manifest_are_refused_not_read(intact_events, copy_of, tmp_path):
    """A store whose events the manifest does not cover (an older gmapd's): ``inspect``
    says so (exit 2, naming the store, a frame and 'events'), the reader refuses them
    (never returns unverified events, nor None as if there were none), the other arrays
    still read, and --resume refuses rather than mixing layouts."""
    s = copy_of(intact_events)
    _drop_events_from_manifest(s)
    res = gmapd("inspect", s, "--quiet")
    one_error_line(res, str(s), "frame 0, array 'events'", "not in the chunk manifest", "--force")
    seq = open_sequence(s)
    with pytest.raises(StoreError, match="array 'events': events not in the chunk manifest"):
        seq.events(1)
    assert seq[1].intensity.shape == (8, 8)
    res = gmapd("simulate", TINY_EVENTS, "--out", s, "--resume", "--quiet")
    one_error_line(res, str(s), "chunk manifest covers", "--force")


def test_killed_events_run_resumes_bit_exact(intact_events, tmp_path):
    """kill -9 at a (fixed-seed) random frame of an events-mode run, --resume: the bytes of
    the uninterrupted run, events and manifest included."""
    out = tmp_path / "s"
    k = int(np.random.default_rng(7).integers(1, FRAMES - 1))
    p = gmapd_popen("simulate", TINY_EVENTS, "--out", out, "--quiet")
    done = kill_after(p, out, k, signal.SIGKILL)
    assert p.returncode == -signal.SIGKILL and done < FRAMES, (p.returncode, done)
    res = gmapd("simulate", TINY_EVENTS, "--out", out, "--resume", "--quiet")
    assert res.returncode == 0, res.stderr
    assert f"wrote {FRAMES - done} frames" in res.stdout, (done, res.stdout)
    assert snapshot(out) == snapshot(intact_events)
