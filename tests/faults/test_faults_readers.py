"""Readers verify: a truncated, swapped or deleted chunk makes track / export / view /
bench fail with exit 2 and one line naming the store, frame and array (bench ranks the
intact sequences and leaves the bad one out); inspect never crashes on a damaged Blosc
chunk; --resume re-renders damaged frames bit-exact and leaves an intact store alone."""
from __future__ import annotations

import json

import pytest

from sim.store import StoreError, StoreReader

from tests.faults.helpers import FRAMES, TINY, chunk, gmapd, one_error_line, snapshot, stat_snapshot, truncate

BAD = 2  # the damaged frame


def damage(store, how: str, array: str = "intensity"):
    c = chunk(store, array, BAD)
    if how == "truncated":
        truncate(c)
    elif how == "swapped":  # another frame's valid chunk
        c.write_bytes(chunk(store, array, BAD + 1).read_bytes())
    elif how == "deleted":
        c.unlink()
    else:  # pragma: no cover
        raise ValueError(how)


def _run_reader(cmd: str, store, tmp_path):
    if cmd == "track":
        return gmapd("track", store, "--tracker", "oracle", "--out", tmp_path / "r.json")
    if cmd == "export":
        return gmapd("export", store, "--out", tmp_path / "exp")
    if cmd == "view":
        return gmapd("view", store, "--out", tmp_path / "v.png")
    if cmd == "bench":
        return gmapd("bench", "--sequence", store, "--trackers", "oracle", "--out", tmp_path / "b", "--quiet")
    raise ValueError(cmd)  # pragma: no cover


FAST = [("truncated", "track"), ("swapped", "track"), ("deleted", "track"),
        ("truncated", "export"), ("swapped", "view"), ("deleted", "bench")]
ALL = [(h, c) for h in ("truncated", "swapped", "deleted") for c in ("track", "export", "view", "bench")]


@pytest.mark.parametrize("how,cmd", FAST + [pytest.param(h, c, marks=pytest.mark.slow) for h, c in ALL
                                            if (h, c) not in FAST])
def test_damaged_chunk_fails_the_reader(intact, copy_of, tmp_path, how, cmd):
    s = copy_of(intact)
    damage(s, how)
    res = _run_reader(cmd, s, tmp_path)
    one_error_line(res, str(s), f"frame {BAD}", "'intensity'", "--resume")
    assert not (tmp_path / "exp").exists() and not (tmp_path / "v.png").exists()  # nothing half-written
    assert not (tmp_path / "r.json").exists()


def test_bench_ranks_the_intact_sequences_and_leaves_the_damaged_one_out(intact, copy_of, tmp_path):
    good, bad = copy_of(intact, "good"), copy_of(intact, "bad")
    damage(bad, "swapped", "histogram")  # read lazily, while the tracker runs
    res = gmapd("bench", "--sequence", good, "--sequence", bad, "--trackers", "oracle,range-gated",
                "--out", tmp_path / "b", "--quiet")
    line = one_error_line(res, "1 sequence(s) left out", str(bad), f"frame {BAD}", "'histogram'")
    assert str(good) not in line
    board = json.loads((tmp_path / "b" / "leaderboard.json").read_text())
    assert [q["id"] for q in board["sequences"]] == ["good"]
    assert {r["sequence"] for r in board["per_sequence"]} == {"good"}


def test_inspect_never_crashes_on_a_half_truncated_blosc_chunk(intact, copy_of):
    """The issue's segfault (7 of 11 runs): the chunk is hashed, found bad, never decoded;
    inspect reports the store, then exits 2 with one line naming the first bad frame."""
    s = copy_of(intact)
    truncate(chunk(s, "histogram", BAD))
    for _ in range(5):
        res = gmapd("inspect", s, "--quiet")
        line = one_error_line(res, str(s), f"frame {BAD}, array 'histogram'", "SHA-256", "1 bad frame", "--resume")
        assert res.stderr.strip() == line  # --quiet: the line is all there is on stderr
        assert f"frame {BAD}: array 'histogram': chunk does not match its SHA-256" in res.stdout
    r = StoreReader(s)
    with pytest.raises(StoreError, match=f"frame {BAD}, array 'histogram'"):
        r.read("histogram", BAD)
    assert r.read("histogram", BAD + 1).shape[-1] > 1  # the others read


def test_inspect_names_the_first_of_several_bad_frames(intact, copy_of):
    """Every damage is in the report (stdout, or the JSON's ``problems``); the one error line
    names the first: the lowest frame, its first damaged array."""
    s = copy_of(intact)
    damage(s, "deleted", "range_m")
    (chunk(s, "intensity", BAD + 2)).write_bytes(chunk(s, "intensity", 0).read_bytes())
    res = gmapd("inspect", s, "--json")
    one_error_line(res, f"{s}: frame {BAD}, array 'range_m': chunk file missing", "2 bad frames")
    info = json.loads(res.stdout)  # the bar went to stderr: stdout is the JSON alone
    assert [(p["frame"], p["problem"]) for p in info["problems"]] == [
        (BAD, "array 'range_m': chunk file missing"),
        (BAD + 2, "array 'intensity': chunk does not match its SHA-256 in the manifest (corrupt, truncated or replaced)")]
    assert info["error"] == f"{s}: frame {BAD}, array 'range_m': chunk file missing"


def test_resume_rerenders_a_damaged_frame_bit_exact(intact, copy_of):
    s = copy_of(intact)
    truncate(chunk(s, "histogram", BAD))
    (chunk(s, "range_m", BAD + 1)).unlink()
    res = gmapd("simulate", TINY, "--out", s, "--resume", "--quiet")
    assert res.returncode == 0, res.stderr
    assert "wrote 2 frames" in res.stdout
    assert snapshot(s) == snapshot(intact)
    assert gmapd("inspect", s).returncode == 0


def test_resume_on_a_complete_intact_store_writes_nothing(intact, copy_of):
    s = copy_of(intact)
    before = stat_snapshot(s)
    res = gmapd("simulate", TINY, "--out", s, "--resume", "--quiet")
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == f"store complete: {FRAMES} frames verified, nothing to do"
    assert stat_snapshot(s) == before


def _as_format_1(store):
    """Turn a store into one of format 1 (before the chunk manifest and the marker)."""
    import shutil

    shutil.rmtree(store / "chunk_sha256")
    (store / ".gmapd").unlink()
    root = json.loads((store / "zarr.json").read_text())
    rec = root["attributes"]["gmapd"]
    rec["format_version"] = 1
    del rec["chunk_manifest"]
    (store / "zarr.json").write_text(json.dumps(root))


def test_format_1_store_is_refused_by_readers_and_replaced_by_force(intact, copy_of, tmp_path):
    """Format 1 has no chunk manifest: its chunks cannot be checked before a decoder runs,
    so every reader refuses it (exit 2, one line naming the store, its format and the
    fix) and leaves it as it is; --resume refuses too; --force re-simulates it."""
    s = copy_of(intact)
    _as_format_1(s)
    before = stat_snapshot(s)
    for res in (gmapd("inspect", s, "--quiet"),
                gmapd("track", s, "--tracker", "oracle", "--out", tmp_path / "r.json")):
        one_error_line(res, str(s), "store format 1 has no chunk manifest", "cannot be verified before", "--force")
    assert not (tmp_path / "r.json").exists()
    res = gmapd("simulate", TINY, "--out", s, "--resume", "--quiet")
    one_error_line(res, str(s), "store format 1 has no chunk manifest", "--force")
    assert stat_snapshot(s) == before  # refused, untouched
    res = gmapd("simulate", TINY, "--out", s, "--force", "--quiet")
    assert res.returncode == 0, res.stderr
    assert snapshot(s) == snapshot(intact)
