"""``gmapd dataset --force`` is as safe as ``simulate --force``: it replaces only a dataset
gmapd wrote (a user's folder, a plain file, a sequence store: exit 2, one line naming the
path, untouched), and atomically: the new dataset grows beside the old one and is swapped
in when complete, so ``kill -9`` on the way leaves the old one whole, and ``--resume``
then finishes the replacement, byte for byte the dataset of an uninterrupted run."""
from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest

from tests.faults.helpers import TINY, count_done, gmapd, gmapd_popen, kill_after, one_error_line, stat_snapshot

SEQUENCES, FRAMES = 2, 3


def _spec(tmp_path: Path, seed: int) -> Path:
    """A dataset of the tiny scene: SEQUENCES x FRAMES, pulses drawn per sequence."""
    p = tmp_path / f"spec{seed}.toml"
    p.write_text(f'name = "tiny-ds"\nsequences = {SEQUENCES}\nframes = {FRAMES}\nseed = {seed}\n'
                 f'scenes = [{json.dumps(str(TINY))}]\n'
                 f'[draw]\n"detector.pulses_per_frame" = {{ integers = [10, 30] }}\n')
    return p


def dataset_bytes(path: Path) -> dict[str, bytes]:
    """Every file of a dataset but the times and locks (each store's root ``zarr.json``
    holds its creation and finish times; ``.gmapd.lock`` its writer)."""
    return {p.relative_to(path).as_posix(): p.read_bytes() for p in sorted(path.rglob("*"))
            if p.is_file() and p.name != ".gmapd.lock"
            and not (p.name == "zarr.json" and p.parent.parent == path)}


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    """The dataset of spec seed 1, from one uninterrupted run."""
    tmp = tmp_path_factory.mktemp("ds_ref")
    out = tmp / "ds"
    res = gmapd("dataset", _spec(tmp, 1), "--out", out, "--quiet")
    assert res.returncode == 0, res.stderr
    return out


@pytest.mark.parametrize("what", ["user-folder", "plain-file", "sequence-store"])
def test_dataset_force_refuses_what_is_not_a_gmapd_dataset(intact, copy_of, tmp_path, what):
    if what == "user-folder":
        out = tmp_path / "thesis"
        (out / "ch1").mkdir(parents=True)
        (out / "ch1" / "intro.tex").write_text("precious")
        expect = "gmapd did not write"
    elif what == "plain-file":
        out = tmp_path / "notes.txt"
        out.write_text("precious")
        expect = "is a file"
    else:
        out = copy_of(intact, "store")
        expect = "is a sequence store of gmapd, not a dataset"
    before = stat_snapshot(out) if out.is_dir() else out.read_bytes()
    for flag in ("--force", "--resume"):
        res = gmapd("dataset", _spec(tmp_path, 0), "--out", out, flag, "--quiet")
        one_error_line(res, str(out), expect)
        assert (stat_snapshot(out) if out.is_dir() else out.read_bytes()) == before
    assert not any(p.name.endswith(".gmapd-new") for p in tmp_path.iterdir())  # nothing left beside it


def test_killed_dataset_force_leaves_the_old_dataset_whole_and_resume_finishes_it(ref, tmp_path):
    """kill -9 while --force writes the new dataset: the old one is untouched (the new one
    grows beside it), --resume finishes the replacement: the bytes of an uninterrupted run."""
    out = tmp_path / "ds"
    res = gmapd("dataset", _spec(tmp_path, 0), "--out", out, "--quiet")
    assert res.returncode == 0, res.stderr
    before = stat_snapshot(out)
    pend = tmp_path / ".ds.gmapd-new"
    p = gmapd_popen("dataset", _spec(tmp_path, 1), "--out", out, "--force", "--quiet")
    kill_after(p, pend / "seq_0001", 1, signal.SIGKILL)  # the first sequence done, the second started
    assert p.returncode == -signal.SIGKILL, (p.returncode, p.stderr_text[-2000:])
    assert stat_snapshot(out) == before  # the old dataset, byte for byte (and its times)
    assert count_done(pend / "seq_0001") < FRAMES and not (pend / "dataset.json").exists()
    res = gmapd("dataset", _spec(tmp_path, 1), "--out", out, "--resume", "--quiet")
    assert res.returncode == 0, res.stderr
    assert dataset_bytes(out) == dataset_bytes(ref) and not pend.exists()


def test_dataset_force_replaces_a_dataset(ref, tmp_path):
    """--force on a finished dataset of another spec: the new one in its place, nothing
    beside it; the old sequences are gone, not mixed in."""
    out = tmp_path / "ds"
    assert gmapd("dataset", _spec(tmp_path, 0), "--out", out, "--quiet").returncode == 0
    (out / "seq_0002").mkdir()  # a sequence only the old dataset had (say, it was larger)
    res = gmapd("dataset", _spec(tmp_path, 1), "--out", out, "--force", "--quiet")
    assert res.returncode == 0, res.stderr
    assert dataset_bytes(out) == dataset_bytes(ref)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds", "spec0.toml", "spec1.toml"]


def test_a_second_dataset_writer_is_refused_naming_the_first(tmp_path):
    """While a process holds a dataset's lock, --force and --resume into it are exit 2,
    naming the holder; nothing in it changes."""
    from sim.safe_output import WriterLock, write_marker

    out = tmp_path / "ds"
    (out / "seq_0000").mkdir(parents=True)
    write_marker(out, "dataset")
    with WriterLock(out):
        before = stat_snapshot(out)
        for flag in ("--force", "--resume"):
            res = gmapd("dataset", _spec(tmp_path, 0), "--out", out, flag, "--quiet")
            one_error_line(res, str(out), "another gmapd run is writing it", f"pid {os.getpid()}")
            assert stat_snapshot(out) == before
    assert not (tmp_path / ".ds.gmapd-new").exists()
