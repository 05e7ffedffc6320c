"""Sequence store: frame-by-frame writing, partial stores, resume guards, manifests."""
import numpy as np
import pytest

from sim.safe_output import OutputError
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
    w.close()  # one writer at a time
    w = SequenceWriter(tmp_path / "s", SPECS, 3, {"fingerprint": "y"}, force=True)
    assert not w.done_frames().any()


def test_refuses_to_overwrite_foreign_directory(tmp_path):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "thesis.tex").write_text("precious")
    with pytest.raises(StoreError, match="not a gmapd sequence store"):
        SequenceWriter(d, SPECS, 3, {"fingerprint": "x"}, resume=True)
    with pytest.raises(StoreError, match="not a gmapd sequence store"):
        SequenceWriter(d, SPECS, 3, {"fingerprint": "x"})
    with pytest.raises(OutputError, match="gmapd did not write"):
        SequenceWriter(d, SPECS, 3, {"fingerprint": "x"}, force=True)
    assert sorted(p.name for p in d.iterdir()) == ["thesis.tex"]  # not even a lock file
    assert (d / "thesis.tex").read_text() == "precious"


def test_corrupted_chunk_is_detected(tmp_path):
    w = SequenceWriter(tmp_path / "s", SPECS, 2, {"fingerprint": "x"})
    for i in range(2):
        w.write_frame(i, frame(i))
    w.finish()
    # overwrite frame 1's chunk of "a" with valid-looking data of another frame
    g = __import__("zarr").open_group(str(tmp_path / "s"), mode="r+")
    g["a"][1] = frame(7)["a"]
    assert verify(tmp_path / "s") == [(1, "array 'a': chunk does not match its SHA-256 in the manifest "
                                           "(corrupt, truncated or replaced)")]
    # and a chunk file truncated on disk
    chunk = next((tmp_path / "s" / "h" / "c" / "0").rglob("*"))
    while chunk.is_dir():
        chunk = next(chunk.iterdir())
    chunk.write_bytes(b"\x00garbage")
    bad = dict(verify(tmp_path / "s"))
    assert 0 in bad and bad[0].startswith("array 'h': chunk does not match")


def test_write_frame_rejects_wrong_arrays(tmp_path):
    w = SequenceWriter(tmp_path / "s", SPECS, 2, {"fingerprint": "x"})
    with pytest.raises(ValueError, match="missing"):
        w.write_frame(0, {"a": frame(0)["a"]})
    with pytest.raises(ValueError, match=r"data\['a'\]: shape"):
        w.write_frame(0, {"a": np.zeros((5, 4)), "h": frame(0)["h"]})


ALL_KINDS = [  # one array per codec chain of the store: blosc (histogram), zstd (image), raw (few numbers)
    ArraySpec("hist", (6, 7, 50), "u2", 0), ArraySpec("img", (6, 7), "f4", np.nan), ArraySpec("center", (2,), "f8", np.nan),
    ArraySpec("flag", (), "u1", 0), ArraySpec("t", (), "f8", np.nan),
]


def kinds_frame(i):
    rng = np.random.default_rng(100 + i)
    h = np.where(rng.random((6, 7, 50)) < 0.05, rng.integers(0, 40, (6, 7, 50)), 0).astype(np.uint16)
    return {"hist": h, "img": rng.random((6, 7), dtype=np.float32), "center": rng.random(2), "flag": np.uint8(i % 2),
            "t": np.float64(0.01 * i)}


def _files(root):
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name not in ("zarr.json", ".gmapd.lock")}


def test_encoded_frames_write_the_bytes_zarr_writes(tmp_path):
    """The frame encoder (compression and hash off the writer, e.g. on a Dask worker)
    writes chunk files byte-identical to zarr's own ``array[i] = value``, and the same
    manifest; a resumed store takes encoded frames too; a foreign layout is refused."""
    from sim.store import _write_all

    ref = SequenceWriter(tmp_path / "ref", ALL_KINDS, 3, {"fingerprint": "x"})
    for i in range(3):  # zarr's own write path
        arrays = {k: np.ascontiguousarray(np.asarray(v).astype(ref.specs[k].dtype)) for k, v in kinds_frame(i).items()}
        _write_all([(ref._arrays[k], i, a) for k, a in arrays.items()])
        ref._finish_frame(i, arrays, None)  # chunk manifest from the files zarr wrote, then the checksum
    ref.finish()
    w = SequenceWriter(tmp_path / "enc", ALL_KINDS, 3, {"fingerprint": "x"})
    enc = w.encoder()
    assert enc is not None
    import pickle

    enc = pickle.loads(pickle.dumps(enc))  # as sent to a worker
    w.write_frame(0, enc.encode(0, kinds_frame(0)))
    w.write_frame(2, kinds_frame(2))  # arrays: encoded by the writer itself
    w.close()
    w = SequenceWriter(tmp_path / "enc", ALL_KINDS, 3, {"fingerprint": "x"}, resume=True)
    assert w.done_frames().tolist() == [True, False, True]
    w.write_frame(1, enc.encode(1, kinds_frame(1)))
    w.finish()
    assert _files(tmp_path / "enc") == _files(tmp_path / "ref")
    assert verify(tmp_path / "enc") == [] and manifest(tmp_path / "enc") == manifest(tmp_path / "ref")
    other = SequenceWriter(tmp_path / "other", SPECS, 3, {"fingerprint": "x"})
    with pytest.raises(StoreError, match="another store layout"):
        other.write_frame(0, enc.encode(0, kinds_frame(0)))
    with pytest.raises(ValueError, match="not 1"):
        w.write_frame(1, enc.encode(0, kinds_frame(0)))


def test_resume_refuses_a_store_whose_arrays_have_another_dtype(tmp_path):
    """A partial store written with a uint16 histogram (before histograms of M <= 255 became
    uint8) is not resumed with uint8 chunks, which its codecs would misread."""
    w = SequenceWriter(tmp_path / "s", SPECS, 3, {"fingerprint": "x"})
    w.write_frame(0, frame(0))
    w.close()
    narrow = [SPECS[0], ArraySpec("h", (4, 5, 3), "u1", 0)]
    with pytest.raises(StoreError, match=r"array 'h' is stored as uint16 .* writes uint8 .*--force"):
        SequenceWriter(tmp_path / "s", narrow, 3, {"fingerprint": "x"}, resume=True)
    SequenceWriter(tmp_path / "s", SPECS, 3, {"fingerprint": "x"}, resume=True).close()  # same layout: resumed
