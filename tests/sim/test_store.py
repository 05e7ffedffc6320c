"""Sequence store: frame-by-frame writing, partial stores, resume guards, manifests."""
import numpy as np
import pytest

from sim.store import ArraySpec, SequenceWriter, StoreError, frame_checksum, manifest, open_group, verify

SPECS = [ArraySpec("a", (4, 5), "f4", np.nan), ArraySpec("h", (4, 5, 3), "u2", 0)]


def frame(i):
    rng = np.random.default_rng(i)
    return {"a": rng.random((4, 5), dtype=np.float32), "h": rng.integers(0, 9, (4, 5, 3)).astype(np.uint16)}


def test_write_read_complete(tmp_path):
    w = SequenceWriter(tmp_path / "s", SPECS, 3, {"fingerprint": "x"})
    for i in (2, 0, 1):  # any order
        w.write_frame(i, frame(i))
    w.finish()
    g = open_group(tmp_path / "s")
    np.testing.assert_array_equal(g["a"][1], frame(1)["a"])
    assert verify(tmp_path / "s") == []
    assert manifest(tmp_path / "s")[0] == frame_checksum(frame(0)).hex()


def test_partial_store_is_refused_and_never_looks_complete(tmp_path):
    w = SequenceWriter(tmp_path / "s", SPECS, 3, {"fingerprint": "x"})
    w.write_frame(0, frame(0))
    with pytest.raises(StoreError, match="partial"):
        open_group(tmp_path / "s")
    with pytest.raises(StoreError, match="not written"):
        w.finish()
    assert [p for _, p in verify(tmp_path / "s")] == ["not written", "not written"]


def test_existing_store_needs_resume_or_force(tmp_path):
    SequenceWriter(tmp_path / "s", SPECS, 3, {"fingerprint": "x"}).write_frame(0, frame(0))
    with pytest.raises(StoreError, match="already exists"):
        SequenceWriter(tmp_path / "s", SPECS, 3, {"fingerprint": "x"})
    with pytest.raises(StoreError, match="different scenario"):
        SequenceWriter(tmp_path / "s", SPECS, 3, {"fingerprint": "y"}, resume=True)
    w = SequenceWriter(tmp_path / "s", SPECS, 3, {"fingerprint": "x"}, resume=True)
    assert w.done_frames().tolist() == [True, False, False]
    w = SequenceWriter(tmp_path / "s", SPECS, 3, {"fingerprint": "y"}, force=True)
    assert not w.done_frames().any()


def test_refuses_to_overwrite_foreign_directory(tmp_path):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "thesis.tex").write_text("precious")
    with pytest.raises(StoreError, match="not a sequence store"):
        SequenceWriter(d, SPECS, 3, {"fingerprint": "x"}, resume=True)
    with pytest.raises(StoreError, match="already exists"):
        SequenceWriter(d, SPECS, 3, {"fingerprint": "x"})
    assert (d / "thesis.tex").read_text() == "precious"


def test_corrupted_chunk_is_detected(tmp_path):
    w = SequenceWriter(tmp_path / "s", SPECS, 2, {"fingerprint": "x"})
    for i in range(2):
        w.write_frame(i, frame(i))
    w.finish()
    # overwrite frame 1's chunk of "a" with valid-looking data of another frame
    g = __import__("zarr").open_group(str(tmp_path / "s"), mode="r+")
    g["a"][1] = frame(7)["a"]
    assert verify(tmp_path / "s") == [(1, "checksum mismatch")]
    # and a chunk file truncated on disk
    chunk = next((tmp_path / "s" / "h" / "c" / "0").rglob("*"))
    while chunk.is_dir():
        chunk = next(chunk.iterdir())
    chunk.write_bytes(b"\x00garbage")
    bad = dict(verify(tmp_path / "s"))
    assert 0 in bad and bad[0].startswith("unreadable")


def test_write_frame_rejects_wrong_arrays(tmp_path):
    w = SequenceWriter(tmp_path / "s", SPECS, 2, {"fingerprint": "x"})
    with pytest.raises(ValueError, match="missing"):
        w.write_frame(0, {"a": frame(0)["a"]})
    with pytest.raises(ValueError, match=r"data\['a'\]: shape"):
        w.write_frame(0, {"a": np.zeros((5, 4)), "h": frame(0)["h"]})
