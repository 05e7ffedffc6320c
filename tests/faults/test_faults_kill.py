"""Killed runs: SIGKILL / SIGTERM at a random finished frame, then --resume, gives the
bytes of an uninterrupted run (in-process and on two Dask workers); a killed --force
replacement leaves the old store whole; a Dask worker killed mid-run does not lose or
corrupt frames."""
from __future__ import annotations

import signal
import time

import numpy as np
import psutil
import pytest

from tests.faults.helpers import (FRAMES, SIGNALS, TINY, count_done, gmapd, gmapd_popen, kill_after, snapshot)

LONG = 32  # frames of the runs killed on Dask workers (4 chunks of 8)


@pytest.fixture(scope="module")
def intact_long(tmp_path_factory):
    """An uninterrupted in-process run of LONG frames (frames do not depend on the split)."""
    out = tmp_path_factory.mktemp("long") / "tiny"
    res = gmapd("simulate", TINY, "--out", out, "--quiet", "--frames", LONG)
    assert res.returncode == 0, res.stderr
    return out


def _check_terminated(p) -> None:
    """A SIGTERM is handled like Ctrl-C: exit 143 (128 + SIGTERM), no traceback, and one
    ``error:`` line, ``error: terminated``, the last on stderr."""
    assert p.returncode == 128 + signal.SIGTERM, f"exit {p.returncode}: the run ended before the kill?"
    err = p.stderr_text
    assert "Traceback" not in err, err[-3000:]
    assert [ln for ln in err.splitlines() if ln.startswith("error:")] == ["error: terminated"], err[-3000:]
    assert err.rstrip().splitlines()[-1] == "error: terminated", err[-3000:]


def _kill_and_resume(out, ref, *, sig, k: int, frames: int, workers: int | None = None, kill=kill_after):
    """Kill the run at ``k`` finished frames (SIGKILL: at once; SIGTERM:
    :func:`_check_terminated`), then --resume: the bytes of the uninterrupted ``ref``."""
    extra = ["--frames", frames] + (["--workers", workers] if workers else [])
    p = gmapd_popen("simulate", TINY, "--out", out, "--quiet", *extra)
    done = kill(p, out, k, sig)
    if sig == signal.SIGTERM:
        _check_terminated(p)
    else:
        assert p.returncode == -sig, f"the run ended ({p.returncode}) before the kill at {k} frames"
    assert done < frames
    res = gmapd("simulate", TINY, "--out", out, "--quiet", "--resume", *extra)
    assert res.returncode == 0, res.stderr[-3000:]
    assert f"wrote {frames - done} frames" in res.stdout, (done, res.stdout)
    assert snapshot(out) == snapshot(ref)


@pytest.mark.parametrize("sig,seed", [("KILL", 0), ("TERM", 1)])
def test_killed_run_resumes_bit_exact(intact, tmp_path, sig, seed):
    k = int(np.random.default_rng(seed).integers(1, FRAMES - 1))  # a fixed-seed "random" frame
    _kill_and_resume(tmp_path / "s", intact, sig=SIGNALS[sig], k=k, frames=FRAMES)


@pytest.mark.slow
def test_sigterm_on_two_workers_ends_cleanly_and_resumes_bit_exact(intact_long, tmp_path):
    """``kill PID`` (SIGTERM to the simulate process alone) while two Dask workers compute:
    one line ``error: terminated``, exit 143, no worker left running, and --resume gives
    the bytes of an uninterrupted run."""
    workers = []

    def kill_main_only(p, out, k, sig):
        t0 = time.monotonic()
        while p.poll() is None and count_done(out) < k and time.monotonic() - t0 < 300:
            time.sleep(0.02)
        workers.extend(_worker_processes(p.pid))
        return kill_after(p, out, k, sig, group=False)

    _kill_and_resume(tmp_path / "s", intact_long, sig=signal.SIGTERM, k=8, frames=LONG, workers=2, kill=kill_main_only)
    assert workers, "no Dask worker seen before the kill"
    _, alive = psutil.wait_procs(workers, timeout=30)
    assert not alive, alive


def test_killed_force_replacement_leaves_the_old_store_whole(intact, copy_of):
    """kill -9 during --force: the old store is untouched (the new one grows beside it);
    --resume then finishes the replacement, bytes equal to an uninterrupted run."""
    s = copy_of(intact)
    before = snapshot(s)
    pend = s.parent / ".s.gmapd-new"
    p = gmapd_popen("simulate", TINY, "--out", s, "--force", "--quiet")
    kill_after(p, pend, 2, signal.SIGKILL)
    assert p.returncode == -signal.SIGKILL
    assert snapshot(s) == before and pend.is_dir()
    res = gmapd("simulate", TINY, "--out", s, "--resume", "--quiet")
    assert res.returncode == 0, res.stderr
    assert snapshot(s) == snapshot(intact) and not pend.exists()


def _worker_processes(pid: int) -> list[psutil.Process]:
    """The Dask worker processes under the simulate process (multiprocessing spawn children)."""
    out = []
    for c in psutil.Process(pid).children(recursive=True):
        try:
            if "spawn_main" in " ".join(c.cmdline()):
                out.append(c)
        except psutil.Error:
            continue
    return out


def test_dask_worker_killed_mid_run(intact_long, tmp_path):
    """kill -9 one of two Dask workers while it computes: the run completes (its work is
    rescheduled) or fails cleanly (exit 2 and one error line); --resume then finishes it
    and the store equals the uninterrupted run byte for byte."""
    out = tmp_path / "s"
    p = gmapd_popen("simulate", TINY, "--out", out, "--quiet", "--frames", LONG, "--workers", 2)
    t0 = time.monotonic()
    while p.poll() is None and count_done(out) < 8 and time.monotonic() - t0 < 300:  # a chunk is back:
        time.sleep(0.05)  # the workers are up and computing the next ones
    workers = _worker_processes(p.pid)
    assert p.poll() is None and workers, "the run ended before a worker could be killed"
    for w in workers:
        w.cpu_percent(None)
    time.sleep(0.3)
    victim = max(workers, key=lambda w: w.cpu_percent(None))  # the one computing, most likely
    victim.kill()
    _, err = p.communicate(timeout=600)
    if p.returncode != 0:  # a clean failure is allowed, a traceback is not
        assert "Traceback" not in err and sum(ln.startswith("error:") for ln in err.splitlines()) == 1, err[-3000:]
    res = gmapd("simulate", TINY, "--out", out, "--quiet", "--resume", "--frames", LONG)
    assert res.returncode == 0, res.stderr[-3000:]
    assert snapshot(out) == snapshot(intact_long)


@pytest.mark.slow
@pytest.mark.parametrize("workers", [None, 2], ids=["one-worker", "two-workers"])
def test_kill9_at_random_frames_ten_times_in_a_row(intact_long, tmp_path, workers):
    """The issue's bar: kill -9 at a random frame, --resume, identical bytes; 10 in a row.
    On two workers the frames come back 8 at a time (a Dask task's chunk) and are written
    one by one by the driver: a kill point inside a chunk lands while its frames are being
    written, one at a multiple of 8 between chunks, so both are drawn."""
    rng = np.random.default_rng(2026)
    for rep in range(10):
        k = int(rng.integers(1, LONG - 8))
        _kill_and_resume(tmp_path / f"s{rep}", intact_long, sig=signal.SIGKILL, k=k, frames=LONG, workers=workers)
