"""The performance goals of issue 16 as one table: measure, goal, before, after, met.

:data:`GOALS` lists the issue's rows in its order, each with its goal (an upper or lower
bound on one number) and the issue's own figure for it (``quoted``: the "before" when
this run cannot measure the old path). :func:`goal_rows` fills them from the results of
:func:`benchmarks.perf.suite.run_all` (``{module: rows}``):

* a module of :mod:`benchmarks.perf` that defines ``goals(rows) -> dict[key, dict]``
  gives the rows it measures itself: per :data:`GOALS` key a dict with ``after`` (the
  number now, in the row's unit), optionally ``before`` (measured in the same run, on the
  old path, where it still exists cheaply), ``cpu`` (the CPU-time figure beside a wall
  time, same unit) and ``detail`` (how it was measured, one line). That is how the
  render, pipeline and finish benchmarks plug their rows in.
* :func:`benchmarks.perf.suite.fallback_goals` reads the rows of the modules that do
  not (yet) define ``goals``.

A row no module measured in this run keeps ``after`` None and ``met`` None ("not run").
A "before" that is the issue's number is marked quoted. ``met`` compares ``after`` with
the goal; nothing is asserted (speed targets are measured ratios, never test asserts).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

__all__ = ["Goal", "GOALS", "GoalRow", "goal_rows", "format_value"]


@dataclass(frozen=True)
class Goal:
    """One row of the issue's goals table.

    Attributes
    ----------
    key : str
        Identifier of the row (JSON key; what a module's ``goals()`` returns it under).
    measure : str
        The issue's wording of what is measured.
    unit : str
        Unit of ``bound``, ``quoted`` and the measured numbers (``ms``, ``x``, ``frames/s``, ``s``).
    op : str
        ``"<="`` (at most) or ``">="`` (at least).
    bound : float
        The goal's number.
    quoted : float or str or None
        The issue's "now" figure for it (in ``unit``; text, with its unit, for a range, an
        approximation or "?"), used as "before" when the run gives none.
    """

    key: str
    measure: str
    unit: str
    op: str
    bound: float
    quoted: float | str | None = None

    def met(self, value: float | None) -> bool | None:
        if value is None:
            return None
        return value <= self.bound if self.op == "<=" else value >= self.bound

    @property
    def goal_text(self) -> str:
        return f"{self.op} {format_value(self.bound, self.unit)}"


GOALS: tuple[Goal, ...] = (
    Goal("render_steady_ms", "render per frame, steady state, elf4_hover_100m (wall)", "ms", "<=", 12.0, 38.0),
    Goal("pipeline_over_render", "pipeline vs render alone", "x", "<=", 1.3, 2.2),
    Goal("pipeline_fps_hover", "pipeline frames/s, elf4_hover_100m (200 pulses)", "frames/s", ">=", 30.0, 11.5),
    Goal("pipeline_fps_long_range", "pipeline frames/s, elf4_long_range (1000 pulses)", "frames/s", ">=", 20.0, "?"),
    Goal("simulate_paper_s", "gmapd simulate of the paper suite, wall", "s", "<=", 600.0, 54 * 60.0),
    Goal("tracker_range_gated_ms", "tracker's own time per frame, in memory: range-gated", "ms", "<=", 2.0,
         "~50 ms incl. I/O"),
    Goal("tracker_improved_meanshift_ms", "tracker's own time per frame, in memory: improved-meanshift", "ms",
         "<=", 0.3, 0.36),
    Goal("bench_paper_s", "gmapd bench --suite paper on stored sequences, wall", "s", "<=", 120.0, "?"),
    Goal("dask_2_over_1", "2 Dask workers vs 1 (CPU-bound work)", "x", ">=", 1.8, "1.2-1.6 x"),
    Goal("memory_peak_ratio", "peak memory, 1000 vs 4000 frames (ratio)", "x", "<=", 1.10, 0.99),
)
"""The issue's goals table, in its order."""


@dataclass
class GoalRow:
    """A filled row: the :class:`Goal` plus what this run measured.

    ``before`` is measured in this run (``before_quoted`` False) or the issue's figure
    (True); ``after`` None when nothing measured it in this run; ``cpu`` the CPU-time
    figure beside a wall time; ``source`` the :mod:`benchmarks.perf` module that gave it.
    """

    key: str
    measure: str
    unit: str
    goal: str
    before: float | str | None
    before_quoted: bool
    after: float | None
    cpu: float | None
    met: bool | None
    detail: str
    source: str | None

    def as_dict(self) -> dict:
        return asdict(self)

    @property
    def before_text(self) -> str:
        if self.before is None:
            return ""
        text = self.before if isinstance(self.before, str) else format_value(self.before, self.unit)
        return f"{text} (quoted)" if self.before_quoted else text

    @property
    def after_text(self) -> str:
        if self.after is None:
            return "not run"
        text = format_value(self.after, self.unit)
        if self.cpu is not None:
            text += f" ({format_value(self.cpu, self.unit)} CPU)"
        return text

    @property
    def met_text(self) -> str:
        return "" if self.met is None else ("yes" if self.met else "NO")


def format_value(v: float, unit: str) -> str:
    """A number with its unit, seconds over 2 minutes as minutes."""
    if unit == "s" and abs(v) >= 120:
        return f"{v / 60:.1f} min"
    if unit == "x":
        return f"{v:.2f} x"
    return f"{v:.3g} {unit}"


def goal_rows(measured: dict[str, tuple[str, dict]]) -> list[GoalRow]:
    """The rows of :data:`GOALS`, in order, filled from ``measured``: ``{key: (source
    module, {"after", "before"?, "cpu"?, "detail"?})}`` (unknown keys are ignored)."""
    out = []
    for g in GOALS:
        src, m = measured.get(g.key, (None, {}))
        after = m.get("after")
        after = None if after is None else float(after)
        before = m.get("before")
        quoted = before is None
        out.append(GoalRow(
            key=g.key, measure=g.measure, unit=g.unit, goal=g.goal_text,
            before=g.quoted if quoted else float(before), before_quoted=quoted and g.quoted is not None,
            after=after, cpu=None if m.get("cpu") is None else float(m["cpu"]), met=g.met(after),
            detail=str(m.get("detail", "")), source=src))
    return out
