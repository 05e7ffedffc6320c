"""The Dask path's own pieces: how frames are split into tasks, and the local cluster's
settings (Dask's background work quieted on the workers, results fetched from them
directly). That 1 and 2 workers write the same bytes as in-process: tests/sim/test_sequence.py."""
import pytest

from sim import execution


@pytest.mark.parametrize("n,size,workers", [(50, 8, 2), (96, 8, 2), (7, 8, 3), (1, 8, 2), (32, 8, 1), (10, 3, 1)])
def test_chunks_cover_the_frames_in_order_and_shrink_towards_the_end(n, size, workers):
    idx = list(range(100, 100 + n))
    parts = execution.chunks(idx, size, workers)
    assert [i for p in parts for i in p] == idx and all(1 <= len(p) <= size for p in parts)
    sizes = [len(p) for p in parts]
    if workers == 1:
        assert sizes == [size] * (n // size) + ([n % size] if n % size else [])
    else:
        assert sizes == sorted(sizes, reverse=True)  # never a larger chunk after a smaller one
        # each chunk at most 1/(2 workers) of what was left: the last ones end close together
        left = n
        for s in sizes:
            assert s <= max(1, -(-left // (2 * workers)))
            left -= s


def test_chunks_of_a_50_frame_sequence_on_2_workers():
    assert [len(p) for p in execution.chunks(range(50), 8, 2)] == [8, 8, 8, 7, 5, 4, 3, 2, 2, 1, 1, 1]


def test_local_cluster_runs_quiet_and_fetches_from_the_workers():
    import dask

    with execution.dask_client(workers=1) as client:
        assert client.direct_to_workers is True and client.gmapd_threads == 1
        keys = list(execution.LOCAL_CLUSTER_CONFIG)
        on_worker = next(iter(client.run(lambda: {k: dask.config.get(k) for k in keys}).values()))
        assert on_worker == execution.LOCAL_CLUSTER_CONFIG
        # the scheduler (in this process) runs without work stealing
        assert "stealing" not in client.cluster.scheduler.extensions
