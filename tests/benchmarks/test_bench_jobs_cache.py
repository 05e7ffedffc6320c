"""``gmapd bench`` in worker processes and from its results cache: the same leaderboard
whatever ``--jobs`` (timing columns apart), a pair run only when no sealed result matches
its store content, tracker (name, parameters, code) and truth box, and a corrupt entry
never trusted."""
import json
import re

import pytest

import benchmarks
from benchmarks import harness

TIMING = ("fps", "io_ms", "created_unix")
"""Leaderboard fields that are times or the time it was made (they differ run to run);
everything else must not."""

REAL = ["oracle", "kalman", "improved-meanshift", "range-gated", "opencv-mil", "opencv-csrt", "opencv-kcf"]


def _untimed(obj):
    """A leaderboard JSON without its timing fields (any key naming fps / io_ms)."""
    if isinstance(obj, dict):
        return {k: _untimed(v) for k, v in obj.items() if not any(t in k for t in TIMING)}
    if isinstance(obj, list):
        return [_untimed(v) for v in obj]
    return obj


def _md_untimed(text: str) -> str:
    """leaderboard.md with the FPS and I/O ms columns of every table dropped."""
    out, drop = [], []
    for line in text.splitlines():
        if not line.startswith("|"):
            out.append(line)
            drop = []
            continue
        cells = line.strip().strip("|").split("|")
        if not drop and not set(line) <= set("|-: "):
            drop = [i for i, c in enumerate(cells) if c.strip() in ("FPS", "I/O ms")] or [-1]
        out.append("|".join(c for i, c in enumerate(cells) if i not in drop))
    return "\n".join(out)


def _bench(stores, trackers, out, **kw):
    return benchmarks.run(sequences=stores, trackers=trackers, out=out, plots=False, report=False,
                          progress=False, **kw)


def test_results_are_the_same_whatever_the_jobs(drawn, tmp_path):
    stores = [drawn("drawn-s0", n_frames=12, absent=(0, 5)), drawn("drawn-s1", n_frames=12, seed=1)]
    runs = {j: _bench(stores, REAL, tmp_path / f"j{j}", jobs=j) for j in (1, 2, 3)}
    assert all(len(r.ran) == 2 * len(REAL) and not r.log.crashed for r in runs.values())
    files = {j: {n: (tmp_path / f"j{j}" / n).read_text() for n in ("leaderboard.json", "leaderboard.md")}
             for j in runs}
    for j in (2, 3):
        assert _untimed(json.loads(files[j]["leaderboard.json"])) == _untimed(json.loads(files[1]["leaderboard.json"]))
        assert _md_untimed(files[j]["leaderboard.md"]) == _md_untimed(files[1]["leaderboard.md"])
        # every tracker's boxes, frame by frame, byte for byte
        for name in REAL:
            for sid in ("drawn-s0", "drawn-s1"):
                a = (tmp_path / "j1" / "results" / name / f"{sid}.txt").read_bytes()
                assert (tmp_path / f"j{j}" / "results" / name / f"{sid}.txt").read_bytes() == a, (j, name, sid)
                ra, rb = (harness.read_result(tmp_path / d / "results" / name / f"{sid}.json") for d in ("j1", f"j{j}"))
                for k in ("center_px", "corners_px", "size_m", "lost", "score"):
                    assert ra["frames"][k] == rb["frames"][k], (j, name, sid, k)
    # the columns dropped above are the timing ones: the files do differ there
    assert "FPS" in files[1]["leaderboard.md"] and "I/O ms" in files[1]["leaderboard.md"]
    # each timed frame has its CPU time beside its wall time
    rec = harness.read_result(tmp_path / "j2" / "results" / "opencv-mil" / "drawn-s1.json")
    assert all(c is not None and c >= 0 for c in rec["frames"]["cpu_s"][1:])


def test_adding_a_tracker_runs_only_that_tracker(drawn, tmp_path):
    stores = [drawn("drawn-s0", n_frames=8), drawn("drawn-s1", n_frames=8, seed=1)]
    first = _bench(stores, ["oracle", "kalman"], tmp_path / "out", jobs=2)
    assert len(first.ran) == 4
    res = tmp_path / "out" / "results"
    mtimes = {p: p.stat().st_mtime_ns for p in res.rglob("*.json")}
    second = _bench(stores, ["oracle", "kalman", "meanshift"], tmp_path / "out", jobs=2)
    assert second.ran == [("meanshift", "drawn-s0"), ("meanshift", "drawn-s1")]
    assert sorted(second.skipped) == sorted(first.ran)
    assert {p: p.stat().st_mtime_ns for p in res.rglob("*.json") if "meanshift" not in p.parts} == mtimes
    # the cached rows score as they did (ranks aside: a third tracker takes its place)
    def rows(board):
        return {e["tracker"]: {k: v for k, v in _untimed(e).items() if k != "rank"} for e in board["overall"]}
    was, now = rows(first.board), rows(second.board)
    assert {k: now[k] for k in was} == was
    third = _bench(stores, ["oracle", "kalman", "meanshift"], tmp_path / "out", jobs=1)
    assert third.ran == []
    forced = _bench(stores[:1], ["oracle"], tmp_path / "out", force=True)
    assert forced.ran == [("oracle", "drawn-s0")]


def test_a_resimulated_store_runs_again(drawn, tmp_path):
    store = drawn("drawn-s0", n_frames=8)
    assert len(_bench([store], ["oracle"], tmp_path / "out").ran) == 1
    assert _bench([store], ["oracle"], tmp_path / "out").ran == []
    import shutil

    shutil.rmtree(store)
    drawn("drawn-s0", n_frames=8, absent=(4,))  # same record (scenario, seed, frames), other bytes
    again = _bench([store], ["oracle"], tmp_path / "out")
    assert again.ran == [("oracle", "drawn-s0")]
    assert harness.read_result(tmp_path / "out" / "results" / "oracle" / "drawn-s0.json")["frames"]["lost"][4] is True


def test_another_truth_box_or_parameters_run_again(drawn, tmp_path):
    store = drawn("drawn-s0", n_frames=8)
    spec = harness.TrackerSpec("shifted", lambda: __import__("tracker").create("kalman"), {"a": 1})
    assert len(_bench([store], [spec], tmp_path / "out").ran) == 1
    assert _bench([store], [spec], tmp_path / "out").ran == []
    assert len(_bench([store], [spec], tmp_path / "out", truth="deployed").ran) == 1
    spec2 = harness.TrackerSpec("shifted", spec.factory, {"a": 2})
    assert len(_bench([store], [spec2], tmp_path / "out", truth="deployed").ran) == 1


def test_a_changed_tracker_source_runs_again(drawn, tmp_path, monkeypatch):
    mod = tmp_path / "pkg_trk"
    mod.mkdir()
    (mod / "__init__.py").write_text("")
    (mod / "helper.py").write_text("SHIFT = 1.0\n")
    (mod / "trk.py").write_text(
        "from tests.benchmarks.conftest import ShiftedOracle\n"
        "from .helper import SHIFT\n\n"
        "class Mine(ShiftedOracle):\n"
        "    def __init__(self):\n"
        "        super().__init__(SHIFT, 0.0)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    from pkg_trk.trk import Mine

    store = drawn("drawn-s0", n_frames=8)
    v0 = harness.code_version(Mine)
    assert len(_bench([store], [("mine", Mine)], tmp_path / "out").ran) == 1
    assert _bench([store], [("mine", Mine)], tmp_path / "out").ran == []
    (mod / "helper.py").write_text("SHIFT = 1.0  # a module it imports changed\n")
    assert harness.code_version(Mine) != v0
    assert len(_bench([store], [("mine", Mine)], tmp_path / "out").ran) == 1


@pytest.mark.parametrize("damage", ["edit-a-box", "truncate", "drop-the-seal"])
def test_a_corrupt_entry_is_run_again_never_trusted(drawn, tmp_path, damage):
    store = drawn("drawn-s0", n_frames=8)
    first = _bench([store], ["oracle"], tmp_path / "out")
    path = tmp_path / "out" / "results" / "oracle" / "drawn-s0.json"
    text = path.read_text()
    if damage == "edit-a-box":  # still valid JSON, a plausible record: only the hash tells
        rec = json.loads(text)
        rec["frames"]["center_px"][3][0] += 5.0
        path.write_text(json.dumps(rec))
    elif damage == "truncate":
        path.write_text(text[: len(text) // 2])
    else:
        rec = json.loads(text)
        del rec["cache"]["record_sha256"]
        path.write_text(json.dumps(rec))
    again = _bench([store], ["oracle"], tmp_path / "out")
    assert again.ran == [("oracle", "drawn-s0")]
    assert _untimed(again.board["overall"]) == _untimed(first.board["overall"])
    assert harness.cached_result(path, harness.read_result(path)["cache"]["key"])[1] == "cached"


def test_a_shared_cache_directory_serves_another_output(drawn, tmp_path):
    stores = [drawn("drawn-s0", n_frames=8), drawn("drawn-s1", n_frames=8, seed=1)]
    cache = tmp_path / "cache"
    first = _bench(stores, ["oracle", "kalman"], tmp_path / "a", cache_dir=cache)
    assert len(first.ran) == 4 and len(list(cache.rglob("*.json"))) == 4
    second = _bench(stores, ["oracle", "kalman"], tmp_path / "b", cache_dir=cache)
    assert second.ran == [] and len(second.skipped) == 4
    assert (tmp_path / "b" / "results" / "kalman" / "drawn-s1.txt").read_bytes() == \
        (tmp_path / "a" / "results" / "kalman" / "drawn-s1.txt").read_bytes()
    assert (tmp_path / "b" / "leaderboard.md").read_text().count("kalman") >= 1


@pytest.mark.parametrize("bad", [0, -1, 1.5, True])
def test_bad_jobs_is_an_error_naming_it(drawn, tmp_path, bad):
    with pytest.raises(ValueError, match=re.escape("jobs: must be a whole number >= 1")):
        _bench([drawn("drawn-s0", n_frames=4)], ["oracle"], tmp_path / "out", jobs=bad)
    assert not (tmp_path / "out").exists()


def test_a_worker_reads_a_sequence_once_for_the_trackers_it_runs(drawn, tmp_path, monkeypatch):
    """Workers are forked: a wrapper around the loader, patched here, logs each read to a
    file as (process, store)."""
    import os

    reads = tmp_path / "reads.txt"
    real = harness.load_sequence

    def logged(path, **kw):
        if kw.get("images", True):
            with open(reads, "a") as f:
                f.write(f"{os.getpid()} {path}\n")
        return real(path, **kw)

    monkeypatch.setattr(harness, "load_sequence", logged)
    stores = [drawn("drawn-s0", n_frames=6), drawn("drawn-s1", n_frames=6, seed=1)]
    names = ["oracle", "kalman", "meanshift", "improved-meanshift", "opencv-kcf"]
    res = _bench(stores, names, tmp_path / "out", jobs=2)
    assert len(res.ran) == 10
    lines = reads.read_text().splitlines()
    assert len(lines) == len(set(lines)) and {ln.split()[0] for ln in lines} - {str(os.getpid())}
    assert len(lines) <= 2 * len(stores)  # at most once per worker and sequence, not once per pair
