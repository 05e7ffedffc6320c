"""Progress on the command line: ``track``, ``export``, ``inspect`` and ``view`` draw a bar
per stage on stderr (not a terminal here: each ends as one ``LABEL ━━━ N/N`` line), none
with ``--quiet``; stdout carries the command's output alone (``inspect --json`` parses)."""
from __future__ import annotations

import json
import re

import pytest

from tests.faults.helpers import FRAMES, gmapd

N = rf"\s{FRAMES}/{FRAMES}\s"  # the finished bar of the tiny store

CASES = {  # command line after the store -> the bars it draws, in order
    "track": (["track", "{s}", "--tracker", "range-gated", "--out", "{t}/r.json"], ["read tiny", "track range-gated"]),
    "export": (["export", "{s}", "--out", "{t}/otb"], ["read tiny", "export tiny"]),
    "export-exr": (["export", "{s}", "--format", "exr", "--out", "{t}/exr"], ["export tiny"]),
    "inspect-json": (["inspect", "{s}", "--json"], ["inspect tiny"]),
    "view-gif": (["view", "{s}", "--out", "{t}/v.gif", "--tracker", "oracle"], ["read tiny", "track oracle", "view v.gif"]),
    "view-png": (["view", "{s}", "--out", "{t}/v.png"], ["read tiny"]),
}
FAST = ("track", "inspect-json", "view-gif")


def _args(case, store, tmp):
    return [a.format(s=store, t=tmp) for a in CASES[case][0]]


@pytest.mark.parametrize("case", [c if c in FAST else pytest.param(c, marks=pytest.mark.slow) for c in CASES])
def test_bars_on_stderr_and_none_with_quiet(intact, tmp_path, case):
    res = gmapd(*_args(case, intact, tmp_path / "a"))
    assert res.returncode == 0, res.stderr[-3000:]
    bars = [ln for ln in res.stderr.splitlines() if re.search(N, ln)]
    assert [ln.split(" ━")[0] for ln in bars] == CASES[case][1], res.stderr
    assert res.stderr.strip().splitlines() == bars  # nothing else on stderr: one line per bar
    assert "━" not in res.stdout and not re.search(N, res.stdout)
    if case == "inspect-json":
        assert json.loads(res.stdout)["written"] == FRAMES  # stdout is the JSON alone
    quiet = gmapd(*_args(case, intact, tmp_path / "q"), "--quiet")
    assert quiet.returncode == 0, quiet.stderr[-3000:]
    assert quiet.stderr == ""

    def output(res, d):  # stdout, the output directory named alike, less track's measured fps
        return [ln for ln in res.stdout.replace(str(tmp_path / d), "OUT").splitlines() if not ln.lstrip().startswith("fps ")]

    assert output(quiet, "q") == output(res, "a")
