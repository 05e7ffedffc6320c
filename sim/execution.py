"""Where frames are computed: in this process, on a local Dask cluster (``workers``),
or on an existing Dask scheduler (``scheduler``).

Frames are independent given (scenario, seed): each frame's random streams derive from
(seed, frame index), so the bytes do not depend on how the work is split. Work goes out
as chunks of frame indices; at most ``2 x workers`` chunks are in flight, so the driver's
memory stays flat however long the sequence. Workers return frames to the driver, which
writes the store: no shared filesystem is needed. Given the store's encoder
(:meth:`sim.store.SequenceWriter.encoder`, as ``sim.simulate`` passes it), a worker returns
each frame compressed and hashed (:class:`sim.store.EncodedFrame`, ~0.3 MB against 3.5 MB of
arrays), so the driver only writes bytes (measured: 2 ms of driver CPU per frame against
15-22 ms for zarr's ``array[i] = value`` of the arrays).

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

    ``finishers``: finishing processes, default the usable cores (at most one per frame
    after the first): where the finish costs more than the render (1000 pulses at long
    range: ~130 against ~30 ms of CPU) two of them share the cores the render leaves idle;
    where it costs less, the second waits. ``threads``: Dr.Jit worker threads while the
    frames run, default one fewer than the usable cores (at least 1), so that a finishing
    process has a core of its own rather than preempting the render's parallel kernels;
    restored afterwards.
    """
    indices = [int(i) for i in indices]
    if len(indices) <= 1 or usable_cores() < 2 or ships_whole_states(sim):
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


def chunks(indices: Iterable[int], size: int) -> list[list[int]]:
    idx = list(indices)
    return [idx[k:k + size] for k in range(0, len(idx), size)]


# glibc malloc settings of the local workers, set before they start. Dask's default
# (MALLOC_TRIM_THRESHOLD_=65536) fixes glibc's mmap threshold at 128 KiB, so every
# frame's large temporaries (6.5 MB signal cube, histogram buffers) are mmapped, faulted
# in and unmapped again: measured 25-70 % more CPU per frame. Large blocks from the heap,
# trimmed only beyond 256 MiB, give the cost of a plain process; memory stays flat.
WORKER_MALLOC_ENV = {
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": str(256 << 20),
    "distributed.nanny.pre-spawn-environ.MALLOC_MMAP_THRESHOLD_": str(64 << 20),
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
        with dask.config.set(WORKER_MALLOC_ENV):
            cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=40)
    except (RuntimeError, OSError) as exc:  # a worker that died while starting, no free port, ...
        raise ValueError(f"workers: the local Dask cluster of {workers} workers failed to start: {exc}") from None
    client = Client(cluster)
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
    one is finished) or on the Dask ``client`` (chunks of ``chunk_size`` frames).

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
    pending = iter(chunks(indices, chunk_size))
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
