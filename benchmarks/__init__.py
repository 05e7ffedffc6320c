"""gmapd-bench benchmark: metrics, one-pass harness, leaderboard, figures, HTML report and
outside-tracker import/export.

``benchmarks.run(suite="default", trackers=None, out="gmapd-out", seeds=None)`` is the
Python entry of ``gmapd bench``; see :func:`benchmarks.harness.run`.
"""
from .harness import (ORACLE, BenchResult, OracleTracker, RunLog, SequenceData, TrackerSpec,
                      evaluate, load_sequence, read_result, resolve_trackers, run, score,
                      track_sequence)
from .importer import export_dataset, import_results
from .metrics import RULES, summarise

__all__ = [
    "run", "evaluate", "track_sequence", "score", "load_sequence", "read_result",
    "resolve_trackers", "TrackerSpec", "OracleTracker", "ORACLE", "SequenceData", "RunLog",
    "BenchResult", "export_dataset", "import_results", "RULES", "summarise",
]
