"""gmapd-bench benchmark: metrics, one-pass harness, leaderboard, figures, HTML report and
outside-tracker import/export.

``benchmarks.run(suite="default", trackers=None, out="gmapd-out", seeds=None)`` is the
Python entry of ``gmapd bench``; see :func:`benchmarks.bench.run`.
``benchmarks.simulate(scn, out)`` simulates a scenario open or closed loop
(:mod:`benchmarks.simulation`).

The names below are loaded on first use (PEP 562): the application layer lives in this
package (``benchmarks.app``), so ``gmapd --help`` imports this file, and importing
``sim`` and ``tracker`` here would add their start-up (measured with ``python -X
importtime -c "import benchmarks.bench"``: 3-9 s on the shared 2-core machine, mostly trimesh,
zarr, scipy.special and cv2) to every command, ``--help`` included.
"""
from importlib import import_module

_EXPORTS = {
    "run": "bench", "BenchResult": "bench",
    "evaluate": "harness", "track_sequence": "harness", "score": "harness",
    "load_sequence": "harness", "read_result": "harness", "resolve_trackers": "harness",
    "TrackerSpec": "harness", "OracleTracker": "harness", "ORACLE": "harness",
    "SequenceData": "harness", "RunLog": "harness",
    "export_dataset": "importer", "import_results": "importer",
    "RULES": "metrics", "summarise": "metrics",
    "simulate": "simulation",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'benchmarks' has no attribute {name!r}")
    return getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
