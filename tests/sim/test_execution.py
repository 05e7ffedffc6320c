"""The in-process pipeline (sim.execution.pipelined) and its finishing process
(sim.finish_process): the bytes of sim.frame(i), frame by frame (histogram and events
mode, encoded or not); the child imports no renderer; its errors are raised in the parent
as the same exceptions; it ends with its parent (closed early, or the parent killed)."""
from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import psutil
import pytest

import sim
from benchmarks.perf.pipeline import thread_pipelined
from sim import execution
from sim.blade_states import SignalStates
from sim.finish import RenderedFrame
from sim.finish_process import HEAVY_MODULES, FinishProcess, pack, unpack
from sim.pipeline import FrameSimulator, array_specs
from sim.range_gate import Gate
from sim.simulate import store_record
from sim.store import SequenceWriter

FAULTS = Path(__file__).resolve().parent.parent / "faults"
ROOT = Path(__file__).resolve().parent.parent.parent


def _same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
        assert np.array_equal(a[k], b[k], equal_nan=True), k


@pytest.fixture(scope="module", params=["tiny.toml", "tiny_events.toml"])
def tiny(request):
    scn = sim.load_scenario(FAULTS / request.param)
    fs = FrameSimulator(scn)
    return fs, [fs.frame(i) for i in range(4)]


@pytest.mark.parametrize("finishers", [1, 2])
def test_process_pipeline_gives_the_bytes_of_each_frame(tiny, finishers):
    fs, ref = tiny
    got = list(execution.pipelined(fs, range(4), finishers=finishers))
    assert [g[0] for g in got] == [0, 1, 2, 3]
    for (data, events), (_, d2, e2) in zip(ref, got):
        _same(data, d2)
        assert (events is None) == (e2 is None)
        if events is not None:
            _same(events, e2)
    for (data, events), (_, d3, e3) in zip(ref, thread_pipelined(fs, range(4))):  # the previous, in-thread path
        _same(data, d3)
        if events is not None:
            _same(events, e3)


def test_process_pipeline_encodes_the_bytes_the_writer_would(tiny, tmp_path):
    fs, ref = tiny
    scn = fs.scn
    w = SequenceWriter(tmp_path / "s", array_specs(scn), scn.run.frames, store_record(scn),
                       events=("pulse", "row", "col", "tdc_bin") if scn.detector.mode == "events" else ())
    enc = w.encoder()
    got = list(execution.pipelined(fs, range(4), encoder=enc))
    for k, (i, e, none) in enumerate(got):
        want = enc.encode(k, *ref[k])
        assert i == k and none is None and e.index == k
        assert e.chunks == want.chunks and e.digest == want.digest and e.layout == want.layout
        if want.events is not None:
            _same(want.events, e.events)


def test_the_finishing_process_imports_no_renderer(tiny):
    fs, _ = tiny
    with FinishProcess(fs.scn, fs.seed) as child:
        mods = child.child_modules
    assert "numpy" in mods and "sim" in mods
    assert not set(HEAVY_MODULES) & set(mods), set(HEAVY_MODULES) & set(mods)


def test_an_error_in_the_child_is_the_same_exception_in_the_parent(tiny):
    fs, _ = tiny
    r = fs.render(1)
    bad = dataclasses.replace(r, result=dataclasses.replace(r.result, background_rate_hz=np.zeros((3, 3), np.float32)))
    with pytest.raises(Exception) as here:
        fs.finish(1, bad)
    with FinishProcess(fs.scn, fs.seed) as child:
        child.submit(bad)
        with pytest.raises(type(here.value)) as there:
            child.receive()
        assert str(there.value) == str(here.value)
        assert any("finishing process" in n for n in getattr(there.value, "__notes__", []))
        child.submit(r)  # the child goes on after a failed frame
        i, data, _ = child.receive()
    assert i == 1
    _same(data, fs.finish(1, r)[0])


def test_pack_cuts_to_the_window_and_unpack_restores_every_bit():
    rng = np.random.default_rng(0)
    H, W, K, J = 12, 10, 7, 3
    win = (2, 3, 5, 4)  # x0, y0, w, h
    sig = np.zeros((H, W, K), np.float32)
    sig[3:7, 2:7] = rng.random((4, 5, K), dtype=np.float32)
    st = np.zeros((J, H, W, K), np.float32)
    st[:, 3:7, 2:7] = rng.random((J, 4, 5, K), dtype=np.float32)
    states = SignalStates(st, rng.random((J, H, W), dtype=np.float32), np.arange(11) % J)
    res = SimpleNamespace(signal_photons=sig, background_rate_hz=rng.random((H, W), dtype=np.float32), truth="t",
                          window_px=win, render_time_s=0.1, objects_center_px=None, objects_range_m=None,
                          backscatter=None, states=states)
    fr = RenderedFrame(5, 0.25, Gate(10.0, K, 1.05, False), res)
    p = pack(fr, signal_in_window=True)
    assert p.signal.shape == (4, 5, K) and p.states_signal.shape == (J, 4, 5, K)
    back = unpack(p)
    assert back.index == 5 and back.time_s == 0.25 and back.gate == fr.gate
    assert np.array_equal(back.result.signal_photons, sig) and back.result.signal_photons.dtype == np.float32
    assert np.array_equal(back.result.states.signal_photons, st)
    assert np.array_equal(back.result.states.pulse_state, states.pulse_state)
    assert back.result.background_rate_hz is not None and back.result.window_px == win
    whole = pack(fr, signal_in_window=False)  # receiver blur: the whole cube crosses
    assert whole.signal.shape == (H, W, K) and np.array_equal(unpack(whole).result.signal_photons, sig)
    # with backscatter each state's flux is non-zero everywhere: the states cross whole
    hazy = pack(RenderedFrame(5, 0.25, fr.gate, SimpleNamespace(**{**vars(res), "backscatter": "bs"})),
                signal_in_window=True)
    assert hazy.states_signal.shape == (J, H, W, K)
    assert np.array_equal(unpack(hazy).result.states.signal_photons, st)


def _alive_children(pid: int) -> list:
    try:
        kids = psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []
    return [k for k in kids if "sim.finish_process" in " ".join(k.cmdline())]


def test_the_child_ends_when_the_pipeline_is_closed_early(tiny):
    fs, _ = tiny
    frames = execution.pipelined(fs, range(4))
    next(frames)
    kids = _alive_children(os.getpid())
    assert kids, "no finishing process while the pipeline runs"
    frames.close()
    _, alive = psutil.wait_procs(kids, timeout=20)
    assert not alive


def _running(proc, timeout_s: float) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        try:
            if proc.status() == psutil.STATUS_ZOMBIE:
                return False
        except psutil.NoSuchProcess:
            return False
        time.sleep(0.05)
    return True


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_the_child_does_not_outlive_a_killed_parent(tmp_path, sig):
    """The parent killed (kill -9, or a SIGTERM it does not handle) while its finishing
    process waits for a frame: the child ends too."""
    code = textwrap.dedent(f"""
        import sys, time
        import sim
        from sim.finish_process import FinishProcess
        scn = sim.load_scenario({str(FAULTS / "tiny.toml")!r})
        child = FinishProcess(scn, 3)
        child.child_modules  # started and ready
        print(child._proc.pid, flush=True)
        time.sleep(600)
    """)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=env)
    try:
        pid = int(p.stdout.readline())
        child = psutil.Process(pid)
        assert child.ppid() == p.pid
        p.send_signal(sig)
        p.wait(timeout=30)
        assert not _running(child, timeout_s=20), "the finishing process outlived its parent"
    finally:
        if p.poll() is None:
            p.kill()
