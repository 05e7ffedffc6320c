"""Output safety through the command line: --force replaces only gmapd's own output, one
writer per store, --out below a file, a full disk. Nothing gmapd did not write is touched."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import time

import pytest

from sim.safe_output import WriterLock

from tests.faults.helpers import TINY, gmapd, gmapd_popen, one_error_line, snapshot, stat_snapshot


def _tree(path):
    return {p.relative_to(path).as_posix(): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def test_force_refuses_a_users_directory(tmp_path):
    mine = tmp_path / "thesis"
    (mine / "ch1").mkdir(parents=True)
    (mine / "ch1" / "intro.tex").write_text("precious")
    before = _tree(mine)
    res = gmapd("simulate", TINY, "--out", mine, "--force", "--quiet")
    one_error_line(res, str(mine), "gmapd did not write", "refusing to replace it")
    assert _tree(mine) == before and sorted(os.listdir(mine)) == ["ch1"]  # not even a lock file


def test_force_refuses_a_plain_file(tmp_path):
    f = tmp_path / "notes.txt"
    f.write_text("precious")
    res = gmapd("simulate", TINY, "--out", f, "--force", "--quiet")
    one_error_line(res, str(f), "is a file")
    assert f.read_text() == "precious"


def test_out_below_a_regular_file(tmp_path):
    f = tmp_path / "notes.txt"
    f.write_text("precious")
    res = gmapd("simulate", TINY, "--out", f / "store", "--quiet")
    one_error_line(res, str(f), "is a file, not a directory")
    assert f.read_text() == "precious"


def test_force_on_an_export_is_refused_and_export_force_replaces_only_exports(intact, tmp_path):
    exp = tmp_path / "otb"
    assert gmapd("export", intact, "--out", exp).returncode == 0
    assert json.loads((exp / ".gmapd").read_text())["kind"] == "export"
    before = _tree(exp)
    res = gmapd("simulate", TINY, "--out", exp, "--force", "--quiet")
    one_error_line(res, str(exp), "is an export of gmapd, not a sequence store")
    assert _tree(exp) == before
    # export into it again: refused without --force, replaced with it (atomically: no leftovers)
    one_error_line(gmapd("export", intact, "--out", exp), str(exp), "exists and is not empty")
    res = gmapd("export", intact, "--out", exp, "--force", "--format", "got10k")
    assert res.returncode == 0, res.stderr
    seq = exp / "val" / intact.name  # the GOT-10k dataset root replaced the OTB one
    assert (seq / "groundtruth.txt").is_file() and not (exp / intact.name).exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["otb"]
    # ... but never a user's folder, nor a store
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "a.txt").write_text("x")
    one_error_line(gmapd("export", intact, "--out", mine, "--force"), str(mine), "gmapd did not write")
    assert _tree(mine) == {"a.txt": b"x"}
    store_before = snapshot(intact)
    one_error_line(gmapd("export", intact, "--out", intact, "--force"), str(intact), "a sequence store of gmapd, not an export")
    assert snapshot(intact) == store_before


def test_force_replaces_a_store_atomically(intact, copy_of):
    s = copy_of(intact)
    res = gmapd("simulate", TINY, "--out", s, "--force", "--quiet", "--frames", "4")
    assert res.returncode == 0, res.stderr
    assert "wrote 4 frames" in res.stdout
    assert sorted(p.name for p in s.parent.iterdir()) == ["s"]  # no .s.gmapd-new / -old left
    assert gmapd("inspect", s).returncode == 0


def test_second_writer_is_refused_naming_the_holder(intact, copy_of):
    """A store whose lock is held (here by this test process) is refused with the holder's
    pid and host; neither --force nor --resume gets past it; the data stay."""
    s = copy_of(intact)
    before = snapshot(s)
    with WriterLock(s):
        for flag in ("--force", "--resume"):
            res = gmapd("simulate", TINY, "--out", s, flag, "--quiet")
            one_error_line(res, str(s), "another gmapd run is writing it", f"pid {os.getpid()} on host")
    assert snapshot(s) == before
    res = gmapd("simulate", TINY, "--out", s, "--resume", "--quiet")  # the lock is gone with its holder
    assert res.returncode == 0 and "nothing to do" in res.stdout, res.stderr


def test_two_concurrent_force_writers_one_is_refused(intact, copy_of):
    """Two `gmapd simulate --force` into one --out at the same time: exactly one writes,
    the other gets exit 2 naming the first; the store is the winner's, complete and intact."""
    s = copy_of(intact)
    a = gmapd_popen("simulate", TINY, "--out", s, "--force", "--quiet", "--frames", "40")
    t0 = time.monotonic()
    while not (s / ".gmapd.lock").read_text().startswith(f'{{"pid": {a.pid},'):
        assert a.poll() is None and time.monotonic() - t0 < 120, a.communicate()
        time.sleep(0.02)
    os.kill(a.pid, signal.SIGSTOP)  # A holds the lock and cannot finish before B asks for it
    try:
        b = gmapd("simulate", TINY, "--out", s, "--force", "--quiet", "--frames", "40")
    finally:
        os.kill(a.pid, signal.SIGCONT)
    out_a, err_a = a.communicate(timeout=600)
    assert a.returncode == 0, err_a
    one_error_line(b, str(s), "another gmapd run is writing it", f"pid {a.pid}")
    assert "wrote 40 frames" in out_a
    assert gmapd("inspect", s).returncode == 0


def _mount_tmpfs(path, size_k: int):
    path.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_k}k", "tmpfs", str(path)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"a small full file system is not available here: mount -t tmpfs: {r.stderr.strip() or r.returncode}")


@pytest.fixture
def small_fs(tmp_path):
    """``make(size_k)``: a tmpfs of that size (skips where mounting is not allowed)."""
    mounts = []

    def make(size_k: int):
        p = tmp_path / f"fs{len(mounts)}"
        _mount_tmpfs(p, size_k)
        mounts.append(p)
        return p

    yield make
    for p in mounts:
        subprocess.run(["umount", "-l", str(p)], capture_output=True)


def _du_k(path) -> int:
    return sum(-(-p.stat().st_size // 4096) * 4 for p in path.rglob("*") if p.is_file()) + 4 * sum(
        1 for p in path.rglob("*") if p.is_dir())


def test_full_disk_force_keeps_the_old_store(intact, small_fs):
    """--force on a full disk: exit 2 naming the store and the disk, the old store whole
    (byte for byte) and no half-made replacement left behind."""
    fs = small_fs(_du_k(intact) + 200)
    s = fs / "s"
    shutil.copytree(intact, s)
    before = stat_snapshot(s)
    res = gmapd("simulate", TINY, "--out", s, "--force", "--quiet", "--frames", "60")
    one_error_line(res, str(s), "No space left on device", "existing store is untouched")
    assert stat_snapshot(s) == before
    assert sorted(p.name for p in fs.iterdir()) == ["s"]
    assert gmapd("inspect", s).returncode == 0


def _used_bytes(fs) -> int:
    st = os.statvfs(fs)
    return (st.f_blocks - st.f_bfree) * st.f_frsize


def test_full_disk_new_store_resumes_bit_exact(intact, small_fs):
    """A new store on a disk that fills up half-way: exit 2, the frames written are kept
    (partial store); once there is room again, --resume finishes it, bytes equal to the
    uninterrupted run."""
    fs = small_fs(_du_k(intact) + 200)
    shutil.copytree(intact, fs / "probe")  # what the store takes on this file system
    need = _used_bytes(fs)
    shutil.rmtree(fs / "probe")
    st = os.statvfs(fs)
    (fs / "filler").write_bytes(b"\0" * (st.f_bavail * st.f_frsize - need // 2))
    s = fs / "s"
    res = gmapd("simulate", TINY, "--out", s, "--quiet")
    one_error_line(res, str(s), "No space left on device", "--resume")
    (fs / "filler").unlink()
    res = gmapd("simulate", TINY, "--out", s, "--quiet", "--resume")
    assert res.returncode == 0, res.stderr
    assert snapshot(s) == snapshot(intact)
