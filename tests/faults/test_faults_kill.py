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


def _kill_and_resume(out, ref, *, sig, k: int, frames: int, workers: int | None = None):
    extra = ["--frames", frames] + (["--workers", workers] if workers else [])
    p = gmapd_popen("simulate", TINY, "--out", out, "--quiet", *extra)
    done = kill_after(p, out, k, sig)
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
    """The issue's bar: kill -9 at a random frame, --resume, identical bytes; 10 in a row."""
    rng = np.random.default_rng(2026)
    for rep in range(10):
        k = int(rng.integers(1, LONG - 8)) if workers is None else int(rng.choice([8, 16, 24]))
        _kill_and_resume(tmp_path / f"s{rep}", intact_long, sig=signal.SIGKILL, k=k, frames=LONG, workers=workers)
