"""The one progress writer of a simulation: each finished frame goes to the store, with a
progress bar on stderr (rich) while frames arrive."""
from __future__ import annotations

import sys
from collections.abc import Iterable

from .store import SequenceWriter


def write_frames(writer: SequenceWriter, frames: Iterable[tuple], *, label: str, total: int,
                 n_todo: int, progress: bool = True) -> None:
    """Write each ``(index, arrays, events)`` of ``frames`` with
    :meth:`sim.store.SequenceWriter.write_frame` as it arrives.

    Parameters
    ----------
    frames : iterable of (int, dict of arrays, events or None), lazily produced.
    label : the bar's text (``simulate <scene>``).
    total : frames of the whole store; ``total - n_todo`` were written before.
    n_todo : frames that ``frames`` yields.
    progress : show the bar (no bar when ``n_todo`` is 0).
    """
    if not (progress and n_todo):
        for i, data, events in frames:
            writer.write_frame(i, data, events)
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    cols = (TextColumn(label), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn())
    with Progress(*cols, console=Console(file=sys.stderr), transient=False) as bar:
        task = bar.add_task("frames", total=total, completed=total - n_todo)
        for i, data, events in frames:
            writer.write_frame(i, data, events)
            bar.advance(task)
