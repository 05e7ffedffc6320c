"""Ctrl-C and SIGTERM stop `gmapd simulate` whenever they arrive, start-up included, with
one line and the documented exit status (130, 143), leaving no finishing process behind;
`--resume` then finishes the store with the bytes of an uninterrupted run."""
from __future__ import annotations

import importlib
import signal
import sys
import textwrap
import time

import psutil
import pytest

from benchmarks.app import cli
from tests.faults.helpers import gmapd, gmapd_popen, snapshot

FRAMES = 100  # >= sim.execution.PROCESS_MIN_FRAMES (finishing processes); ~10 s, longer than any delay


def test_an_interrupt_inside_an_import_is_recognised(tmp_path, monkeypatch):
    """The handlers defer a signal that arrives inside an import (libraries such as
    trimesh swallow BaseException around optional imports): _importing sees it."""
    (tmp_path / "gmapd_probe_mod.py").write_text(textwrap.dedent("""
        import sys
        FRAME = sys._getframe()
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    mod = importlib.import_module("gmapd_probe_mod")
    assert cli._importing(mod.FRAME)
    assert not cli._importing(sys._getframe())


@pytest.mark.parametrize("sig,delay_s", [(signal.SIGTERM, 1.0), (signal.SIGTERM, 1.7), (signal.SIGINT, 1.5),
                                         (signal.SIGINT, 6.0)])
def test_a_signal_stops_simulate_at_once_then_resume_gives_the_same_bytes(tmp_path, sig, delay_s):
    out = tmp_path / "s"
    p = gmapd_popen("simulate", "elf4_hover_100m", "--frames", FRAMES, "--out", out, "--quiet", cwd=tmp_path)
    time.sleep(delay_s)
    kids = [k for k in psutil.Process(p.pid).children(recursive=True)]
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    want = {signal.SIGINT: (130, "error: interrupted"), signal.SIGTERM: (143, "error: terminated")}[sig]
    assert (p.returncode, err.strip().splitlines()[-1:]) == (want[0], [want[1]]), err[-2000:]
    assert "Traceback" not in err
    _, alive = psutil.wait_procs(kids, timeout=20)
    assert not alive, "a finishing process outlived the stopped command"
    if delay_s > 5:  # mid-run: frames written, then resumed
        res = gmapd("simulate", "elf4_hover_100m", "--frames", FRAMES, "--out", out, "--resume", "--quiet",
                    cwd=tmp_path)
        assert res.returncode == 0, res.stderr[-2000:]
        ref = tmp_path / "ref"
        assert gmapd("simulate", "elf4_hover_100m", "--frames", FRAMES, "--out", ref, "--quiet",
                     cwd=tmp_path).returncode == 0
        assert snapshot(out) == snapshot(ref)
