"""Where simulation tasks run: a local process pool (the default), this process, or a Dask
cluster.

Every campaign, sweep, tuning run and fault matrix hands its tasks to one :class:`Executor`
as a function and a list of picklable arguments. Each task is deterministic for its
arguments (its own seed, a fresh plant) and returns its result to the caller instead of
writing files where it runs, so a task gives the same result on any worker of any machine,
and :func:`run_ordered` returns the results in the order of the arguments whatever the order
in which they finish.

On a Dask cluster (``distributed``) a worker that dies takes only the tasks it held: the
scheduler notices the lost worker and reassigns them to the others (a task whose worker died
more than ``distributed.scheduler.allowed-failures`` times, 3 by default, is given up with
``KilledWorker``). Each future completes once, so every task's result arrives exactly once.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, TypeVar

from balancebot.core.errors import UsageError
from balancebot.runtime.realtime import die_with_parent

R = TypeVar("R")
Task = Callable[[Any], R]
OnDone = Callable[[int, int], None]  # (tasks done, tasks in all)

CLUSTER_EXTRA = "the cluster extra is not installed: pip install -e '.[cluster]'"

#: Dask settings for processes whose workers run one CPU-bound, pure-Python trial at a time:
#: no statistical profiler in the workers (it samples the running task's stack every 10 ms,
#: taking the interpreter lock from it) and the event loops' responsiveness check every second
#: instead of every 20 ms (in the scheduler, the nannies and the workers). Idle, a LocalCluster
#: of 2 workers takes about 9 % of one core with Dask's defaults and 3 % with these. Start
#: lab workers and the scheduler with the same settings (:data:`CPU_BOUND_DASK_ENV`).
CPU_BOUND_DASK: dict[str, object] = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
}
#: :data:`CPU_BOUND_DASK` as the environment variables Dask reads at start-up.
CPU_BOUND_DASK_ENV: dict[str, str] = {
    "DASK_" + key.upper().replace(".", "__").replace("-", "_"): str(value)
    for key, value in CPU_BOUND_DASK.items()
}


class Executor:
    """Runs ``fn(item)`` for every item; :meth:`completed` yields ``(index, result)`` as each
    task finishes. A context manager: leaving it releases the processes or the connection."""

    workers: int = 1
    name: str = "this process"

    def completed(self, fn: Task[R], items: Sequence[Any]) -> Iterator[tuple[int, R]]:
        for index, item in enumerate(items):
            yield index, fn(item)

    def close(self) -> None:
        """Release what the executor holds (nothing for this process)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


InProcess = Executor  # tasks run here one after another (a live view lives in this process)


class LocalPool(Executor):
    """``workers`` processes on this machine (concurrent.futures)."""

    def __init__(self, workers: int):
        if workers < 1:
            raise UsageError("--workers must be at least 1")
        self.workers, self.name = workers, f"{workers} local processes"
        self._pool = ProcessPoolExecutor(max_workers=workers, initializer=die_with_parent)

    def completed(self, fn: Task[R], items: Sequence[Any]) -> Iterator[tuple[int, R]]:
        futures = {self._pool.submit(fn, item): i for i, item in enumerate(items)}
        pending = set(futures)
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in sorted(done, key=futures.__getitem__):
                    yield futures[future], future.result()
        finally:
            for future in pending:
                future.cancel()

    def close(self) -> None:
        self._pool.shutdown(cancel_futures=True)


class DaskCluster(Executor):
    """The workers of a Dask distributed scheduler at ``address`` (``tcp://host:8786``).

    Start the workers with one thread each (``dask worker ADDRESS --nthreads 1``): a trial is
    pure Python and holds the interpreter lock, so threads of one worker would take turns."""

    def __init__(self, address: str, timeout_s: float = 10.0):
        try:
            from distributed import Client
        except ImportError:
            raise UsageError(CLUSTER_EXTRA) from None
        try:
            self._client = Client(address, timeout=timeout_s)
        except (OSError, TimeoutError, ValueError) as err:
            raise UsageError(f"--cluster {address}: cannot reach the scheduler ({err})") from None
        self.workers = max(1, sum(self._client.nthreads().values()))
        self.name = f"Dask cluster {address} ({self.workers} worker threads)"

    def completed(self, fn: Task[R], items: Sequence[Any]) -> Iterator[tuple[int, R]]:
        from distributed import as_completed

        run = uuid.uuid4().hex[:8]
        keys = [f"{getattr(fn, '__name__', 'task')}-{run}-{i}" for i in range(len(items))]
        futures = self._client.map(fn, items, key=keys, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for future in as_completed(futures):
                yield index[future.key], future.result()
        finally:
            self._client.cancel(futures)

    def close(self) -> None:
        self._client.close()


@contextlib.contextmanager
def local_cluster(workers: int = 2) -> Iterator[Any]:
    """A Dask ``LocalCluster`` of ``workers`` one-thread worker processes on this machine with
    :data:`CPU_BOUND_DASK`, its HTTP server on a free loopback port (``dashboard_address=None``
    would still bind the scheduler's to 8787, and warn on stderr when another cluster holds it),
    without memory monitoring and with its logs silenced: closing a LocalCluster can make a
    worker log "Failed to communicate with scheduler during heartbeat" with a traceback
    (dask/distributed#7105, open), and what matters to the caller arrives as an exception
    (the task's own, or ``KilledWorker``)."""
    import dask
    from distributed import LocalCluster

    with (
        dask.config.set(CPU_BOUND_DASK),  # the nannies hand this configuration to the workers
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address="127.0.0.1:0",
            memory_limit=0,
            silence_logs=logging.CRITICAL,
        ) as cluster,
    ):
        yield cluster


def make_executor(workers: int, cluster: str | None = None) -> Executor:
    """The Dask cluster at ``cluster`` when given, else ``workers`` local processes."""
    return DaskCluster(cluster) if cluster else LocalPool(workers)


def run_ordered(
    executor: Executor,
    fn: Task[R],
    items: Sequence[Any],
    on_done: OnDone = lambda done, total: None,
    receive: Callable[[R], Any] = lambda result: result,
) -> list[Any]:
    """``[receive(fn(item)) for item in items]`` on ``executor``; ``receive`` runs here as each
    result arrives (to write it out, say), then ``on_done(done, total)``."""
    results: list[Any] = [None] * len(items)
    counter = itertools.count(1)
    for index, result in executor.completed(fn, items):
        results[index] = receive(result)
        on_done(next(counter), len(items))
    return results
