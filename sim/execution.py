"""Where frames are computed: in this process, on a local Dask cluster (``workers``),
or on an existing Dask scheduler (``scheduler``).

Frames are independent given (scenario, seed): each frame's random streams derive from
(seed, frame index), so the bytes do not depend on how the work is split. Work goes out
as chunks of frame indices; at most ``2 x workers`` chunks are in flight, so the driver's
memory stays flat however long the sequence. Workers return frame arrays to the driver,
which writes the store: no shared filesystem is needed.
"""
from __future__ import annotations

import contextlib
import json
from collections.abc import Iterable, Iterator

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


def simulate_chunk(scenario_json: str, seed: int, indices: list[int], threads: int | None = None):
    """Compute frames ``indices``; returns [(index, arrays, events)] (runs on a worker)."""
    if threads:
        import drjit as dr

        dr.set_thread_count(threads)
    sim = _cached_simulator(scenario_json, seed)
    return [(i, *sim.frame(i)) for i in indices]


def chunks(indices: Iterable[int], size: int) -> list[list[int]]:
    idx = list(indices)
    return [idx[k:k + size] for k in range(0, len(idx), size)]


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
    cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=40)
    client = Client(cluster)
    client.gmapd_threads = 1  # Dr.Jit threads per worker process
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def run(scenario_json: str, seed: int, indices: list[int], *, client=None,
        chunk_size: int = 8) -> Iterator[tuple[int, dict, dict | None]]:
    """Yield (index, arrays, events) for each frame in ``indices``, in completion order,
    in-process (``client`` None) or on the Dask ``client``."""
    if not indices:
        return
    if client is None:
        for part in chunks(indices, chunk_size):
            yield from simulate_chunk(scenario_json, seed, part)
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
        ac.add(client.submit(simulate_chunk, scenario_json, seed, part, threads, pure=False))
    for fut in ac:
        result = fut.result()
        fut.release()
        part = next(pending, None)
        if part is not None:
            ac.add(client.submit(simulate_chunk, scenario_json, seed, part, threads, pure=False))
        yield from result
