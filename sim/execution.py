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
encoding) of this one (:func:`pipelined`): in a second process for a long enough
sequence (:data:`PROCESS_MIN_FRAMES`; the finish then has its own interpreter, so the
renderer's Python tracing, which holds the GIL, does not stall it), else in a thread.
"""
from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterable, Iterator

from .pipeline import FrameFinisher, FrameSimulator
from .scenario import scenario_from_dict

PROCESS_MIN_FRAMES = 24
"""From this many frames :func:`pipelined` finishes them in a second process (its start,
~1-2 s of imports, is then paid back); fewer frames, or a single usable core: a thread."""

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


def pipelined(sim, indices: Iterable[int], *, threads: int | None = None, encoder=None,
              process: bool | None = None) -> Iterator[tuple[int, object, dict | None]]:
    """Yield (index, arrays, events) of each frame, in order, rendering frame i + 1 while
    frame i is finished (detector, reconstruction: NumPy) and handed to the caller (who
    writes it). At most two rendered frames wait, so memory stays flat; the bytes are
    those of ``sim.frame(i)``, frame by frame (Dr.Jit's results do not depend on its
    thread count, nor the finish on where it runs).

    ``encoder`` (:class:`sim.store.FrameEncoder`): yield (index, EncodedFrame, None), the
    frame compressed and hashed where it was finished.

    ``process``: finish in a second process (:class:`sim.pipeline.FrameFinisher`, spawned
    once; this process renders and writes), True / False, or None (default): when there
    are at least :data:`PROCESS_MIN_FRAMES` frames and two usable cores. Otherwise the
    render runs in a background thread and the finish in this one; they share the GIL,
    which the renderer's Python tracing holds about half of its time.

    ``threads``: Dr.Jit worker threads while the frames run, default one fewer than the
    usable cores (at least 1), so that the NumPy stages have a core of their own rather
    than preempting the render's parallel kernels (measured on 2 cores: the render then
    costs 46 instead of 70 ms of CPU per frame); restored afterwards.
    """
    indices = [int(i) for i in indices]

    def encoded(i, data, events):
        return (i, encoder.encode(i, data, events), None) if encoder is not None else (i, data, events)

    if len(indices) <= 1:
        for i in indices:
            yield encoded(i, *sim.frame(i))
        return
    import drjit as dr

    if process is None:
        process = len(indices) >= PROCESS_MIN_FRAMES and usable_cores() >= 2
    before = dr.thread_count()
    dr.set_thread_count(max(1, usable_cores() - 1) if threads is None else max(1, int(threads)))
    try:
        if process:
            yield from _pipelined_process(sim, indices, encoder)
        else:
            yield from (encoded(i, d, e) for i, d, e in _pipelined_thread(sim, indices))
    finally:
        dr.set_thread_count(before)


def _finish_server(fd: int) -> None:
    """The finishing process (``python -c``, started by :func:`_pipelined_process`): on
    the connection ``fd``, first (scenario JSON, seed, encoder), then rendered frames;
    answers each with ("ok", (index, arrays or EncodedFrame, events)) or ("error",
    exception); exits at end of input."""
    import pickle
    import signal
    from multiprocessing.connection import Connection

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it ends our input
    conn = Connection(fd)
    try:
        scenario_json, seed, encoder = pickle.loads(conn.recv_bytes())
        fin = FrameFinisher(scenario_from_dict(json.loads(scenario_json)), seed=seed)
        while True:
            try:
                rendered = pickle.loads(conn.recv_bytes())
            except EOFError:
                return
            try:
                data, events = fin.finish(rendered.index, rendered)
                out = (rendered.index, encoder.encode(rendered.index, data, events), None) if encoder is not None \
                    else (rendered.index, data, events)
                msg = ("ok", out)
            except Exception as exc:  # handed to the parent, raised there
                msg = ("error", exc)
            conn.send_bytes(pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL))
    finally:
        conn.close()


def _pipelined_process(sim, indices: list[int], encoder) -> Iterator[tuple[int, object, dict | None]]:
    """:func:`pipelined` with the finish in a second process (:func:`_finish_server`): this
    process renders frame i + 1 (and the caller writes frame i - 1) while that one finishes
    frame i. The child is a fresh interpreter (``python -c``, not multiprocessing's spawn,
    which would import the caller's ``__main__`` again); frames go over a socket pair,
    pickled; a thread here receives the results, so neither side can block the other."""
    import pickle
    import queue
    import socket
    import subprocess
    import sys
    import threading
    from multiprocessing.connection import Connection
    from pathlib import Path

    ours, theirs = socket.socketpair()
    env = dict(os.environ)  # this package importable there, however it was found here
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    proc = subprocess.Popen([sys.executable, "-c", f"from sim.execution import _finish_server; _finish_server({theirs.fileno()})"],
                            pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL, env=env)
    theirs.close()
    conn = Connection(os.dup(ours.fileno()))
    results: queue.Queue = queue.Queue()

    def receive() -> None:
        try:
            for _ in indices:
                results.put(pickle.loads(conn.recv_bytes()))
        except Exception as exc:  # EOF, a reset, or our side closed (see below)
            results.put(("died", exc))

    reader = threading.Thread(target=receive, name="gmapd-finish-results", daemon=True)
    reader.start()

    def take():
        kind, value = results.get()
        if kind == "ok":
            return value
        if kind == "error":
            raise value
        raise RuntimeError(f"the finishing process died (exit status {proc.wait()}): {value}")

    sent = got = 0
    try:
        conn.send_bytes(pickle.dumps((json.dumps(sim.scn.model_dump(mode="json")), sim.seed, encoder),
                                     protocol=pickle.HIGHEST_PROTOCOL))
        for i in indices:
            rendered = sim.render(i)
            while got < sent and not results.empty():
                got += 1
                yield take()
            try:
                conn.send_bytes(pickle.dumps(rendered, protocol=pickle.HIGHEST_PROTOCOL))
            except OSError:  # the child is gone: its reason comes through the results
                break
            sent += 1
            del rendered
        while got < sent:
            got += 1
            yield take()
        if sent < len(indices):
            take()
    finally:
        with contextlib.suppress(OSError):
            ours.shutdown(socket.SHUT_RDWR)  # wakes the receiving thread; the child sees the end of its input
        ours.close()
        reader.join(timeout=5)
        conn.close()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:  # pragma: no cover - a hung child
            proc.kill()
            proc.wait()


def _pipelined_thread(sim, indices: list[int]) -> Iterator[tuple[int, dict, dict | None]]:
    """:func:`pipelined` with the render in a background thread and the finish in this one."""
    import queue
    import threading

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
    in-process this thread), for ``SequenceWriter.write_frame``."""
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
