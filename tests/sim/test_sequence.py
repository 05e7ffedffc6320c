"""Sequences end to end: truth geometry, determinism, Dask splits, kill-and-resume."""
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import sim
from sim.simulate import simulate
from sim.sequence import open_sequence
from sim.store import StoreError, manifest, read_meta

IFOV = math.radians(1.8) / 64


def hover(**over):
    return sim.load_scenario("scenes/elf4_hover_100m.toml", **over)


@pytest.fixture(scope="module")
def hover_seq(tmp_path_factory):
    return simulate(hover(), tmp_path_factory.mktemp("h") / "s", frames=3, progress=False)


def test_first_frame_of_the_hover_sequence_at_51_m(hover_seq):
    f = hover_seq[0]
    assert f.truth.range_m == pytest.approx(51.0, abs=0.5)
    w_px, h_px = np.asarray(f.truth.size_body_m) / (f.truth.range_m * IFOV)
    assert 11.0 <= w_px <= 12.0 and 7.0 <= h_px <= 8.0
    # the image shows it: the truth mask holds the target, detections pile up there
    on = f.truth.coverage > 0.5
    assert on.sum() > 40
    assert f.intensity[on].mean() > 1.5 * np.median(f.intensity[~f.truth.mask])
    # range image: the return is at the target's range on most covered pixels
    good = np.abs(f.range_m[on] - f.truth.range_map_m[on]) < hover_seq.bin_width_m
    assert good.mean() > 0.9
    assert f.truth.visible and f.histogram.sum() == f.intensity.sum()
    # truth centre inside its rotated box
    import cv2

    assert cv2.pointPolygonTest(f.truth.corners_px.astype(np.float32), tuple(map(float, f.truth.center_px)), False) > 0


def test_frames_from_whole_reads_are_the_frames_of_seq_i_and_read_histograms_lazily(hover_seq):
    """The one Frame builder: Sequence.frames() (whole-array reads, what the harness
    uses) and seq[i] (one chunk per array) give the same Frame; a frame's histogram is
    read from its chunk when accessed and not kept (frames held for every tracker stay
    small)."""
    import dataclasses

    seq = open_sequence(hover_seq.path)
    frames = seq.frames()
    assert len(frames) == len(seq) == 3
    assert all("_histogram" in vars(f) and callable(vars(f)["_histogram"]) for f in frames)
    for i, f in enumerate(frames):
        g = seq[i]
        for fld in dataclasses.fields(f):
            a, b = getattr(f, fld.name), getattr(g, fld.name)
            if fld.name == "truth":
                for tf in dataclasses.fields(a):
                    np.testing.assert_array_equal(getattr(a, tf.name), getattr(b, tf.name), err_msg=tf.name)
            elif fld.name != "extras":
                np.testing.assert_array_equal(a, b, err_msg=fld.name)
                assert np.asarray(a).dtype == np.asarray(b).dtype, fld.name
        assert callable(vars(f)["_histogram"])  # read, not kept
    assert frames[0].histogram.shape == (64, 64, seq.scenario.detector.n_bins)


def test_beyond_700_m_the_target_covers_at_most_one_pixel(tmp_path):
    seq = simulate(sim.load_scenario("scenes/elf4_long_range_oracle_gate.toml"), tmp_path / "lr", frames=1, progress=False)
    f = seq[0]
    assert f.truth.range_m >= 700
    assert 0 < f.truth.coverage.sum() <= 1.0


def test_same_seed_same_bytes_different_seed_differs(hover_seq, tmp_path):
    again = simulate(hover(), tmp_path / "again", frames=3, progress=False)
    assert manifest(again.path) == manifest(hover_seq.path)
    other = simulate(hover(), tmp_path / "other", frames=3, seed=1, progress=False)
    assert all(a != b for a, b in zip(manifest(other.path), manifest(hover_seq.path)))


def test_existing_store_is_not_overwritten(hover_seq):
    with pytest.raises(StoreError, match="already exists"):
        simulate(hover(), hover_seq.path, frames=3, progress=False)


def test_one_and_two_dask_workers_give_identical_stores(hover_seq, tmp_path):
    two = simulate(hover(), tmp_path / "two", frames=3, workers=2, chunk_size=1, progress=False)
    assert manifest(two.path) == manifest(hover_seq.path)
    np.testing.assert_array_equal(two.array("histogram"), hover_seq.array("histogram"))
    a, b = read_meta(two.path), read_meta(hover_seq.path)
    for k in ("scenario", "seed", "fingerprint", "n_frames", "software"):
        assert a[k] == b[k]


def _written(path):
    import zarr

    try:
        return int(np.asarray(zarr.open_group(str(path), mode="r")["checksum"][:]).any(axis=1).sum())
    except Exception:
        return 0


def test_killed_run_resumes_to_the_uninterrupted_result(hover_seq, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-c", "import sys; from benchmarks.app.cli import main; sys.exit(main())",
           "simulate", "elf4_hover_100m", "--frames", "12", "--out", str(out), "--quiet"]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while _written(out) < 2 and time.time() < deadline and p.poll() is None:
        time.sleep(0.05)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    n = _written(out)
    assert 2 <= n < 12, f"kill landed after {n} frames"
    with pytest.raises(StoreError, match="partial"):
        open_sequence(out)
    full = simulate(hover(), tmp_path / "full", frames=12, progress=False)
    resumed = simulate(hover(), out, frames=12, resume=True, progress=False)
    assert manifest(resumed.path) == manifest(full.path)


def test_inspect_reports_totals_and_detects_corruption(hover_seq, tmp_path, cli):
    import json
    import shutil

    import zarr

    copy = tmp_path / "copy"
    shutil.copytree(hover_seq.path, copy)
    r = cli("inspect", copy, "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["written"] == 3 and info["problems"] == []
    assert info["frames"][0]["signal_photons_total"] == pytest.approx(float(hover_seq[0].signal_photons.sum()), rel=1e-6)
    g = zarr.open_group(str(copy), mode="r+")
    g["intensity"][1] = np.asarray(g["intensity"][1]) + 1
    r = cli("inspect", copy)
    assert r.returncode == 2 and "frame 1: array 'intensity': chunk does not match its SHA-256" in r.stdout
    assert r.stderr.splitlines()[-1].startswith(f"error: {copy}: frame 1, array 'intensity': chunk does not match")


def test_exr_export_round_trips(hover_seq, tmp_path):
    import OpenEXR

    from sim.export_exr import export_exr

    files = export_exr(hover_seq.path, tmp_path / "exr", frames=range(2))
    assert [p.name for p in files] == ["frame_0000.exr", "transient_0000.exr", "frame_0001.exr", "transient_0001.exr"]
    f = hover_seq[1]
    with OpenEXR.File(str(tmp_path / "exr" / "frame_0001.exr")) as exr:
        ch = exr.channels()
        np.testing.assert_array_equal(ch["intensity"].pixels, f.intensity)
        np.testing.assert_array_equal(ch["range_m"].pixels, f.range_m)
        assert exr.header()["gate_start_m"] == pytest.approx(f.gate_start_m)
    with OpenEXR.File(str(tmp_path / "exr" / "transient_0001.exr")) as exr:
        ch = exr.channels()
        assert len(ch) == f.histogram.shape[2]
        k = int(np.argmax(f.histogram.sum(axis=(0, 1))))
        np.testing.assert_array_equal(ch[f"t{k:04d}"].pixels, f.histogram[:, :, k])


def test_dataset_spec_draws_validates_and_writes_a_card(tmp_path, cli):
    import json

    spec = tmp_path / "ds.toml"
    spec.write_text('sequences = 2\nframes = 2\nseed = 3\nscenes = ["elf4_hover_100m"]\n[draw]\n'
                    '"atmosphere.visibility_km" = { uniform = [3.0, 20.0] }\n"target.model" = { choice = ["elf4", "balloon"] }\n')
    r = cli("dataset", spec, "--out", tmp_path / "ds", "--quiet")
    assert r.returncode == 0, r.stderr
    card = json.loads((tmp_path / "ds" / "dataset.json").read_text())
    assert [e["name"] for e in card["sequences"]] == ["seq_0000", "seq_0001"]
    from sim.dataset import draw, load_spec

    drawn = draw(load_spec(spec))
    for (name, values, scn), e in zip(drawn, card["sequences"]):
        assert 3.0 <= values["atmosphere.visibility_km"] <= 20.0
        assert open_sequence(tmp_path / "ds" / name).scenario.target.model == values["target.model"] == e["drawn"]["target.model"]
    assert "| seq_0001 |" in (tmp_path / "ds" / "dataset.md").read_text()
    # rerun without --resume refuses; with --resume it keeps the finished sequences
    assert cli("dataset", spec, "--out", tmp_path / "ds", "--quiet").returncode == 2
    assert cli("dataset", spec, "--out", tmp_path / "ds", "--quiet", "--resume").returncode == 0
    bad = tmp_path / "bad.toml"
    bad.write_text('sequences = 2\nframes = 2\nscenes = ["elf4_hover_100m"]\n[draw]\n"atmosphere.visibility_km" = { uniform = [-3.0, -1.0] }\n')
    r = cli("dataset", bad, "--out", tmp_path / "bad")
    assert r.returncode == 2 and "atmosphere.visibility_km: must be > 0" in r.stderr and not (tmp_path / "bad").exists()
