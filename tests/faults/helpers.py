"""Helpers of the fault-injection tests: the tiny scene, the CLI as a subprocess, the
single error line, byte snapshots of stores, chunk files to corrupt, kills at a frame."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from tests.conftest import run_cli

TINY = Path(__file__).resolve().parent / "tiny.toml"
TINY_EVENTS = TINY.with_name("tiny_events.toml")  # the tiny scene in events mode
FRAMES = 6  # the tiny scene's run.frames


def gmapd(*args, **kw):
    """``gmapd ARGS`` in a subprocess (tests/conftest.py run_cli), cwd a fresh temp dir by default."""
    return run_cli(*args, **kw)


def gmapd_popen(*args, cwd=None):
    """``gmapd ARGS`` started in the background (stdout/stderr to pipes)."""
    code = "import sys; from benchmarks.app.cli import main; sys.exit(main())"
    return subprocess.Popen([sys.executable, "-c", code, *map(str, args)], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def one_error_line(res, *must_contain: str) -> str:
    """Exit 2, no traceback, exactly one ``error:`` line on stderr holding every string."""
    assert res.returncode == 2, (res.returncode, res.stdout[-2000:], res.stderr[-3000:])
    assert "Traceback" not in res.stderr, res.stderr[-3000:]
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1, res.stderr[-3000:]
    for s in must_contain:
        assert s in lines[0], (s, lines[0])
    return lines[0]


def snapshot(path) -> dict[str, bytes]:
    """Every file of a store (relative path -> bytes) but the root ``zarr.json`` (creation
    and finish times) and the lock file (the writer's pid and start time)."""
    root = Path(path)
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.relative_to(root).as_posix() not in ("zarr.json", ".gmapd.lock")}


def stat_snapshot(path) -> dict[str, tuple]:
    """(size, mtime_ns, bytes) of every file but the lock file: what "wrote nothing" compares."""
    root = Path(path)
    return {p.relative_to(root).as_posix(): (p.stat().st_size, p.stat().st_mtime_ns, p.read_bytes())
            for p in sorted(root.rglob("*")) if p.is_file() and p.name != ".gmapd.lock"}


def chunk(store, array: str, frame: int) -> Path:
    """The chunk file of ``array`` at ``frame`` (zarr v3 default keys ``c/i/0/...``)."""
    d = Path(store) / array / "c" / str(frame)
    while d.is_dir():
        d = d / "0"
    assert d.is_file(), d
    return d


def truncate(p: Path, keep: float = 0.5) -> None:
    b = p.read_bytes()
    p.write_bytes(b[: int(len(b) * keep)])


def count_done(store) -> int:
    """Finished frames of a store being written (checksum chunks present)."""
    d = Path(store) / "checksum" / "c"
    return sum(1 for _ in d.glob("*/0")) if d.is_dir() else 0  # not zarr's *.partial temporaries


def kill_after(proc, store, n_done: int, sig, timeout: float = 240.0, *, group: bool = True) -> int:
    """Send ``sig`` to the simulate process (``group``: and every process it started)
    once ``n_done`` frames are finished; returns the frames finished when it died (the
    run may have ended first: then all). Its outputs are kept as ``proc.stdout_text``
    and ``proc.stderr_text``."""
    t0 = time.monotonic()
    while proc.poll() is None and count_done(store) < n_done:
        if time.monotonic() - t0 > timeout:
            raise AssertionError("simulate did not reach the kill point")
        time.sleep(0.01)
    if proc.poll() is None:
        (os.killpg if group else os.kill)(proc.pid, sig)
    proc.stdout_text, proc.stderr_text = proc.communicate(timeout=120)
    return count_done(store)


SIGNALS = {"KILL": signal.SIGKILL, "TERM": signal.SIGTERM}
