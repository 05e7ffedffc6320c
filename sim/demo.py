"""``gmapd demo``: the main job on its embedded default — simulate the default suite,
run every tracker, write leaderboard, figures and HTML report, print the leaderboard."""
from __future__ import annotations

import sys
import time
from pathlib import Path


def run_demo(out: Path = Path("gmapd-out"), *, suite: str = "default", progress: bool = True):
    """Run the default suite end to end into ``out``; returns the benchmark result."""
    import benchmarks

    t0 = time.perf_counter()
    res = benchmarks.run(suite=suite, out=out, progress=progress)
    print(f"\ndemo: suite {suite!r} simulated, tracked and scored in {time.perf_counter() - t0:.0f} s; "
          f"report: {Path(out) / 'report.html'}", file=sys.stderr)
    return res
