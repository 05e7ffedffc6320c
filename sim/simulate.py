"""``simulate(scenario, out, ...)``: run the frame pipeline over a sequence into a store,
resumably, in-process or on Dask (see :mod:`sim.execution`). Open loop only: a ``[servo]``
scenario's frames depend on its in-loop tracker, and :mod:`sim.closed_loop` simulates it
with a tracker instance it is given."""
from __future__ import annotations

import contextlib
import json
from pathlib import Path

from .progress import write_frames
from .scenario import Scenario, with_overrides
from .sequence import Sequence, open_sequence
from .store import SequenceWriter, fingerprint


def store_record(scn: Scenario) -> dict:
    """What identifies a store's content: the validated scenario (with frames and seed)."""
    rec = {"name": scn.name, "scenario": scn.model_dump(mode="json"), "seed": scn.run.seed, "n_frames": scn.run.frames}
    rec["fingerprint"] = fingerprint(rec)
    return rec


def with_run(scn: Scenario, *, frames: int | None = None, seed: int | None = None) -> Scenario:
    """``scn`` with ``run.frames`` / ``run.seed`` overridden where given (validated)."""
    over = {}
    if frames is not None:
        over["run.frames"] = frames
    if seed is not None:
        over["run.seed"] = seed
    return with_overrides(scn, **over) if over else scn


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
    ValueError
        A ``[servo]`` scenario (its frames need the in-loop tracker:
        :func:`sim.closed_loop.simulate_closed_loop`), or ``workers`` < 1.
    """
    # start-up: the frame pipeline imports the renderer, the targets (trimesh) and the detector,
    # 3-5 s of `python -X importtime -c "import sim.pipeline"` on the shared 2-core machine that
    # `import sim` (store readers, `gmapd inspect`, `gmapd scenes`) does not need
    from . import execution
    from .pipeline import array_specs, event_names, preflight

    scn = with_run(scn, frames=frames, seed=seed)
    if workers is not None and workers < 1:
        raise ValueError(f"workers: must be >= 1, got {workers}")
    if scn.loop_tracker is not None:
        raise ValueError(f"{scn.name}: servo: a closed-loop scenario needs its in-loop tracker ([servo], or detector.gate_mode = 'tracker'); simulate it with "
                         f"sim.closed_loop.simulate_closed_loop(scn, out, tracker) or benchmarks.simulate")
    preflight(scn)  # fail on bad targets/flights before anything is written
    record = store_record(scn)
    writer = SequenceWriter(out, array_specs(scn), scn.run.frames, record, resume=resume, force=force,
                            events=event_names(scn))
    todo = [int(i) for i in (~writer.done_frames()).nonzero()[0]]
    scenario_json = json.dumps(scn.model_dump(mode="json"))
    label = f"simulate {scn.name}"
    if client is None and todo and (workers or scheduler):
        with execution.dask_client(workers=workers, scheduler=scheduler) as own:
            frames_in = execution.run(scenario_json, scn.run.seed, todo, client=own, chunk_size=chunk_size,
                                      encoder=writer.encoder())
            write_frames(writer, frames_in, label=label, total=scn.run.frames, n_todo=len(todo), progress=progress)
    else:
        # with a Dask client the frames are compressed and hashed on the workers; in-process
        # (client None) on this thread as each is finished, while the next one renders in a
        # background thread
        frames_in = execution.run(scenario_json, scn.run.seed, todo, client=client, chunk_size=chunk_size,
                                  encoder=writer.encoder())
        # on an error (a full disk) the frame source is closed first: its render thread stops
        # before the interpreter exits (a Dr.Jit thread still running then aborts the process)
        with contextlib.closing(frames_in):
            write_frames(writer, frames_in, label=label, total=scn.run.frames, n_todo=len(todo), progress=progress)
    writer.finish()  # also releases the store's lock (a failed run's is dropped with the writer)
    seq = open_sequence(Path(out))
    seq.written_frames = len(todo)  # 0: a complete store, re-verified intact, nothing written
    return seq
