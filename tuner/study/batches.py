"""The simulation's batches on a Dask cluster: ``tune``, ``survive`` and ``validate --spec`` with ``--workers N`` or
``--scheduler ADDRESS``, like ``tuner study``.

Every judgement of a design over many plants (the robust search's training set and its adversary's pool, the
held-out certificate, ``survive --rigs``, ``validate --spec``) is one disturbance batch
(:func:`tuner.sim.batch.run_batch`). Inside :func:`batches_on_cluster` a batch over more than one plant is cut into
chunks of plants, about two a worker, that run as Dask tasks on the cluster's workers (one thread each); the chunks
come back in their order and merge into the one call's result. A trial does not depend on the trials beside it, so
the result is the serial one bit for bit, whatever the cluster (``tests/test_batch.py``).
"""
from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

__all__ = ["batches_on_cluster", "TASKS_PER_WORKER"]

#: chunks of plants a batch is cut into, per worker (two: a worker that finishes early takes another)
TASKS_PER_WORKER = 2


def _in_one_thread(fn: Callable, job: dict):
    """A chunk on a worker: the kernel on one thread (the worker is one of the cluster's processes, one a core)."""
    from .run import _one_thread
    with _one_thread(1):
        return fn(**job)


@contextlib.contextmanager
def batches_on_cluster(scheduler: str | None, workers: int | None, connect_timeout_s: float,
                       waiting: Callable[[str], None] | None = None) -> Iterator[int]:
    """Run the batches of the block on the Dask scheduler at ``scheduler``, else on a new LocalCluster of ``workers``
    processes; yields the number of workers. ``workers`` 0 or None and no scheduler: here, serially, as without this
    block (yields 0). ``waiting(text)``: once, when the scheduler has not answered within 5 s."""
    from ..sim.batch import chunks_run_by
    from .run import _client, check_cluster_options, local_workers

    check_cluster_options(scheduler, workers, connect_timeout_s)
    if scheduler is None and not workers:
        yield 0
        return
    client, cluster = _client(scheduler, local_workers(workers, 1 << 30), connect_timeout_s, waiting)
    try:
        n = max(1, len(client.scheduler_info().get("workers", {})))

        def mapper(fn: Callable, jobs: list[dict]) -> list:
            futures = client.map(_in_one_thread, [fn] * len(jobs), jobs, pure=False)
            return client.gather(futures)

        with chunks_run_by(mapper, TASKS_PER_WORKER * n):
            yield n
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
