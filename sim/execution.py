"""Where frames are computed: in this process, on a local Dask cluster (``workers``),
or on an existing Dask scheduler (``scheduler``).

Frames are independent given (scenario, seed): each frame's random streams derive from
(seed, frame index), so the bytes do not depend on how the work is split. Work goes out
as chunks of frame indices; at most ``2 x workers`` chunks are in flight, so the driver's
memory stays flat however long the sequence. Workers return frames to the driver, which
writes the store: no shared filesystem is needed. Given the store's encoder
(:meth:`sim.store.SequenceWriter.encoder`, as ``sim.simulate`` passes it), a worker returns
each frame compressed and hashed (:class:`sim.store.EncodedFrame`, ~0.3 MB against 3.5 MB of
arrays), so the driver only writes bytes.

The driver's CPU per frame (measured on 2 workers, chunks of 8, ``elf4_hover_100m``, a
busy 2-core machine): 9-11 ms, against 26-31 ms before: the chunk files 4.8 ms (19 files
of a frame, written in this thread: mostly the file system's cost per file), receiving
3 ms (the event loop that the scheduler, the nannies and the client share in this
process; unpickling 0.03 ms), the rest the loop and the progress bar. Before, Dask's
background work took 65 ms of CPU a second here and 50 in each worker
(:data:`LOCAL_CLUSTER_CONFIG`), results were relayed by the scheduler, and zarr's I/O loop
cost 8.5 ms per frame's files. A worker's frame costs 95-120 ms of CPU, so 2 workers on 2
free cores can give ``2 w / (w + d)`` = 1.8-1.85 x one worker.

In-process, the render of the next frame overlaps the finish (detector, reconstruction,
encoding) of this one, in a finishing process (:func:`pipelined`).
"""
from __future__ import annotations

import collections
import contextlib
import json
import os
from collections.abc import Iterable, Iterator

from .finish_process import FinishProcess
from .pipeline import FrameSimulator
from .scenario import scenario_from_dict

_CACHE: dict[str, object] = {}


def _cached_simulator(scenario_json: str, seed: int):
    """One FrameSimulator per process and scenario: the scene is built and JIT-compiled once."""
    key = f"{seed}:{scenario_json}"
    sim = _CACHE.get(key)
    if sim is None:
        _CACHE.clear()
        sim = FrameSimulator(scenario_from_dict(json.loads(scenario_json)), seed=seed)
        _CACHE[key] = sim
    return sim


def simulate_chunk(scenario_json: str, seed: int, indices: list[int], threads: int | None = None, encoder=None):
    """Compute frames ``indices``; returns [(index, arrays, events)] (runs on a worker),
    or with ``encoder`` (a :class:`sim.store.FrameEncoder`) [(index, EncodedFrame, None)]:
    the frame compressed and hashed here, so the driver only writes its bytes (and
    receives ~0.3 MB instead of the 3.3 MB dense histogram of a 64 x 64 x 400 frame)."""
    if threads:
        import drjit as dr

        dr.set_thread_count(threads)
    sim = _cached_simulator(scenario_json, seed)
    if encoder is None:
        return [(i, *sim.frame(i)) for i in indices]
    return [(i, encoder.encode(i, *sim.frame(i)), None) for i in indices]


def usable_cores() -> int:
    """CPU cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not on every platform
        return max(1, os.cpu_count() or 1)


PROCESS_MIN_FRAMES = 32
"""Fewest frames a run needs before :func:`pipelined` starts finishing processes by
default. Measured on 2 cores: each child costs ~1.3 s CPU to start (its imports; 2.7 s at
load 4), and a 6-frame store took 11.8 s with two children against 5.7 s without, while
the overlap saves ~15-25 ms a frame at 200 pulses and more at 1000 (the finish then costs
more than the render). The demo's sequences (40-60 frames) and the paper's (300-1600)
use them; the tests' few-frame stores do not."""


def pipelined(sim, indices: Iterable[int], *, threads: int | None = None, finishers: int | None = None,
              encoder=None) -> Iterator[tuple[int, object, dict | None]]:
    """Yield (index, arrays, events) of each frame, in order, rendering the next frames
    (Mitsuba, in this process) while finishing processes
    (:class:`sim.finish_process.FinishProcess`: detector, reconstruction and, given
    ``encoder``, the store's encoding; NumPy, each with a GIL of its own) finish the
    previous ones, frame k in process ``k mod finishers``. At most ``finishers + 1`` frames
    are in flight, so memory stays flat; the bytes are those of ``sim.frame(i)``, frame by
    frame (Dr.Jit's results do not depend on its thread count, and the finish depends on
    (scenario, seed, i) alone).

    ``encoder`` (:meth:`sim.store.SequenceWriter.encoder`): yield (index, EncodedFrame,
    None), encoded in the finishing process, for ``SequenceWriter.write_frame``.

    No process, each frame ``sim.frame(i)`` here, one stage after the other, for one
    frame or one usable core (a second process would only add its start-up, ~1-3 s, and
    the transfers), and for frames whose photons cannot be cut to the rendered window and
    are large (:func:`ships_whole_states`: blade states with receiver blur or haze, 16 x
    6.5 MB a frame; measured 14 s against 10 s a frame and 1.6 GB against 0.7 GB peak
    when shipped). A thread would give nothing there: the render holds the GIL.

    Nor for a run of fewer than :data:`PROCESS_MIN_FRAMES` frames unless ``finishers``
    is given: there the children's start-up costs more than the overlap saves.

    ``finishers``: finishing processes (0: none, each frame finished here), default the usable cores (at most one per frame
    after the first): where the finish costs more than the render (1000 pulses at long
    range: ~130 against ~30 ms of CPU) two of them share the cores the render leaves idle;
    where it costs less, the second waits. ``threads``: Dr.Jit worker threads while the
    frames run, default one fewer than the usable cores (at least 1), so that a finishing
    process has a core of its own rather than preempting the render's parallel kernels;
    restored afterwards.
    """
    indices = [int(i) for i in indices]
    auto = finishers is None
    if (len(indices) <= 1 or usable_cores() < 2 or ships_whole_states(sim) or (not auto and int(finishers) < 1)
            or (auto and len(indices) < PROCESS_MIN_FRAMES)):
        for i in indices:
            data, events = sim.frame(i)
            yield (i, encoder.encode(i, data, events), None) if encoder is not None else (i, data, events)
        return
    import drjit as dr

    n_fin = max(1, min(usable_cores() if finishers is None else int(finishers), len(indices) - 1))
    before = dr.thread_count()
    dr.set_thread_count(max(1, usable_cores() - 1) if threads is None else max(1, int(threads)))
    try:
        with contextlib.ExitStack() as stack:
            # the children start (imports, detector) while this process renders the first frames
            children = [stack.enter_context(FinishProcess(sim.scn, sim.seed, encoder,
                                                          signal_in_window=not sim.renderer.blur_on))
                        for _ in range(n_fin)]
            waiting = collections.deque()  # the child of each frame in flight, oldest first
            for k, i in enumerate(indices):
                child = children[k % n_fin]
                child.submit(sim.render(i))
                waiting.append(child)
                if len(waiting) > n_fin:
                    yield waiting.popleft().receive()
            while waiting:
                yield waiting.popleft().receive()
    finally:
        dr.set_thread_count(before)


def ships_whole_states(sim) -> bool:
    """Whether the frames of ``sim`` (a :class:`sim.pipeline.FrameSimulator`) hold per-blade-state
    photons (``propeller_model = "mixture"``) that are non-zero outside the rendered window
    (receiver blur, or haze backscatter in every state's flux), so that a finishing process
    would receive every state's whole (H, W, K) cube."""
    return sim.blade_period_s is not None and (sim.renderer.blur_on or sim.scn.atmosphere.backscatter)


def chunks(indices: Iterable[int], size: int, workers: int = 1) -> list[list[int]]:
    """``indices`` split, in order, into chunks of at most ``size`` frames (a Dask task each).

    For several ``workers`` the chunks shrink towards the end (guided self-scheduling: at
    most ``ceil(remaining / (2 workers))`` frames each), so that the last ones end close
    together and no worker waits a whole chunk for the others: a sequence of 50 frames
    on 2 workers in chunks of 8 would leave one worker idle for 8 frames at its end (a
    third of a 2-worker run of it); the extra tasks cost the driver ~10 ms of CPU each."""
    idx = list(indices)
    size = max(1, int(size))
    if workers <= 1:
        return [idx[k:k + size] for k in range(0, len(idx), size)]
    out, k = [], 0
    while k < len(idx):
        n = min(size, -(-(len(idx) - k) // (2 * int(workers))))
        out.append(idx[k:k + n])
        k += n
    return out


# glibc malloc settings of the local workers, set before they start. Dask's default
# (MALLOC_TRIM_THRESHOLD_=65536) fixes glibc's mmap threshold at 128 KiB, so every
# frame's large temporaries (6.5 MB signal cube, histogram buffers) are mmapped, faulted
# in and unmapped again: measured 25-70 % more CPU per frame. Large blocks from the heap,
# trimmed only beyond 256 MiB, give the cost of a plain process; memory stays flat.
WORKER_MALLOC_ENV = {
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": str(256 << 20),
    "distributed.nanny.pre-spawn-environ.MALLOC_MMAP_THRESHOLD_": str(64 << 20),
}


# Dask's background work on a local cluster, set before it starts. With the defaults an idle
# cluster of 2 workers costs 65 ms of CPU per second in this process (scheduler, nannies and
# client share its event loop) and 50 ms per second in each worker: the 10 ms statistical
# profiler of each worker, a 20 ms event-loop tick, 100 ms memory polls, 500 ms system
# monitor, work stealing. That is 8 % of a 2-core machine, taken from the frames (measured:
# 17 ms of a worker's CPU per frame when the machine is busy). Quieted: 14 and 5 ms per
# second. None of it is needed here: no dashboard, and the memory limits are still enforced
# (polled each second; a frame's memory is flat).
LOCAL_CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.admin.system-monitor.gil.enabled": False,
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.scheduler.work-stealing": False,
}


@contextlib.contextmanager
def dask_client(*, workers: int | None = None, scheduler: str | None = None):
    """A Dask client on a new local cluster of ``workers`` single-threaded processes, or
    on the scheduler at ``scheduler``; None when neither is given (run in-process)."""
    if not workers and not scheduler:
        yield None
        return
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise ValueError(f"scheduler: cannot connect to {scheduler}: {exc}") from None
        try:
            yield client
        finally:
            client.close()
        return
    if workers < 1:
        raise ValueError(f"workers: must be >= 1, got {workers}")
    import dask

    try:
        with dask.config.set({**WORKER_MALLOC_ENV, **LOCAL_CLUSTER_CONFIG}):
            cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=40)
    except (RuntimeError, OSError) as exc:  # a worker that died while starting, no free port, ...
        raise ValueError(f"workers: the local Dask cluster of {workers} workers failed to start: {exc}") from None
    # results fetched from the workers directly, not relayed by the scheduler (which runs in
    # this process: each frame's bytes would cross this process's event loop twice)
    client = Client(cluster, direct_to_workers=True)
    client.gmapd_threads = 1  # Dr.Jit threads per worker process
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def run(scenario_json: str, seed: int, indices: list[int], *, client=None,
        chunk_size: int = 8, encoder=None) -> Iterator[tuple[int, object, dict | None]]:
    """Yield (index, arrays, events) for each frame in ``indices``, in completion order,
    in-process (``client`` None: :func:`pipelined`, the next frame rendering while this
    one is finished) or on the Dask ``client`` (chunks of at most ``chunk_size`` frames,
    smaller towards the end: :func:`chunks`).

    ``encoder`` (:meth:`sim.store.SequenceWriter.encoder`): yield (index, EncodedFrame,
    None) instead, compressed and hashed where the frame was finished (a Dask worker, or
    in-process the finishing process), for ``SequenceWriter.write_frame``."""
    if not indices:
        return
    if client is None:
        yield from pipelined(_cached_simulator(scenario_json, seed), indices, encoder=encoder)
        return
    from distributed import as_completed

    threads = getattr(client, "gmapd_threads", None)
    n_workers = max(1, len(client.scheduler_info().get("workers", {})))
    pending = iter(chunks(indices, chunk_size, n_workers))
    ac = as_completed()
    for _ in range(2 * n_workers):
        part = next(pending, None)
        if part is None:
            break
        ac.add(client.submit(simulate_chunk, scenario_json, seed, part, threads, encoder, pure=False))
    from distributed import KilledWorker

    for fut in ac:
        try:
            result = fut.result()
        except KilledWorker as exc:  # the chunk killed worker after worker (Dask's allowed failures)
            raise ValueError(f"workers: Dask workers died computing frames ({exc}); the frames written are "
                             f"kept: run again with --resume") from None
        fut.release()
        part = next(pending, None)
        if part is not None:
            ac.add(client.submit(simulate_chunk, scenario_json, seed, part, threads, encoder, pure=False))
        yield from result
