"""``simulate(scenario, out, ...)``: run the frame pipeline over a sequence into a store,
resumably, in-process or on Dask (see :mod:`sim.execution`)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from . import execution
from .scenario import Scenario, with_overrides
from .sequence import Sequence, open_sequence
from .store import SequenceWriter, fingerprint


def store_record(scn: Scenario) -> dict:
    """What identifies a store's content: the validated scenario (with frames and seed)."""
    rec = {"name": scn.name, "scenario": scn.model_dump(mode="json"), "seed": scn.run.seed, "n_frames": scn.run.frames}
    rec["fingerprint"] = fingerprint(rec)
    return rec


def simulate(scn: Scenario, out, *, frames: int | None = None, seed: int | None = None,
             workers: int | None = None, scheduler: str | None = None, resume: bool = False,
             force: bool = False, progress: bool = True, chunk_size: int = 8, client=None) -> Sequence:
    """Simulate ``scn`` into the store ``out`` and return it opened.

    Parameters
    ----------
    frames, seed : override ``scn.run.frames`` / ``scn.run.seed``.
    workers : start a local Dask cluster with this many single-threaded workers.
    scheduler : address of an existing Dask scheduler (``tcp://host:8786``).
    resume : continue a partial store made from the same scenario and seed.
    force : overwrite whatever is at ``out``.
    progress : show a progress bar on stderr.
    client : an open Dask client to use (see :func:`sim.execution.dask_client`).

    Raises
    ------
    sim.ScenarioError, sim.store.StoreError
        Bad overrides, or a store that exists (without resume/force) or differs.
    """
    from .pipeline import array_specs, preflight

    over = {}
    if frames is not None:
        over["run.frames"] = frames
    if seed is not None:
        over["run.seed"] = seed
    if over:
        scn = with_overrides(scn, **over)
    if workers is not None and workers < 1:
        raise ValueError(f"workers: must be >= 1, got {workers}")
    if scn.servo is not None:  # closed loop: frames depend on each other (sim.closed_loop)
        from .closed_loop import simulate_closed_loop

        return simulate_closed_loop(scn, out, workers=workers, scheduler=scheduler, client=client,
                                    resume=resume, force=force, progress=progress)
    preflight(scn)  # fail on bad targets/flights before anything is written
    record = store_record(scn)
    writer = SequenceWriter(out, array_specs(scn), scn.run.frames, record, resume=resume, force=force)
    todo = [int(i) for i in (~writer.done_frames()).nonzero()[0]]
    scenario_json = json.dumps(scn.model_dump(mode="json"))
    if client is None and todo and (workers or scheduler):
        with execution.dask_client(workers=workers, scheduler=scheduler) as own:
            _write(writer, scn, execution.run(scenario_json, scn.run.seed, todo, client=own, chunk_size=chunk_size,
                                              encoder=writer.encoder()),
                   len(todo), progress)
    else:
        # with a Dask client the frames are compressed and hashed on the workers; in-process
        # (client None) on this thread as each is finished, while the next one renders in a
        # background thread
        _write(writer, scn, execution.run(scenario_json, scn.run.seed, todo, client=client, chunk_size=chunk_size,
                                          encoder=writer.encoder()),
               len(todo), progress)
    writer.finish()
    return open_sequence(Path(out))


def _write(writer: SequenceWriter, scn: Scenario, frames, n_todo: int, progress: bool) -> None:
    """Write (index, arrays, events) as they arrive, with a progress bar on stderr."""
    if not (progress and n_todo):
        for i, data, events in frames:
            writer.write_frame(i, data, events)
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    cols = (TextColumn(f"simulate {scn.name}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn())
    with Progress(*cols, console=Console(file=sys.stderr), transient=False) as bar:
        task = bar.add_task("frames", total=scn.run.frames, completed=scn.run.frames - n_todo)
        for i, data, events in frames:
            writer.write_frame(i, data, events)
            bar.advance(task)
