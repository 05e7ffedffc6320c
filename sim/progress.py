"""The project's one progress bar, on stderr (rich), over a loop of frames: :func:`track`;
and :func:`write_frames`, the one progress writer of a simulation (its frames going to
the store under a bar).

The bar goes to stderr only (stdout stays the command's output, e.g. ``inspect --json``).
On a terminal it is redrawn as the loop runs; elsewhere (a pipe, a log file) rich prints
it once, when the loop ends, as one line ``LABEL ━━━ N/N 0:00:01 0:00:00``. Commands
turn it off with ``--quiet``.
"""
from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, TypeVar

if TYPE_CHECKING:  # the store reads under a bar too (sim.store imports this module)
    from .store import SequenceWriter

T = TypeVar("T")

REFRESH_HZ = 2
"""Redraws per second of a bar on a terminal."""


@contextmanager
def track(items: Iterable[T], *, label: str, total: int | None = None, completed: int = 0,
          enabled: bool = True) -> Iterator[Iterator[T]]:
    """A progress bar over ``items``, as a context manager that gives their iterator::

        with track(range(n), label=f"inspect {path}") as frames:
            for i in frames:
                ...

    The bar advances as each item's work is done (when the next one is asked for), and
    is closed when the ``with`` block ends, also by an exception (its last state stays
    on stderr, before the command's ``error:`` line).

    Parameters
    ----------
    items : the loop's items (an iterable; consumed lazily).
    label : the bar's text (``COMMAND WHAT``, e.g. ``simulate hover``).
    total : items of the whole job (default ``completed + len(items)``).
    completed : items done before (a resumed run starts its bar there).
    enabled : show the bar; nothing is shown either when there is nothing to do
        (``total - completed`` is 0).
    """
    if total is None:
        total = completed + len(items)  # type: ignore[arg-type]
    if not enabled or total - completed <= 0:
        yield iter(items)
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    cols = (TextColumn(label, markup=False), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
            TimeRemainingColumn())
    # redrawn twice a second on a terminal (rich's default, 10, cost a simulation's driver 5 ms of
    # CPU per frame in its refresh thread, as much as writing the frame)
    with Progress(*cols, console=Console(file=sys.stderr), transient=False, refresh_per_second=REFRESH_HZ) as bar:
        task = bar.add_task("frames", total=total, completed=completed)

        def advancing() -> Iterator[T]:
            for item in items:
                yield item
                bar.advance(task)

        yield advancing()


def write_frames(writer: SequenceWriter, frames: Iterable[tuple], *, label: str, total: int,
                 n_todo: int, progress: bool = True) -> None:
    """Write each ``(index, arrays, events)`` of ``frames`` with
    :meth:`sim.store.SequenceWriter.write_frame` as it arrives, under a :func:`track` bar.

    Parameters
    ----------
    frames : iterable of (int, dict of arrays, events or None), lazily produced.
    label : the bar's text (``simulate <scene>``).
    total : frames of the whole store; ``total - n_todo`` were written before.
    n_todo : frames that ``frames`` yields.
    progress : show the bar (no bar when ``n_todo`` is 0).
    """
    with track(frames, label=label, total=total, completed=total - n_todo, enabled=progress) as todo:
        for i, data, events in todo:
            writer.write_frame(i, data, events)
