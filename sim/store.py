"""Sequence store: a directory holding a Zarr v3 group, chunked one frame per chunk.

Layout::

    DIR/zarr.json            group; attributes hold the record below under "gmapd"
    DIR/<array>/...          (N, ...) arrays, chunk (1, ...): one chunk per frame
    DIR/checksum/...         (N, 32) uint8: SHA-256 of each finished frame's arrays
    DIR/chunk_sha256/...     (N, A, 32) uint8: SHA-256 of each frame's stored chunk bytes,
                             one row per array (record "chunk_manifest" names them)
    DIR/events/<i>/<k>/...   frame i's raw event arrays (events mode only), one chunk
                             each; in the chunk manifest as "events/<k>"
    DIR/.gmapd               marker: gmapd wrote this (sim.safe_output)
    DIR/.gmapd.lock          the writer's flock (one writer at a time)

The record (``store.meta``) carries the format version, the validated scenario, the
seed, the frame count, software versions, and ``status`` = ``"partial"`` until the last
frame is written, then ``"complete"``. A frame counts as written only once its checksum
row is non-zero, and the checksum is written after all of that frame's arrays, so a
killed run leaves no frame that looks finished but is not; ``--resume`` continues with
the frames whose checksum is missing. Readers refuse a partial store unless asked.

Checksums hash the decoded array bytes (name, dtype, shape, data) in a fixed order, so
they do not depend on compression, chunk layout, worker count or timestamps. The chunk
manifest (format 2) hashes the stored bytes: every reader (:class:`StoreReader`, behind
:mod:`sim.sequence`, ``inspect``, ``--resume``) checks a chunk against it before the
chunk is decompressed, so a corrupt, truncated, swapped or missing chunk is an error
naming the store, frame and array, never silent data or a crash in a decoder.
``--resume`` re-verifies the finished frames and writes the bad ones again. An events
array (its length differs frame to frame, so it is an array of its own) has one
manifest entry, ``events/<k>``: the SHA-256 over the SHA-256 of its ``zarr.json`` and
that of its chunk (:func:`_events_digest`), so its shape, dtype and codecs are verified
with its data, and it is decoded from the verified metadata alone.

Format 1 (before the chunk manifest) is refused by every reader (:class:`StoreReader`):
its checksums hash decoded arrays, so a chunk could only be checked after a decoder had
run on it -- the crash the manifest exists to prevent. Such a store is re-simulated
(``gmapd simulate SCENE --out DIR --force``; the same scenario and seed give the same
frames); nothing in it is deleted until then.

Safety of the output (:mod:`sim.safe_output`): ``force`` replaces only a gmapd store,
written beside it and swapped in when complete; one writer per store (a lock the kernel
drops when the process dies, however it dies).

Codecs (:func:`_compressor`): the histogram Blosc LZ4 with bit-shuffle, the images zstd,
the few-number truth arrays raw.

Writing: :class:`FrameEncoder` (from :meth:`SequenceWriter.encoder`, picklable) turns a
frame's arrays into its chunk files' bytes, through the same numcodecs codecs and
configuration as zarr (byte-identical files, tested), and its checksum; the writer then
only stores bytes (with zarr's own file writer, file after file in the writing thread, the
checksum last). The encoding, most of a write's CPU time, can so run where the frame was
made (a Dask worker, the in-process helper). Measured on elf4_hover_100m (64 x 64 x 400):
encode 5 ms + write 4.5-5 ms of CPU per frame (its 19 files: the file system's cost per
file; 8.5 ms through zarr's I/O loop), against 15-22 ms for zarr's own ``array[i] =
value`` (still used for codecs the encoder does not reproduce).
"""
from __future__ import annotations

import hashlib
import json
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zarr

from .progress import track
from .safe_output import (OutputError, WriterLock, check_parent, check_replaceable, is_empty_dir, marker_kind,
                          pending_path, remove_stale, swap_dirs, write_marker)

FORMAT = "gmapd-sequence"
FORMAT_VERSION = 2


class StoreError(OutputError):
    """A directory is not a (valid, complete, intact) sequence store, or would be overwritten."""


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


def _codec_chain(codecs: list[dict]):
    """(endian, [numcodecs codec]) of a zarr v3 codec list (a ``bytes`` codec, then
    ``blosc`` / ``zstd`` ones): the codecs zarr itself runs, with the same configuration,
    so encoding gives exactly zarr's chunk bytes and decoding reads them back; None for
    any other codec chain (no encoder, no verified reader then)."""
    if not codecs or codecs[0].get("name") != "bytes":
        return None
    endian = (codecs[0].get("configuration") or {}).get("endian")
    chain = []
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
        chain.append(codec)
    return endian, chain


def _bytes_codec_fns(codecs: list[dict]):
    """(endian, [bytes -> bytes]) encoding as zarr does (see :func:`_codec_chain`)."""
    chain = _codec_chain(codecs)
    return None if chain is None else (chain[0], [c.encode for c in chain[1]])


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


KIND = "sequence-store"
"""The :mod:`sim.safe_output` marker kind of a store."""

CHUNK_MANIFEST = "chunk_sha256"
"""(N, A, 32) uint8 array: SHA-256 of each frame's stored chunk bytes, one row per array
in the order of the record's ``chunk_manifest`` (format 2). Readers check it before they
decompress anything."""

EVENTS = "events"
"""The group of the per-frame event arrays: ``events/<frame>/<name>``."""


def array_names(group) -> list[str]:
    """Names of a group's arrays (zarr warns about the marker and lock files: not nodes)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"Object at .* is not recognized")
        return sorted(group.array_keys())


def _io_error(path: Path, what: str, exc: OSError) -> StoreError:
    reason = exc.strerror or str(exc)
    return StoreError(f"{path}: cannot {what}: {reason}")


class SequenceWriter:
    """Create (or resume) a store and write frames into it, in any order.

    Parameters
    ----------
    path : directory of the store.
    specs : the per-frame arrays.
    n_frames : N.
    record : JSON-serialisable dict saved in the store (scenario, seed, ...).
    resume : continue a store with the same ``record["fingerprint"]``: frames whose
        chunks fail verification against the manifest are written again (see
        :attr:`reverified`); an interrupted ``force`` replacement is resumed too.
    force : replace the gmapd store at ``path`` (only a store, see
        :mod:`sim.safe_output`): the new one is written beside it and swapped in by
        :meth:`finish`, so the old one stays whole until then.
    events : names of the raw event arrays every frame carries (events mode, e.g.
        ``("pulse", "row", "col", "tdc_bin")``; empty: none). They go into the chunk
        manifest as ``events/<name>``, and :meth:`write_frame` requires exactly these.

    The writer holds the store's lock (:class:`sim.safe_output.WriterLock`) until
    :meth:`finish` or :meth:`close`.

    Raises
    ------
    StoreError
        ``path`` exists and neither ``resume`` nor ``force`` is given, is not a store,
        or the store to resume was made from a different scenario/seed.
    sim.safe_output.OutputError
        Another process is writing the store, or ``path`` is not one gmapd may replace.
    """

    def __init__(self, path, specs: list[ArraySpec], n_frames: int, record: dict, *,
                 resume: bool = False, force: bool = False, events=()):
        self.path = Path(path)
        self.events = tuple(sorted(events))
        self.manifest_names = sorted(s.name for s in specs) + [f"{EVENTS}/{k}" for k in self.events]
        """The arrays of the chunk manifest, in its order (the record's ``chunk_manifest``)."""
        self.dir = self.path  # where frames go (the pending replacement with force)
        self.specs = {s.name: s for s in specs}
        self.n_frames = int(n_frames)
        self._locks: list = []
        self._replace = False
        self._wrote = 0
        self._bad: set[int] = set()
        self.reverified: tuple[int, list[int]] | None = None
        """On resume: (frames verified intact, frames found corrupt and to be rewritten)."""
        try:
            self._open(record, resume, force)
        except OSError as exc:
            self.close()
            raise _io_error(self.path, "create the store", exc) from None
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ opening
    def _lock(self, directory: Path) -> None:
        self._locks.append(WriterLock(directory).acquire())

    def _open(self, record: dict, resume: bool, force: bool) -> None:
        check_parent(self.path)
        p = self.path
        if p.is_symlink() or (p.exists() and not p.is_dir()):
            if force:
                check_replaceable(p, KIND)
            raise StoreError(f"--out: {p} is a file, not a gmapd sequence store; refusing to touch it")
        if p.is_dir():
            kind = marker_kind(p)
            if kind == KIND or is_empty_dir(p):
                self._lock(p)  # one writer: a second one stops here, naming the first
                kind = marker_kind(p)
            if not is_empty_dir(p):
                if kind != KIND:
                    if force:
                        check_replaceable(p, KIND)
                    raise StoreError(f"{p}: exists and is not a gmapd sequence store; refusing to touch it")
                if force:
                    pend = pending_path(p)
                    remove_stale(pend, KIND)
                    self._create(pend, record, mkdir=True)
                    self._replace = True
                    return
                if not resume:
                    raise StoreError(f"{p}: already exists; pass --resume to continue it or --force to overwrite it")
                pend = pending_path(p)
                if marker_kind(pend) == KIND and _is_store(pend) and \
                        zarr.open_group(str(pend), mode="r").attrs["gmapd"].get("fingerprint") == record.get("fingerprint"):
                    self._lock(pend)  # an interrupted --force replacement of this scenario: finish it
                    self._replace = True
                    self._open_existing(pend, record)
                    return
                self._open_existing(p, record)
                return
            self._create(p, record, mkdir=False)
            return
        p.mkdir(parents=True, exist_ok=True)
        self._lock(p)
        if not is_empty_dir(p):  # another writer made it in the meantime
            raise StoreError(f"{p}: already exists; pass --resume to continue it or --force to overwrite it")
        self._create(p, record, mkdir=False)

    def _create(self, directory: Path, record: dict, *, mkdir: bool) -> None:
        if mkdir:
            directory.mkdir(parents=True, exist_ok=False)
            self._lock(directory)
        write_marker(directory, KIND, format=FORMAT, format_version=FORMAT_VERSION)
        self.dir = directory
        self.group = zarr.open_group(str(directory), mode="a")  # not "w": it would delete the lock and marker
        for s in self.specs.values():
            self.group.create_array(s.name, shape=(self.n_frames, *s.shape), chunks=(1, *s.shape),
                                    dtype=s.dtype, fill_value=s.fill, compressors=_compressor(s))
        self.group.create_array("checksum", shape=(self.n_frames, 32), chunks=(1, 32), dtype="u1", fill_value=0,
                                compressors=None)
        names = self.manifest_names
        self.group.create_array(CHUNK_MANIFEST, shape=(self.n_frames, len(names), 32), chunks=(1, len(names), 32),
                                dtype="u1", fill_value=0, compressors=None)
        meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "status": "partial",
                "n_frames": self.n_frames, "created_unix": time.time(), "chunk_manifest": names,
                "software": software_versions(), **record}
        self.group.attrs["gmapd"] = meta
        self._open_arrays()

    def _open_existing(self, directory: Path, record: dict) -> None:
        self.dir = directory
        try:
            self.group = zarr.open_group(str(directory), mode="r+")
            old = self.group.attrs["gmapd"]
        except Exception:
            raise StoreError(f"{self.path}: the store's record is unreadable; use --force to start it again") from None
        if old.get("fingerprint") != record.get("fingerprint"):
            raise StoreError(f"{self.path}: was made from a different scenario, seed or frame count; use --force to overwrite it")
        if CHUNK_MANIFEST not in self.group:
            raise StoreError(f"{self.path}: store format {old.get('format_version', 1)} has no chunk manifest "
                             f"(made by an older gmapd); use --force to simulate it again")
        if old.get("chunk_manifest") != self.manifest_names:
            raise StoreError(f"{self.path}: its chunk manifest covers {old.get('chunk_manifest')}, not "
                             f"{self.manifest_names} (made by an older gmapd); use --force to simulate it again")
        for name, spec in self.specs.items():  # e.g. a histogram stored as uint16 before it became uint8
            a = self.group[name]
            if (np.dtype(a.dtype), tuple(a.shape[1:])) != (np.dtype(spec.dtype), tuple(spec.shape)):
                raise StoreError(f"{self.path}: array {name!r} is stored as {np.dtype(a.dtype)} {tuple(a.shape[1:])}, this "
                                 f"gmapd writes {np.dtype(spec.dtype)} {tuple(spec.shape)} (made by an older gmapd); "
                                 f"use --force to simulate it again")
        for tmp in directory.rglob("*.partial"):  # zarr's temporary chunk files of a killed run
            tmp.unlink(missing_ok=True)
        self._open_arrays()
        reader = StoreReader(directory, self.group)
        written = np.flatnonzero(np.asarray(self._checksum[:]).any(axis=1))
        self._bad = {int(i) for i in written if reader.frame_problems(int(i))}
        self.reverified = (len(written) - len(self._bad), sorted(self._bad))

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
        self._chunk_manifest = open_(CHUNK_MANIFEST)
        self._encoder = None

    # ------------------------------------------------------------------ writing
    def done_frames(self) -> np.ndarray:
        """(N,) bool: frames written (checksum set) and, on resume, verified intact."""
        done = np.asarray(self._checksum[:]).any(axis=1)
        if self._bad:
            done[sorted(self._bad)] = False
        return done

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
        """Write one frame's arrays, then its chunk manifest row and checksum (which
        marks it finished).

        ``data``: the arrays (names as the specs), or an :class:`EncodedFrame` of this
        store's :meth:`encoder` (its chunk bytes are written as they are; ``events`` is
        then taken from it). A failed write (a full disk) raises StoreError naming the
        store and frame."""
        try:
            if isinstance(data, EncodedFrame):
                digest = self._write_encoded(index, data)
            else:
                enc = self.encoder()
                if enc is not None:
                    digest = self._write_encoded(index, enc.encode(index, data, events))
                else:
                    arrays = _checked_arrays(self.specs, data)
                    _write_all([(self._arrays[name], index, a) for name, a in arrays.items()])
                    digest = self._finish_frame(index, arrays, events)
        except OSError as exc:
            raise self._write_failed(index, exc) from None
        self._bad.discard(int(index))
        self._wrote += 1
        return digest

    def _write_failed(self, index: int, exc: OSError) -> StoreError:
        import shutil

        reason = exc.strerror or str(exc)
        if self._replace:  # the old store is untouched: drop the half-made replacement
            self.close()
            shutil.rmtree(self.dir, ignore_errors=True)
            return StoreError(f"{self.path}: cannot write frame {index}: {reason}; the existing store is untouched "
                              f"and the partial replacement was removed")
        return StoreError(f"{self.path}: cannot write frame {index}: {reason}; the frames written so far are kept "
                          f"(the store is partial): free space and run again with --resume")

    def _write_encoded(self, index: int, enc: EncodedFrame) -> bytes:
        ours = self.encoder()
        if ours is None or enc.layout != ours.layout:
            raise StoreError(f"{self.path}: encoded frame {enc.index} was made for another store layout or codecs")
        if int(enc.index) != int(index):
            raise ValueError(f"index: the encoded frame is frame {enc.index}, not {index}")
        if set(enc.chunks) != set(self.specs):
            raise ValueError("encoded frame: arrays differ from the store's")
        put = self._put_chunks
        put([(self._chunk_key(name, index), b) for name, b in enc.chunks.items()])
        ev_rows = self._write_events(index, enc.events)
        row = b"".join(hashlib.sha256(enc.chunks[name]).digest() for name in sorted(self.specs)) + ev_rows
        put([(self._chunk_key(CHUNK_MANIFEST, index), row)])
        put([(self._chunk_key("checksum", index), enc.digest)])  # last: marks the frame finished
        return enc.digest

    def _put_chunks(self, items) -> None:
        """Write ``(key, bytes)`` chunk files of this store, in order, in this thread, with
        zarr's own file writer (``LocalStore``'s: the parent directories made, a temporary
        file renamed into place). Measured: 4.5 ms of CPU for a frame's 19 files against
        8.5 ms through zarr's I/O loop (``store.set``: a thread hop per file), most of it
        the file system's own cost of a file (0.2-0.3 ms each). Another store, or a zarr
        without that writer: ``store.set`` (:func:`_set_all`)."""
        from zarr.core.buffer import default_buffer_prototype

        buf = default_buffer_prototype().buffer
        store = self.group.store
        root = getattr(store, "root", None)
        try:
            from zarr.storage import LocalStore
            from zarr.storage._local import _put
        except ImportError:  # pragma: no cover - zarr internals moved
            root = None
        if root is None or not isinstance(store, LocalStore):  # pragma: no cover - gmapd's stores are local
            _set_all([(store, key, buf.from_bytes(b)) for key, b in items])
            return
        for key, b in items:
            _put(Path(root) / key, buf.from_bytes(b))

    def _chunk_key(self, name: str, index: int) -> str:
        a = {"checksum": self._checksum, CHUNK_MANIFEST: self._chunk_manifest}.get(name) or self._arrays[name]
        coords = (int(index),) + (0,) * (len(a.shape) - 1)
        return f"{a.path}/{a.metadata.encode_chunk_key(coords)}" if a.path else a.metadata.encode_chunk_key(coords)

    def _finish_frame(self, index: int, arrays: dict[str, np.ndarray], events) -> bytes:
        ev_rows = self._write_events(index, events)
        row = b"".join(hashlib.sha256((self.dir / self._chunk_key(name, index)).read_bytes()).digest()
                       for name in sorted(self.specs)) + ev_rows
        self._chunk_manifest[index] = np.frombuffer(row, dtype="u1").reshape(len(self.manifest_names), 32)
        digest = frame_checksum(arrays, events)
        self._checksum[index] = np.frombuffer(digest, dtype="u1")
        return digest

    def _write_events(self, index: int, events) -> bytes:
        """Write frame ``index``'s event arrays (one chunk each, always stored: an
        all-zero one too) and return their manifest entries, in :attr:`manifest_names`
        order (:func:`_events_digest` of each array's files as written to disk)."""
        names = sorted(events) if events is not None else []
        if names != list(self.events):
            raise ValueError(f"events: frame {index} has event arrays {names}, the store expects {list(self.events)}")
        if not names:
            return b""
        eg = self.group.require_group(f"{EVENTS}/{index}")
        rows = []
        for k in names:
            v = np.ascontiguousarray(events[k])
            if v.ndim != 1:
                raise ValueError(f"events[{k!r}]: must be 1-D, got shape {v.shape}")
            arr = eg.create_array(k, shape=v.shape, chunks=(max(1, v.shape[0]),), dtype=v.dtype, overwrite=True,
                                  config={"write_empty_chunks": True})
            if v.size:
                arr[...] = v
            rows.append(_events_entry(self.dir / EVENTS / str(index) / k))
        return b"".join(rows)

    def finish(self) -> None:
        """Mark the store complete (only when every frame is written), put a ``force``
        replacement in place, and release the lock. A resumed store that was already
        complete and needed no frame is left as it is (nothing written)."""
        if not self.done_frames().all():
            missing = int((~self.done_frames()).sum())
            raise StoreError(f"{self.path}: {missing} frames not written; cannot mark complete")
        meta = dict(self.group.attrs["gmapd"])
        try:
            if self._wrote or meta.get("status") != "complete":
                meta["status"] = "complete"
                meta["finished_unix"] = time.time()
                self.group.attrs["gmapd"] = meta
            if self._replace:
                swap_dirs(self.dir, self.path)
                self.dir = self.path
                self._replace = False
        except OSError as exc:
            raise _io_error(self.path, "finish the store", exc) from None
        finally:
            self.close()

    def close(self) -> None:
        """Release the store's lock (the frames written stay; a partial store can be resumed)."""
        while self._locks:
            self._locks.pop().release()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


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


def _read_file(path: str) -> bytes:
    with open(path, "rb") as f:
        return f.read()


def _events_chunk_path(directory: Path, meta: dict) -> Path:
    """The one chunk file of a 1-D events array (zarr v3 ``default`` chunk keys)."""
    enc = meta.get("chunk_key_encoding") or {}
    if enc.get("name") != "default":
        raise ValueError(f"chunk_key_encoding {enc.get('name')!r} not supported")
    sep = (enc.get("configuration") or {}).get("separator", "/")
    return directory / f"c{sep}0"


def _read_events_array(directory: Path) -> tuple[bytes, bytes | None]:
    """(the ``zarr.json`` bytes, the chunk's bytes or None when no chunk file) of the
    events array in ``directory``; OSError / ValueError when its metadata is unreadable."""
    meta_b = _read_file(str(directory / "zarr.json"))
    meta = json.loads(meta_b)
    try:
        chunk = _read_file(str(_events_chunk_path(directory, meta)))
    except FileNotFoundError:
        chunk = None
    return meta_b, chunk


def _events_digest(meta_b: bytes, chunk: bytes | None) -> bytes:
    """Manifest entry of an events array: SHA-256 over the SHA-256 of its ``zarr.json``
    and that of its chunk (b"" when it has none)."""
    return hashlib.sha256(hashlib.sha256(meta_b).digest() + hashlib.sha256(chunk or b"").digest()).digest()


def _events_entry(directory: Path) -> bytes:
    """The manifest entry of the events array in ``directory``, from its files on disk."""
    return _events_digest(*_read_events_array(directory))


def _decode_chunk(b: bytes, chain, shape: tuple[int, ...], dtype: np.dtype, out: np.ndarray) -> str | None:
    """Decode a (verified) chunk ``b`` through ``chain`` (:func:`_codec_chain`) into
    ``out`` (shape ``shape``, dtype ``dtype``); the problem, or None when it decoded."""
    endian, codecs = chain
    if endian is not None and dtype.itemsize > 1:
        dt = dtype.newbyteorder("<" if endian == "little" else ">")
    else:
        dt = dtype
    for c in reversed(codecs[1:]):
        b = c.decode(b)
    if dt == dtype and codecs and out.flags.c_contiguous:
        codecs[0].decode(b, out=out)
        return None
    if codecs:
        b = codecs[0].decode(b)
    n = out.nbytes
    if len(b) != n:
        return f"decoded {len(b)} bytes, expected {n}"
    out[...] = np.frombuffer(b, dt).reshape(shape)
    return None


_UNCOVERED_EVENTS = ("events not in the chunk manifest (written by an older gmapd), so they cannot be verified "
                     "before they are decoded; simulate the store again with --force")


class StoreReader:
    """Verified reads of a store's per-frame arrays.

    Every chunk's bytes are checked against their SHA-256 in the chunk manifest
    (:data:`CHUNK_MANIFEST`) *before* they are decompressed, so a corrupt, truncated,
    swapped or missing chunk raises :class:`StoreError` naming the store, the frame and
    the array, and no decoder ever sees bytes the writer did not write (a corrupt Blosc
    frame can crash the process inside c-blosc). Verified bytes are decoded with the
    numcodecs codecs zarr uses (:func:`_codec_chain`), straight into the output array.

    The raw events of a frame (events mode, :meth:`events`) are verified the same way:
    each array's manifest entry covers its metadata and its chunk (see the module
    docstring), checked before anything is parsed or decoded.

    Raises
    ------
    StoreError
        The store is of format 1 (no chunk manifest): its chunks cannot be checked
        before they are decoded, so it is refused (re-simulate it with ``--force``).
    """

    def __init__(self, path, group=None):
        self.path = Path(path)
        g = group if group is not None else open_group(self.path, allow_partial=True)
        self._g = g
        meta = g.attrs["gmapd"]
        self.n_frames = int(meta["n_frames"])
        self.names = [k for k in array_names(g) if k not in ("checksum", CHUNK_MANIFEST)]
        if CHUNK_MANIFEST not in g or not meta.get("chunk_manifest"):
            raise StoreError(f"{self.path}: store format {meta.get('format_version', 1)} has no chunk manifest "
                             f"(made by an older gmapd), so its chunks cannot be verified before they are decoded; "
                             f"simulate it again with `gmapd simulate SCENE --out {self.path} --force`")
        self._manifest_names = list(meta["chunk_manifest"])
        self.event_names = [k.split("/", 1)[1] for k in self._manifest_names if k.startswith(EVENTS + "/")]
        """Names of the raw event arrays each frame holds (events mode; empty otherwise)."""
        self._unverifiable_events = not self.event_names and (self.path / EVENTS).is_dir()
        self._meta = {}
        for k in self.names:
            a = g[k]
            chain = _codec_chain([c.to_dict() for c in a.metadata.codecs])
            self._meta[k] = (a, tuple(a.shape[1:]), np.dtype(a.dtype), chain)
        self._rows = self._sums = None
        self._templates: dict[str, str] = {}

    def _key(self, a, i: int) -> str:
        """The chunk file of frame ``i`` of array ``a`` (a template made once per array:
        building the key through zarr costs more than hashing a small chunk)."""
        t = self._templates.get(a.path)
        if t is None:
            probe = a.metadata.encode_chunk_key((987654321,) + (0,) * (len(a.shape) - 1))
            root = str(self.path / a.path) if a.path else str(self.path)
            t = self._templates[a.path] = root + "/" + probe.replace("987654321", "{}")
        return t.format(int(i))

    def _manifest_rows(self) -> np.ndarray:
        """(N, A, 32) chunk digests, read once (raw chunks: no decoder involved)."""
        if self._rows is None:
            a = self._g[CHUNK_MANIFEST]
            rows = np.zeros((self.n_frames, len(self._manifest_names), 32), np.uint8)
            sums = self._checksums()
            for i in range(self.n_frames):
                try:
                    b = _read_file(self._key(a, i))
                except FileNotFoundError:
                    continue
                if len(b) == rows[i].nbytes and sums[i].any():
                    rows[i] = np.frombuffer(b, np.uint8).reshape(rows[i].shape)
            self._rows = rows
            self._has_row = rows.any(axis=(1, 2)).tolist()
            self._column = {k: j for j, k in enumerate(self._manifest_names)}
        return self._rows

    def _checksums(self) -> np.ndarray:
        """(N, 32) frame checksums, read once (zeros: frame not written)."""
        if self._sums is not None:
            return self._sums
        a = self._g["checksum"]
        out = np.zeros((self.n_frames, 32), np.uint8)
        for i in range(self.n_frames):
            try:
                b = _read_file(self._key(a, i))
            except FileNotFoundError:
                continue
            if len(b) == 32:
                out[i] = np.frombuffer(b, np.uint8)
        self._sums = out
        return out

    def content_sha256(self) -> str:
        """SHA-256 (hex) over every frame's checksum, in frame order: a fingerprint of the
        store's content (each frame's decoded arrays), whatever the codecs or the way it was
        written; a re-simulated store whose bytes differ gets another (result caches)."""
        return hashlib.sha256(self._checksums().tobytes()).hexdigest()

    def _fail(self, i: int, name: str, problem: str) -> StoreError:
        return StoreError(f"{self.path}: frame {i}, array {name!r}: {problem}; "
                          f"re-render it with `gmapd simulate ... --out {self.path} --resume`")

    def chunk_problem(self, name: str, i: int):
        """(problem or None, the chunk's verified bytes or None), hashing only. For an
        events array (``events/<k>``) the verified bytes are (``zarr.json``, chunk or None)."""
        rows = self._manifest_rows()
        if not self._has_row[i]:
            return "no manifest entry (frame not written, or its manifest chunk is missing or damaged)", None
        if name.startswith(EVENTS + "/"):
            return self._events_problem(name, i, rows[i, self._column[name]].tobytes())
        a = self._meta[name][0]
        try:
            b = _read_file(self._key(a, i))
        except FileNotFoundError:
            return "chunk file missing", None
        except OSError as exc:
            return f"chunk unreadable: {exc.strerror or exc}", None
        if hashlib.sha256(b).digest() != rows[i, self._column[name]].tobytes():
            return "chunk does not match its SHA-256 in the manifest (corrupt, truncated or replaced)", None
        return None, b

    def _events_problem(self, name: str, i: int, want: bytes):
        d = self.path / EVENTS / str(i) / name.split("/", 1)[1]
        try:
            meta_b, chunk = _read_events_array(d)
        except FileNotFoundError:
            return "events array missing (no zarr.json)", None
        except (OSError, ValueError) as exc:
            return f"events array unreadable: {getattr(exc, 'strerror', None) or exc}", None
        if _events_digest(meta_b, chunk) != want:
            if chunk is None:
                return "chunk file missing", None
            return "events array does not match its SHA-256 in the manifest (corrupt, truncated or replaced)", None
        return None, (meta_b, chunk)

    def _decode(self, name: str, i: int, b: bytes, out: np.ndarray) -> None:
        _, shape, dtype, chain = self._meta[name]
        problem = _decode_chunk(b, chain, shape, dtype, out)
        if problem:
            raise self._fail(i, name, problem)

    def events(self, i: int) -> dict[str, np.ndarray] | None:
        """The raw event arrays of frame ``i`` (name -> (E,) array), verified (metadata
        and chunk hashed against the manifest before either is parsed or decoded); None
        when the store has no events (not events mode)."""
        if not self.event_names:
            if self._unverifiable_events and (self.path / EVENTS / str(i)).exists():
                raise StoreError(f"{self.path}: frame {i}, array {EVENTS!r}: {_UNCOVERED_EVENTS}")
            return None
        out = {}
        for k in self.event_names:
            name = f"{EVENTS}/{k}"
            problem, verified = self.chunk_problem(name, i)
            if problem:
                raise self._fail(i, name, problem)
            meta_b, chunk = verified
            meta = json.loads(meta_b)
            shape, dtype = tuple(meta["shape"]), np.dtype(meta["data_type"])
            a = np.empty(shape, dtype)
            if a.size:
                chain = _codec_chain(meta.get("codecs") or [])
                if chain is None or chunk is None or tuple(meta["chunk_grid"]["configuration"]["chunk_shape"]) != shape:
                    raise self._fail(i, name, "events array layout not supported (one chunk, bytes/zstd/blosc codecs)")
                problem = _decode_chunk(chunk, chain, shape, dtype, a)
                if problem:
                    raise self._fail(i, name, problem)
            out[k] = a
        return out

    def read(self, name: str, i: int, out: np.ndarray | None = None) -> np.ndarray:
        """Array ``name`` of frame ``i`` (shape excluding the frame axis), verified."""
        if name not in self._meta:
            raise KeyError(f"{name!r}: not in store (has {self.names})")
        _, shape, dtype, chain = self._meta[name]
        if out is None:
            out = np.empty(shape, dtype)
        if chain is None or name not in self._manifest_names:
            raise self._fail(i, name, "not covered by the chunk manifest, or codecs this reader cannot verify")
        problem, b = self.chunk_problem(name, i)
        if problem:
            raise self._fail(i, name, problem)
        self._decode(name, i, b, out)
        return out

    def read_all(self, name: str) -> np.ndarray:
        """(N, ...) array ``name``, every frame's chunk verified before it is decoded."""
        return self.read_arrays([name])[name]

    def read_arrays(self, names, *, progress: bool = False, label: str = "read") -> dict[str, np.ndarray]:
        """The (N, ...) arrays ``names`` (name -> array), read frame by frame, every chunk
        verified before it is decoded; with ``progress``, a bar over the frames on stderr
        (:func:`sim.progress.track`, text ``label``)."""
        for name in names:
            if name not in self._meta:
                raise KeyError(f"{name!r}: not in store (has {self.names})")
        out = {name: np.empty((self.n_frames, *self._meta[name][1]), self._meta[name][2]) for name in names}
        with track(range(self.n_frames), label=label, enabled=progress) as frames:
            for i in frames:
                for name, a in out.items():
                    self.read(name, i, out=a[i:i + 1].reshape(a.shape[1:]))  # a view, also for scalars
        return out

    def frame_problems(self, i: int) -> list[str]:
        """What is wrong with frame ``i`` (empty: intact): chunk hashes only (events
        arrays included), nothing is decompressed."""
        if not self._checksums()[i].any():
            return ["not written"]
        out = [f"array {k!r}: {p}" for k in self._manifest_names if (p := self.chunk_problem(k, i)[0])]
        if self._unverifiable_events and (self.path / EVENTS / str(i)).exists():
            out.append(f"array {EVENTS!r}: {_UNCOVERED_EVENTS}")
        return out


def verify(path) -> list[tuple[int, str]]:
    """Check every frame against the chunk manifest (each chunk's SHA-256, nothing
    decompressed; a format-1 store raises :class:`StoreError`, see :class:`StoreReader`).

    Returns
    -------
    list of (frame index, problem) ; empty when the store is intact.
    """
    reader = StoreReader(path)
    out = []
    for i in range(reader.n_frames):
        probs = reader.frame_problems(i)
        if probs:
            out.append((i, "not written" if probs == ["not written"] else "; ".join(probs)))
    return out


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
