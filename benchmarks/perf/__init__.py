"""Performance benchmarks; ``gmapd perf`` runs them all and prints the goals of issue 16 as
one table (:mod:`benchmarks.perf.suite`, :mod:`benchmarks.perf.goals`).

Each module has a ``run()`` (or named ``*_rows()``) returning rows (dicts) and a
``__main__``. A module may define ``goals(rows) -> {goal key: {"after", "before"?,
"cpu"?, "detail"?}}`` to fill rows of :data:`benchmarks.perf.goals.GOALS` from its own
rows ("before" only when measured in the same run on the old path; otherwise the table
quotes the issue's number); :func:`benchmarks.perf.suite.fallback_goals` reads the rows
of a module without it.
"""
