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
encoding) of this one, in a thread (:func:`pipelined`).
"""
from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterable, Iterator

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


class _Failed:
    def __init__(self, exc: BaseException):
        self.exc = exc


_DONE = object()


def usable_cores() -> int:
    """CPU cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not on every platform
        return max(1, os.cpu_count() or 1)


def pipelined(sim, indices: Iterable[int], *, threads: int | None = None) -> Iterator[tuple[int, dict, dict | None]]:
    """Yield (index, arrays, events) of each frame, in order, rendering frame i + 1 (Mitsuba,
    in a background thread) while frame i is finished (detector, reconstruction: NumPy)
    and handed to the caller (who writes it). At most two rendered frames wait, so memory
    stays flat; the bytes are those of ``sim.frame(i)``, frame by frame (Dr.Jit's results
    do not depend on its thread count).

    ``threads``: Dr.Jit worker threads while the frames run, default one fewer than the
    usable cores (at least 1), so that the NumPy stages have a core of their own rather
    than preempting the render's parallel kernels (measured on 2 cores: the render then
    costs 46 instead of 70 ms of CPU per frame); restored afterwards.
    """
    import queue
    import threading

    indices = [int(i) for i in indices]
    if len(indices) <= 1:
        for i in indices:
            yield (i, *sim.frame(i))
        return
    import drjit as dr

    before = dr.thread_count()
    dr.set_thread_count(max(1, usable_cores() - 1) if threads is None else max(1, int(threads)))
    q: queue.Queue = queue.Queue(maxsize=1)
    stop = threading.Event()

    def put(item) -> bool:
        while not stop.is_set():
            try:
                q.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        try:
            for i in indices:
                if stop.is_set() or not put(sim.render(i)):
                    return
        except BaseException as exc:  # handed to the consumer, raised there
            put(_Failed(exc))
            return
        put(_DONE)

    worker = threading.Thread(target=produce, name="gmapd-render", daemon=True)
    worker.start()
    try:
        while True:
            item = q.get()
            if item is _DONE:
                return
            if isinstance(item, _Failed):
                raise item.exc
            yield (item.index, *sim.finish(item.index, item))
    finally:
        stop.set()
        worker.join()
        dr.set_thread_count(before)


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
    in-process this thread), for ``SequenceWriter.write_frame``."""
    if not indices:
        return
    if client is None:
        sim = _cached_simulator(scenario_json, seed)
        if encoder is not None:
            for i, data, events in pipelined(sim, indices):
                yield i, encoder.encode(i, data, events), None
        else:
            yield from pipelined(sim, indices)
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
