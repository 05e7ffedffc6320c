"""``gmapd demo``: the main job on its embedded default — simulate the default suite,
run every tracker, write the leaderboard, the paper's figures, the measured claims and
the HTML report under ``./gmapd-out/``, and print the leaderboard."""
from __future__ import annotations

import sys
import time
from pathlib import Path

from benchmarks.figures import draw_all


def run_demo(out: Path = Path("gmapd-out"), *, suite: str = "default", progress: bool = True):
    """Run ``suite`` end to end into ``out``; returns :class:`benchmarks.figures.FiguresRun`."""
    t0 = time.perf_counter()
    res = draw_all(out, suite=suite, progress=progress)
    n_hold = sum(1 for c in res.claims["claims"] if c["holds"])
    n_meas = sum(1 for c in res.claims["claims"] if c["holds"] is not None)
    print(f"\ndemo: suite {suite!r} simulated, tracked, scored and drawn in {time.perf_counter() - t0:.0f} s: "
          f"{len(res.figures)} figures, {n_hold} of {n_meas} measured paper claims hold; "
          f"report {Path(out) / 'report.html'}", file=sys.stderr)
    return res
