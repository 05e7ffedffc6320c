"""What gmapd may overwrite, and how: ownership markers, one writer per output, atomic
replacement.

* **Marker.** Every directory gmapd writes as a whole (a sequence store, an export, a
  dataset) holds ``.gmapd``, a small JSON file naming its ``kind``. ``--force`` replaces
  only a directory whose marker names the kind being written (or an empty one); anything
  else -- a plain file, a user's folder, an export where a store is asked for -- is
  refused (:class:`OutputError`, exit 2 at the command line) and left untouched.
  Sequence stores of format 1 (before markers) are recognised by their Zarr record.
* **Lock.** A writer holds ``fcntl.flock`` on ``DIR/.gmapd.lock`` (:class:`WriterLock`)
  while it writes; the kernel drops it when the process ends, however it ends, so a
  ``kill -9`` leaves nothing stuck and ``--resume`` works. A second writer is refused,
  naming the holder (pid, host, start time) that the lock file records.
* **Atomic replacement.** ``--force`` on an existing output writes the new one beside it
  (:func:`pending_path`, ``PARENT/.NAME.gmapd-new``), and only once it is complete swaps
  the two (:func:`swap_dirs`: ``renameat2(RENAME_EXCHANGE)``, one atomic step, where the
  file system has it; else two renames) and deletes the old one. A crash before the swap
  leaves the old data whole (and the new, partial, beside it to resume).
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import shutil
import socket
import time
from pathlib import Path

MARKER = ".gmapd"
LOCK = ".gmapd.lock"
KINDS = ("sequence-store", "export", "dataset")
_NAMES = {"sequence-store": "a sequence store", "export": "an export", "dataset": "a dataset"}


class OutputError(ValueError):
    """An output path gmapd refuses to create, replace or write (named in the message)."""


def write_marker(path, kind: str, **info) -> None:
    """Write ``path/.gmapd`` (atomically: a temporary name, then a rename)."""
    if kind not in KINDS:
        raise ValueError(f"kind: must be one of {KINDS}, got {kind!r}")
    path = Path(path)
    tmp = path / (MARKER + ".tmp")
    tmp.write_text(json.dumps({"kind": kind, "written_by": "gmapd", **info}, sort_keys=True))
    os.replace(tmp, path / MARKER)


def marker_kind(path) -> str | None:
    """The ``kind`` of gmapd output at ``path`` (None: not one gmapd wrote, or not a directory)."""
    path = Path(path)
    if not path.is_dir():
        return None
    try:
        kind = json.loads((path / MARKER).read_text()).get("kind")
        return kind if kind in KINDS else None
    except (OSError, ValueError, AttributeError):
        pass
    try:  # a format-1 sequence store: no marker, its Zarr record says what it is
        rec = json.loads((path / "zarr.json").read_text())["attributes"]["gmapd"]
        return "sequence-store" if "gmapd-sequence" in rec.get("format", "") else None
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def _entries(path: Path) -> list[str]:
    return [p.name for p in path.iterdir() if p.name not in (LOCK, MARKER + ".tmp")]


def is_empty_dir(path) -> bool:
    """A directory holding nothing (but possibly a lock file)."""
    path = Path(path)
    return path.is_dir() and not _entries(path)


def check_parent(path, option: str = "--out") -> None:
    """Refuse a path below a regular file (``--out file.txt/store``), naming it."""
    for p in Path(path).absolute().parents:
        if p.exists():
            if not p.is_dir():
                raise OutputError(f"{option}: {path}: {p} is a file, not a directory")
            return


def check_replaceable(path, kind: str, option: str = "--out") -> None:
    """Refuse to replace ``path`` unless it is missing, an empty directory, or gmapd
    output of ``kind`` (its marker). The message names the path and what it is."""
    path = Path(path)
    check_parent(path, option)
    if not path.exists() and not path.is_symlink():
        return
    if path.is_symlink() or not path.is_dir():
        raise OutputError(f"{option}: {path} is a file, not {_NAMES[kind]} of gmapd; refusing to replace it")
    if is_empty_dir(path):
        return
    found = marker_kind(path)
    if found == kind:
        return
    what = (f"{_NAMES[found]} of gmapd, not {_NAMES[kind]}" if found
            else f"a directory gmapd did not write (no {MARKER} marker)")
    raise OutputError(f"{option}: {path} is {what}; refusing to replace it (choose another --out, or move it away)")


def pending_path(path) -> Path:
    """Where ``--force`` builds the replacement of ``path``: ``PARENT/.NAME.gmapd-new``."""
    path = Path(path)
    return path.parent / f".{path.name}.gmapd-new"


class WriterLock:
    """An exclusive, non-blocking ``flock`` on ``directory/.gmapd.lock``.

    The lock file records the holder (pid, host, start time, command) for the message a
    second writer gets. The kernel releases the lock when the process exits.
    """

    def __init__(self, directory):
        self.directory = Path(directory)
        self.path = self.directory / LOCK
        self._fd: int | None = None

    def acquire(self) -> "WriterLock":
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            raise OutputError(f"{self.directory}: another gmapd run is writing it ({self.holder()}); "
                              f"wait for it to finish or stop it") from None
        import sys

        info = {"pid": os.getpid(), "host": socket.gethostname(), "started_unix": time.time(),
                "argv": sys.argv[1:][:12]}
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(info).encode(), 0)
        self._fd = fd
        return self

    def holder(self) -> str:
        """'pid P on host H since <UTC time>' from the lock file (or what is known)."""
        try:
            info = json.loads(self.path.read_text())
            since = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(float(info["started_unix"])))
            return f"pid {info['pid']} on host {info['host']} since {since}"
        except (OSError, ValueError, KeyError, TypeError):
            return "holder unknown"

    def release(self) -> None:
        if self._fd is not None:
            try:
                fcntl.flock(self._fd, fcntl.LOCK_UN)
            finally:
                os.close(self._fd)
                self._fd = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()

    def __del__(self):  # a writer dropped without close(): do not keep the lock forever
        try:
            self.release()
        except Exception:
            pass


_RENAME_EXCHANGE = 2


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one atomic step (Linux renameat2); False where not available."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    AT_FDCWD = -100
    rc = fn(AT_FDCWD, os.fsencode(str(a)), AT_FDCWD, os.fsencode(str(b)), _RENAME_EXCHANGE)
    return rc == 0


def swap_dirs(new: Path, target: Path) -> None:
    """Put the directory ``new`` at ``target`` and delete what was at ``target``.

    Atomic where the file system supports ``RENAME_EXCHANGE`` (ext4, xfs, btrfs, tmpfs):
    ``target`` is at every instant either the old or the new directory. Elsewhere the old
    one is first renamed aside (``PARENT/.NAME.gmapd-old``), then ``new`` into place.
    """
    new, target = Path(new), Path(target)
    if not target.exists():
        os.replace(new, target)
        return
    if _exchange(new, target):
        old = new  # now holds the old data
    else:
        old = target.parent / f".{target.name}.gmapd-old"
        if old.exists():
            shutil.rmtree(old)
        os.replace(target, old)
        os.replace(new, target)
    shutil.rmtree(old, ignore_errors=True)


def remove_stale(path, kind: str) -> None:
    """Delete a leftover :func:`pending_path` directory (gmapd's own: marker of ``kind``
    or empty; not locked by a live writer). Anything else there is refused."""
    path = Path(path)
    if not path.exists():
        return
    check_replaceable(path, kind, option="pending replacement")
    if path.is_dir():
        with WriterLock(path):
            pass
        shutil.rmtree(path)


@contextlib.contextmanager
def replacing(path, kind: str, *, force: bool = False, option: str = "--out"):
    """Write a whole output directory atomically: yields a fresh directory beside
    ``path`` (locked, with the marker of ``kind``) to write into; on success it is put at
    ``path`` (:func:`swap_dirs`), on failure removed, so ``path`` is at every moment the
    old output or the complete new one.

    Raises
    ------
    OutputError
        ``path`` exists and is not empty without ``force``; with ``force``, it is not gmapd
        output of ``kind`` (:func:`check_replaceable`); another writer holds it.
    """
    path = Path(path)
    check_parent(path, option)
    if path.exists() and not is_empty_dir(path) and not force:
        raise OutputError(f"{option}: {path} exists and is not empty (--force replaces {_NAMES[kind]} of gmapd)")
    check_replaceable(path, kind, option)
    pend = pending_path(path)
    remove_stale(pend, kind)
    path.parent.mkdir(parents=True, exist_ok=True)
    pend.mkdir()
    lock = WriterLock(pend)
    try:
        lock.acquire()
        write_marker(pend, kind)
        yield pend
        swap_dirs(pend, path)
    except BaseException:
        lock.release()
        shutil.rmtree(pend, ignore_errors=True)
        raise
    lock.release()
