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
encoding) of this one, in a thread (:func:`pipelined`), or with ``GMAPD_FINISH_PROCESS=1``
in a helper process (:func:`pipelined_process`: Mitsuba holds the GIL about half of its
render, so a finishing thread runs at about half speed beside it).
"""
from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterable, Iterator

import numpy as np

_CACHE: dict[str, object] = {}


def _cached_simulator(scenario_json: str, seed: int):
    """One FrameSimulator per process and scenario: the scene is built and JIT-compiled once."""
    from .pipeline import FrameSimulator
    from .scenario import scenario_from_dict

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


# ------------------------------------------------------------------ finish in a second process
FINISH_PROCESS_MIN_FRAMES = 16
"""With ``GMAPD_FINISH_PROCESS=1``, in-process runs of at least this many frames finish
them (detector, reconstruction, encoding) in a helper process (:func:`pipelined_process`);
otherwise, and by default, in a thread (:func:`pipelined`)."""


FINISH_STATS = {"frames": 0, "wall_s": 0.0, "cpu_s": 0.0}
"""Frames finished in helper processes by :func:`pipelined_process`, in this process's
life, with their wall and CPU time there (benchmarks read it)."""


class _SparseRows:
    """A (..., K) array sent as its non-zero rows (the signal cube outside the target's
    window is zeros): bit-exact, -0.0 and NaN included (rows are tested as integers)."""

    def __init__(self, a: np.ndarray):
        a = np.ascontiguousarray(a)
        self.shape, self.dtype = a.shape, a.dtype
        flat = a.reshape(-1, a.shape[-1])
        bits = flat.view(np.dtype(f"u{a.dtype.itemsize}")) if a.dtype.itemsize in (1, 2, 4, 8) else flat
        self.rows = np.flatnonzero(bits.any(axis=1)).astype(np.int32)
        self.values = flat[self.rows]

    def dense(self) -> np.ndarray:
        out = np.zeros(self.shape, self.dtype)
        out.reshape(-1, self.shape[-1])[self.rows] = self.values
        return out


def _to_wire(rendered):
    """A RenderedFrame with its signal cube as :class:`_SparseRows` (when it has one)."""
    import dataclasses

    res = getattr(rendered, "result", None)
    sig = getattr(res, "signal_photons", None)
    if not (dataclasses.is_dataclass(res) and isinstance(sig, np.ndarray) and sig.ndim >= 2):
        return rendered
    return dataclasses.replace(rendered, result=dataclasses.replace(res, signal_photons=_SparseRows(sig)))


def _from_wire(rendered):
    import dataclasses

    res = getattr(rendered, "result", None)
    if isinstance(getattr(res, "signal_photons", None), _SparseRows):
        return dataclasses.replace(rendered, result=dataclasses.replace(res, signal_photons=res.signal_photons.dense()))
    return rendered


def _finisher_state(sim) -> dict:
    """The FrameSimulator's attributes but the renderer (Mitsuba's objects stay here):
    what :meth:`FrameSimulator.finish` needs, sent once to the helper process."""
    import pickle

    state = {}
    for k, v in vars(sim).items():
        if k == "renderer":
            continue
        try:
            state[k] = pickle.dumps(v, protocol=5)
        except Exception:  # not picklable: finish() does not use it (or fails loudly there)
            continue
    return state


def _finish_worker(rfd: int, wfd: int) -> None:
    """Main loop of the helper process: receive rendered frames, send back finished
    (and encoded) ones, in order. An exception is sent back and raised in the parent."""
    import pickle
    import time
    import traceback
    from multiprocessing.connection import Connection

    from .pipeline import FrameSimulator

    rx, tx = Connection(rfd), Connection(wfd)
    state, encoder = pickle.loads(rx.recv_bytes())
    fin = object.__new__(FrameSimulator)  # no renderer: NumPy stages only
    fin.__dict__.update({k: pickle.loads(v) for k, v in state.items()})
    while True:
        try:
            msg = rx.recv_bytes()
        except EOFError:
            return
        if not msg:
            return
        try:
            t0, c0 = time.perf_counter(), time.process_time()
            r = _from_wire(pickle.loads(msg))
            data, events = fin.finish(r.index, r)
            out = ("ok", r.index, encoder.encode(r.index, data, events) if encoder is not None else (data, events),
                   (time.perf_counter() - t0, time.process_time() - c0))
        except BaseException as exc:  # sent back, raised in the parent
            try:
                pickle.dumps(exc)
                err = exc
            except Exception:
                err = RuntimeError(f"{type(exc).__name__}: {exc}")
            out = ("error", err, traceback.format_exc())
        tx.send_bytes(pickle.dumps(out, protocol=5))


def _start_finish_process():
    import subprocess
    import sys
    from multiprocessing.connection import Connection
    from pathlib import Path

    r_in, w_in = os.pipe()  # parent -> child
    r_out, w_out = os.pipe()  # child -> parent
    root = str(Path(__file__).resolve().parent.parent)
    env = dict(os.environ)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    # glibc: large blocks from the heap, not mmapped and faulted in afresh every frame
    # (each frame's 6.5 MB signal cube and histogram buffers; see WORKER_MALLOC_ENV)
    if os.environ.get("GMAPD_HELPER_MALLOC", "1") != "0":
        for k, v in WORKER_MALLOC_ENV.items():
            env.setdefault(k.rsplit(".", 1)[-1], v)
    code = "import sys; from sim.execution import _finish_worker; _finish_worker(int(sys.argv[1]), int(sys.argv[2]))"
    try:
        proc = subprocess.Popen([sys.executable, "-c", code, str(r_in), str(w_out)], pass_fds=(r_in, w_out),
                                stdin=subprocess.DEVNULL, env=env, close_fds=True)
    finally:
        os.close(r_in)
        os.close(w_out)
    return proc, Connection(w_in, readable=False), Connection(r_out, writable=False)


def pipelined_process(sim, indices: Iterable[int], *, encoder=None, threads: int | None = None,
                      depth: int = 2) -> Iterator[tuple[int, object, dict | None]]:
    """As :func:`pipelined`, with the frames finished (detector, reconstruction and, given
    ``encoder`` (a :class:`sim.store.FrameEncoder`), compression and hash) in a helper
    process: yields (index, arrays, events), or (index, EncodedFrame, None) with
    ``encoder``, in order.

    Why a process: Mitsuba holds the GIL about half of its render (Python-side tracing of
    the integrator, array conversions), so a finishing *thread* runs at about half speed
    beside it (measured on 2 cores: finish 37 ms alone, 85 ms beside the render); the
    helper has a GIL of its own. It gets the renderer-less state of ``sim`` once and each
    frame's render result, the signal cube as its non-zero rows (the target's window);
    it sends back the frame, ~0.3 MB encoded. The bytes are those of ``sim.frame(i)``.
    At most ``depth`` frames are in flight.

    Not the default: measured here only with the 2 cores shared by ~9 runnable processes
    of other sessions (load average 9), where it took 2 x the wall time of the thread
    pipeline and 1.2 x its CPU time (helper 59 ms of CPU per frame, against ~42 ms for
    the same work in-process: transfer, a fresh signal cube per frame); on an idle
    machine the GIL measurement above predicts ~50 against ~85 ms per frame. Opt in
    with ``GMAPD_FINISH_PROCESS=1`` (``sim.simulate``) to measure it there.
    """
    import pickle
    from collections import deque

    import drjit as dr

    indices = [int(i) for i in indices]
    if not indices:
        return
    import queue
    import threading

    before = dr.thread_count()
    proc, tx, rx = _start_finish_process()
    inflight: deque = deque()
    # results are read by a thread, so that neither side blocks writing a frame into a
    # full pipe while the other does the same
    results: queue.Queue = queue.Queue()

    def reader():
        while True:
            try:
                results.put(rx.recv_bytes())
            except (EOFError, OSError):
                results.put(None)
                return

    threading.Thread(target=reader, name="gmapd-finish-reader", daemon=True).start()

    def receive():
        raw = results.get()
        if raw is None:
            raise RuntimeError(f"the finishing process exited (code {proc.poll()})")
        msg = pickle.loads(raw)
        if msg[0] == "error":
            _, exc, tb = msg
            raise exc from RuntimeError(f"in the finishing process:\n{tb}")
        _, i, out, (wall, cpu) = msg
        FINISH_STATS["frames"] += 1
        FINISH_STATS["wall_s"] += wall
        FINISH_STATS["cpu_s"] += cpu
        if i != inflight[0]:  # pragma: no cover - FIFO on both sides
            raise RuntimeError(f"finishing process: got frame {i}, expected {inflight[0]}")
        inflight.popleft()
        return (i, out, None) if encoder is not None else (i, *out)

    try:
        tx.send_bytes(pickle.dumps((_finisher_state(sim), encoder), protocol=5))
        dr.set_thread_count(max(1, usable_cores() - 1) if threads is None else max(1, int(threads)))
        for i in indices:
            r = sim.render(i)
            tx.send_bytes(pickle.dumps(_to_wire(r), protocol=5))
            inflight.append(i)
            del r
            while inflight and (len(inflight) >= depth or not results.empty()):
                yield receive()
        while inflight:
            yield receive()
    finally:
        dr.set_thread_count(before)
        try:
            tx.send_bytes(b"")
        except OSError:
            pass
        tx.close()
        try:
            proc.wait(timeout=10)
        except Exception:  # pragma: no cover - a stuck helper
            proc.kill()
            proc.wait()
        rx.close()  # the reader thread ends on the closed pipe


def _use_finish_process(n: int) -> bool:
    """Opt-in (``GMAPD_FINISH_PROCESS=1``): measured slower than the thread on this
    shared 2-core machine under load (see :func:`pipelined_process`)."""
    return n >= FINISH_PROCESS_MIN_FRAMES and os.environ.get("GMAPD_FINISH_PROCESS", "0") == "1"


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
    None) instead, compressed and hashed where the frame was finished (a Dask worker;
    in-process, the finishing thread, or the helper process of :func:`pipelined_process`
    with ``GMAPD_FINISH_PROCESS=1``), for ``SequenceWriter.write_frame``."""
    if not indices:
        return
    if client is None:
        sim = _cached_simulator(scenario_json, seed)
        if encoder is not None and _use_finish_process(len(indices)):
            yield from pipelined_process(sim, indices, encoder=encoder)
        elif encoder is not None:
            for i, data, events in pipelined(sim, indices):
                yield i, encoder.encode(i, data, events), None
        else:
            yield from pipelined(sim, indices)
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
