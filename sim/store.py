"""Sequence store: a directory holding a Zarr v3 group, chunked one frame per chunk.

Layout::

    DIR/zarr.json            group; attributes hold the record below under "gmapd"
    DIR/<array>/...          (N, ...) arrays, chunk (1, ...): one chunk per frame
    DIR/checksum/...         (N, 32) uint8: SHA-256 of each finished frame (manifest)
    DIR/events/<i>/...       per-frame sparse event arrays (events mode only)

The record (``store.meta``) carries the format version, the validated scenario, the
seed, the frame count, software versions, and ``status`` = ``"partial"`` until the last
frame is written, then ``"complete"``. A frame counts as written only once its checksum
row is non-zero, and the checksum is written after all of that frame's arrays, so a
killed run leaves no frame that looks finished but is not; ``--resume`` continues with
the frames whose checksum is missing. Readers refuse a partial store unless asked.

Checksums hash the decoded array bytes (name, dtype, shape, data) in a fixed order, so
they do not depend on compression, chunk layout, worker count or timestamps.

Codecs (:func:`_compressor`): the histogram Blosc LZ4 with bit-shuffle, the images zstd,
the few-number truth arrays raw.

Writing: :class:`FrameEncoder` (from :meth:`SequenceWriter.encoder`, picklable) turns a
frame's arrays into its chunk files' bytes, through the same numcodecs codecs and
configuration as zarr (byte-identical files, tested), and its checksum; the writer then
only stores bytes (``store.set``, all of a frame's chunks in one round trip to zarr's I/O
loop, the checksum last). The encoding, most of a write's CPU time, can so run where the
frame was made (a Dask worker, the in-process helper). Measured on elf4_hover_100m
(64 x 64 x 400): encode 5 ms + write 2 ms per frame, against 15-22 ms for zarr's own
``array[i] = value`` (still used for codecs the encoder does not reproduce).
"""
from __future__ import annotations

import hashlib
import json
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zarr

FORMAT = "gmapd-sequence"
FORMAT_VERSION = 1


class StoreError(ValueError):
    """A directory is not a (valid, complete) sequence store, or would be overwritten."""


@dataclass(frozen=True)
class ArraySpec:
    """One per-frame array: ``shape`` excludes the leading frame axis."""

    name: str
    shape: tuple[int, ...]
    dtype: str
    fill: float | int = 0


def frame_checksum(data: dict[str, np.ndarray], events: dict[str, np.ndarray] | None = None) -> bytes:
    """SHA-256 (32 bytes) over the frame's arrays in sorted name order."""
    h = hashlib.sha256()
    items = sorted(data.items())
    if events:
        items += sorted(("events/" + k, v) for k, v in events.items())
    for name, arr in items:
        a = np.ascontiguousarray(arr)
        h.update(name.encode())
        h.update(str(a.dtype).encode())
        h.update(repr(a.shape).encode())
        h.update(a.reshape(-1).view(np.uint8) if a.size else b"")  # the bytes, without a copy
    return h.digest()


def software_versions() -> dict[str, str]:
    """Versions of the packages that determine a store's bytes."""
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for pkg in ("gmapd-bench", "mitsuba", "drjit", "mitransient", "numpy", "zarr", "trimesh", "scipy"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "absent"
    return out


def _compressor(spec: ArraySpec):
    """The codec of an array: the (H, W, K) histogram, mostly zeros and small counts, goes
    through Blosc LZ4 with bit-shuffle (smaller than with zarr's default zstd, and about
    5 x faster to write on a 64 x 64 x 400 frame); images keep the default (zstd); the
    few-number truth arrays (centre, corners, sizes, scalars) are stored raw, which is
    smaller than any compressed frame of a few bytes and skips a codec per frame."""
    if int(np.prod(spec.shape, dtype=np.int64)) <= 16:
        return None
    if len(spec.shape) < 3:
        return "auto"
    from zarr.codecs import BloscCodec

    return BloscCodec(cname="lz4", clevel=5, shuffle="bitshuffle", typesize=np.dtype(spec.dtype).itemsize)


@dataclass
class EncodedFrame:
    """One frame ready to be written: each array's chunk as stored (codecs applied) and
    the frame's checksum, made by :meth:`FrameEncoder.encode` (on a worker, say), written
    by :meth:`SequenceWriter.write_frame`, which then only writes bytes.

    ``layout`` is the encoder's :attr:`FrameEncoder.layout` key, checked by the writer
    (an encoder of another store layout, or codecs, is refused)."""

    index: int
    chunks: dict[str, bytes]
    digest: bytes
    events: dict[str, np.ndarray] | None
    layout: str


def _bytes_codec_fns(codecs: list[dict]):
    """(endian, [bytes -> bytes]) of a zarr v3 codec list (a ``bytes`` codec, then
    ``blosc`` / ``zstd`` ones), encoding exactly as zarr does (the same numcodecs codecs,
    the same configuration); None for any other codec chain (no encoder then)."""
    if not codecs or codecs[0].get("name") != "bytes":
        return None
    endian = (codecs[0].get("configuration") or {}).get("endian")
    fns = []
    for c in codecs[1:]:
        name, cfg = c.get("name"), c.get("configuration") or {}
        if name == "blosc":
            from numcodecs import Blosc

            shuffle = {"noshuffle": 0, "shuffle": 1, "bitshuffle": 2}[cfg["shuffle"]]
            codec = Blosc.from_config({"cname": cfg["cname"], "clevel": cfg["clevel"], "shuffle": shuffle,
                                       "blocksize": cfg.get("blocksize", 0), "typesize": cfg["typesize"]})
        elif name == "zstd":
            from numcodecs import Zstd

            codec = Zstd.from_config({"level": cfg["level"], "checksum": cfg["checksum"]})
        else:
            return None
        fns.append(codec.encode)
    return endian, fns


class FrameEncoder:
    """Encodes a frame's arrays into the chunk bytes of one store (picklable: made by
    :meth:`SequenceWriter.encoder`, sent to the workers).

    ``encode`` validates and casts the arrays as :meth:`SequenceWriter.write_frame` does,
    applies each array's codecs (the numcodecs codecs zarr itself calls, so the chunk
    files are byte for byte those of ``array[i] = value``) and hashes the frame
    (:func:`frame_checksum`): the compression and the hash, most of a write's CPU time,
    then run where the frame was computed, and the writer only writes bytes.
    """

    def __init__(self, specs: list[ArraySpec], codecs: dict[str, list[dict]]):
        self.specs = {s.name: s for s in specs}
        self.codecs = {k: list(v) for k, v in codecs.items()}
        self.layout = hashlib.sha256(json.dumps(
            [[s.name, list(s.shape), s.dtype, self.codecs[s.name]] for s in sorted(specs, key=lambda s: s.name)],
            sort_keys=True).encode()).hexdigest()[:16]
        self._fns = None

    def __getstate__(self):
        return {"specs": list(self.specs.values()), "codecs": self.codecs, "layout": self.layout}

    def __setstate__(self, state):
        self.specs = {s.name: s for s in state["specs"]}
        self.codecs, self.layout, self._fns = state["codecs"], state["layout"], None

    def _chains(self):
        if self._fns is None:
            self._fns = {name: _bytes_codec_fns(c) for name, c in self.codecs.items()}
            bad = sorted(k for k, v in self._fns.items() if v is None)
            if bad:
                raise StoreError(f"arrays {bad}: codecs not supported by the frame encoder")
        return self._fns

    def encode(self, index: int, data: dict[str, np.ndarray], events: dict[str, np.ndarray] | None = None) -> EncodedFrame:
        arrays = _checked_arrays(self.specs, data)
        chunks = {}
        for name, a in arrays.items():
            endian, fns = self._chains()[name]
            order = {"<": "little", ">": "big"}.get(a.dtype.byteorder, sys.byteorder)
            if a.dtype.itemsize > 1 and endian is not None and endian != order:  # as zarr's BytesCodec
                a = a.astype(a.dtype.newbyteorder("<" if endian == "little" else ">"))
            b = a.reshape(-1).view(np.uint8)
            for fn in fns:
                b = fn(b)
            chunks[name] = bytes(b) if not isinstance(b, bytes) else b
        ev = None if events is None else {k: np.ascontiguousarray(v) for k, v in events.items()}
        return EncodedFrame(int(index), chunks, frame_checksum(arrays, ev), ev, self.layout)


def _checked_arrays(specs: dict[str, ArraySpec], data: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The frame's arrays, checked against the specs and cast to their dtypes."""
    if set(data) != set(specs):
        missing, extra = set(specs) - set(data), set(data) - set(specs)
        raise ValueError(f"data: frame arrays differ from the store's: missing {sorted(missing)}, extra {sorted(extra)}")
    arrays = {}
    for name, arr in data.items():
        spec = specs[name]
        a = np.asarray(arr)
        if a.shape != spec.shape:
            raise ValueError(f"data[{name!r}]: shape must be {spec.shape}, got {a.shape}")
        arrays[name] = np.ascontiguousarray(a.astype(spec.dtype, copy=False))
    return arrays


def _write_all(items) -> None:
    """Write ``(array, index, value)`` items concurrently, in one round trip to zarr's I/O
    loop (one ``array[index] = value`` each costs a round trip, most of a small write)."""
    try:
        import asyncio

        from zarr.core.sync import sync
    except ImportError:  # pragma: no cover - zarr internals moved: write one by one
        for arr, index, value in items:
            arr[index] = value
        return

    async def _all():
        await asyncio.gather(*(arr.async_array.setitem(index, value) for arr, index, value in items))

    sync(_all())


def _set_all(items) -> None:
    """``store.set(key, buffer)`` for each ``(store, key, buffer)``, concurrently, in one
    round trip to zarr's I/O loop."""
    from zarr.core.sync import sync

    async def _all():
        import asyncio

        await asyncio.gather(*(st.set(key, value) for st, key, value in items))

    sync(_all())


def _is_store(path: Path) -> bool:
    try:
        return FORMAT in zarr.open_group(str(path), mode="r").attrs.asdict().get("gmapd", {}).get("format", "")
    except Exception:
        return False


class SequenceWriter:
    """Create (or resume) a store and write frames into it, in any order.

    Parameters
    ----------
    path : directory of the store.
    specs : the per-frame arrays.
    n_frames : N.
    record : JSON-serialisable dict saved in the store (scenario, seed, ...).
    resume : continue a partial store with the same ``record["fingerprint"]``.
    force : delete whatever is at ``path`` first.

    Raises
    ------
    StoreError
        ``path`` exists and neither ``resume`` nor ``force`` is given, or the store to
        resume was made from a different scenario/seed.
    """

    def __init__(self, path, specs: list[ArraySpec], n_frames: int, record: dict, *,
                 resume: bool = False, force: bool = False):
        self.path = Path(path)
        self.specs = {s.name: s for s in specs}
        self.n_frames = int(n_frames)
        exists = self.path.exists() and any(self.path.iterdir()) if self.path.is_dir() else self.path.exists()
        if exists and force:
            shutil.rmtree(self.path) if self.path.is_dir() else self.path.unlink()
            exists = False
        if exists:
            if not resume:
                raise StoreError(f"{self.path}: already exists; pass --resume to continue it or --force to overwrite it")
            if not _is_store(self.path):
                raise StoreError(f"{self.path}: exists and is not a sequence store; refusing to touch it")
            self.group = zarr.open_group(str(self.path), mode="r+")
            old = self.group.attrs["gmapd"]
            if old.get("fingerprint") != record.get("fingerprint"):
                raise StoreError(f"{self.path}: was made from a different scenario, seed or frame count; use --force to overwrite it")
            self._open_arrays()
            return
        self.path.mkdir(parents=True, exist_ok=True)
        self.group = zarr.open_group(str(self.path), mode="w")
        for s in specs:
            self.group.create_array(s.name, shape=(self.n_frames, *s.shape), chunks=(1, *s.shape),
                                    dtype=s.dtype, fill_value=s.fill, compressors=_compressor(s))
        self.group.create_array("checksum", shape=(self.n_frames, 32), chunks=(1, 32), dtype="u1", fill_value=0,
                                compressors=None)
        meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "status": "partial",
                "n_frames": self.n_frames, "created_unix": time.time(),
                "software": software_versions(), **record}
        self.group.attrs["gmapd"] = meta
        self._open_arrays()

    def _open_arrays(self) -> None:
        # array handles opened once (each ``group[name]`` re-reads the array's metadata),
        # with write_empty_chunks (a runtime setting, not stored): every frame's chunk is
        # written, without zarr first comparing all of it with the fill value (about half
        # the CPU time of a frame's write)
        def open_(name):
            a = self.group[name]
            return a.with_config({"write_empty_chunks": True}) if hasattr(a, "with_config") else a

        self._arrays = {name: open_(name) for name in self.specs}
        self._checksum = open_("checksum")
        self._encoder = None

    def done_frames(self) -> np.ndarray:
        """(N,) bool: frames whose checksum has been written."""
        return np.asarray(self._checksum[:]).any(axis=1)

    def encoder(self) -> FrameEncoder | None:
        """A :class:`FrameEncoder` for this store's arrays and codecs (None when some
        array's codecs are not ones the encoder reproduces: write arrays then)."""
        if self._encoder is None:
            codecs = {name: [c.to_dict() for c in a.metadata.codecs] for name, a in self._arrays.items()}
            raw_sums = [c.get("name") for c in (c.to_dict() for c in self._checksum.metadata.codecs)] == ["bytes"]
            if not raw_sums or any(_bytes_codec_fns(c) is None for c in codecs.values()):
                self._encoder = False
            else:
                self._encoder = FrameEncoder(list(self.specs.values()), codecs)
        return self._encoder or None

    def write_frame(self, index: int, data, events: dict[str, np.ndarray] | None = None) -> bytes:
        """Write one frame's arrays, then its checksum (which marks it finished).

        ``data``: the arrays (names as the specs), or an :class:`EncodedFrame` of this
        store's :meth:`encoder` (its chunk bytes are written as they are; ``events`` is
        then taken from it)."""
        if isinstance(data, EncodedFrame):
            return self._write_encoded(index, data)
        enc = self.encoder()
        if enc is not None:
            return self._write_encoded(index, enc.encode(index, data, events))
        arrays = _checked_arrays(self.specs, data)
        _write_all([(self._arrays[name], index, a) for name, a in arrays.items()])
        return self._finish_frame(index, arrays, events)

    def _write_encoded(self, index: int, enc: EncodedFrame) -> bytes:
        ours = self.encoder()
        if ours is None or enc.layout != ours.layout:
            raise StoreError(f"{self.path}: encoded frame {enc.index} was made for another store layout or codecs")
        if int(enc.index) != int(index):
            raise ValueError(f"index: the encoded frame is frame {enc.index}, not {index}")
        if set(enc.chunks) != set(self.specs):
            raise ValueError("encoded frame: arrays differ from the store's")
        from zarr.core.buffer import default_buffer_prototype

        buf = default_buffer_prototype().buffer
        store = self.group.store
        items = [(store, self._chunk_key(name, index), buf.from_bytes(b)) for name, b in enc.chunks.items()]
        _set_all(items)
        self._write_events(index, enc.events)
        key = self._chunk_key("checksum", index)
        _set_all([(store, key, buf.from_bytes(enc.digest))])  # last: marks the frame finished
        return enc.digest

    def _chunk_key(self, name: str, index: int) -> str:
        a = self._checksum if name == "checksum" else self._arrays[name]
        coords = (int(index),) + (0,) * (len(a.shape) - 1)
        return f"{a.path}/{a.metadata.encode_chunk_key(coords)}" if a.path else a.metadata.encode_chunk_key(coords)

    def _finish_frame(self, index: int, arrays: dict[str, np.ndarray], events) -> bytes:
        self._write_events(index, events)
        digest = frame_checksum(arrays, events)
        self._checksum[index] = np.frombuffer(digest, dtype="u1")
        return digest

    def _write_events(self, index: int, events) -> None:
        if events is not None:
            eg = self.group.require_group(f"events/{index}")
            for k, v in events.items():
                v = np.ascontiguousarray(v)
                arr = eg.create_array(k, shape=v.shape, chunks=(max(1, v.shape[0]),) + v.shape[1:] if v.ndim else (), dtype=v.dtype, overwrite=True)
                if v.size:
                    arr[...] = v

    def finish(self) -> None:
        """Mark the store complete (only when every frame is written)."""
        if not self.done_frames().all():
            missing = int((~self.done_frames()).sum())
            raise StoreError(f"{self.path}: {missing} frames not written; cannot mark complete")
        meta = dict(self.group.attrs["gmapd"])
        meta["status"] = "complete"
        meta["finished_unix"] = time.time()
        self.group.attrs["gmapd"] = meta


def open_group(path, *, allow_partial: bool = False):
    """Open a store's Zarr group read-only; StoreError if it is not a (complete) store."""
    path = Path(path)
    if not path.exists():
        raise StoreError(f"{path}: does not exist")
    if not _is_store(path):
        raise StoreError(f"{path}: is not a gmapd sequence store")
    g = zarr.open_group(str(path), mode="r")
    meta = g.attrs["gmapd"]
    if meta.get("format_version", 0) > FORMAT_VERSION:
        raise StoreError(f"{path}: store format {meta['format_version']} is newer than this software ({FORMAT_VERSION})")
    if meta.get("status") != "complete" and not allow_partial:
        raise StoreError(f"{path}: store is partial (an interrupted run); finish it with `gmapd simulate ... --resume`")
    return g


def verify(path) -> list[tuple[int, str]]:
    """Recompute every written frame's checksum against the manifest.

    Returns
    -------
    list of (frame index, problem) ; empty when the store is intact.
    """
    g = open_group(path, allow_partial=True)
    names = sorted(k for k in g.array_keys() if k != "checksum")
    sums = np.asarray(g["checksum"][:])
    problems = []
    for i in range(sums.shape[0]):
        if not sums[i].any():
            problems.append((i, "not written"))
            continue
        try:
            data = {k: np.asarray(g[k][i]) for k in names}
            events = None
            if "events" in g and str(i) in g["events"]:
                eg = g["events"][str(i)]
                events = {k: np.asarray(eg[k][...]) for k in eg.array_keys()}
            ok = frame_checksum(data, events) == sums[i].tobytes()
        except Exception as exc:  # unreadable chunk
            problems.append((i, f"unreadable: {type(exc).__name__}: {exc}"))
            continue
        if not ok:
            problems.append((i, "checksum mismatch"))
    return problems


def manifest(path) -> list[str]:
    """Hex SHA-256 of every frame, in order ('' for unwritten frames)."""
    g = open_group(path, allow_partial=True)
    sums = np.asarray(g["checksum"][:])
    return [s.tobytes().hex() if s.any() else "" for s in sums]


def read_meta(path) -> dict:
    return dict(open_group(path, allow_partial=True).attrs["gmapd"])


def fingerprint(record: dict) -> str:
    """Stable hash of what determines a store's content (scenario, seed, frames)."""
    return hashlib.sha256(json.dumps(record, sort_keys=True, default=str).encode()).hexdigest()[:16]
