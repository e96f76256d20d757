"""Where the points of a sweep or an atlas run: local worker processes or a Dask cluster.

``run_points`` calls ``fn(*args)`` for every argument tuple and yields
``(index, result)`` as each finishes, whatever runs them:

- no cluster: a pool of ``jobs`` local worker processes;
- ``local`` or ``local:N``: an in-process Dask ``LocalCluster`` of N worker
  processes (default ``jobs``), one thread each, started for the call and stopped after;
- any other text: the address of a running Dask scheduler (``tcp://host:8786``).

Every point is a pure function of its arguments, so where it ran never changes
its result; the callers sort the results before writing them (docs/scale.md).
Dask workers started here are not daemonic, so a point may start child
processes (a distributed-mode run starts one per robot).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import ExitStack
from typing import Any, TypeVar

from deploy.children import die_with_parent

T = TypeVar("T")

CONNECT_TIMEOUT_S = 5.0
INSTALL_HINT = "pip install 'attractor-formations[cluster]'"


class ClusterError(RuntimeError):
    """A --cluster value that names no usable cluster; the message says which and what to do."""


class PointError(RuntimeError):
    """Point ``index`` of a run_points call raised (the cause is chained)."""

    def __init__(self, index: int, error: BaseException) -> None:
        super().__init__(f"point {index} raised {error!r}")
        self.index = index


def parse_local(cluster: str) -> int | None:
    """The worker count of ``local[:N]`` (0: the default), or None for a scheduler address."""
    name, _, count = cluster.partition(":")
    if name != "local":
        return None
    if not count:
        return 0
    if not count.isdigit() or not 1 <= int(count) <= 256:
        raise ClusterError(f"--cluster {cluster}: the worker count after 'local:' must be 1 to 256")
    return int(count)


def _client(cluster: str, jobs: int, stack: ExitStack) -> Any:
    """A Dask client of a local cluster started in ``stack``, or of the scheduler at ``cluster``."""
    try:
        import dask
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise ClusterError(f"--cluster {cluster}: Dask distributed is not installed: {INSTALL_HINT}") from None
    workers = parse_local(cluster)
    if workers is None:
        try:
            return stack.enter_context(Client(cluster, timeout=CONNECT_TIMEOUT_S))
        except (OSError, TimeoutError, ValueError) as error:
            raise ClusterError(
                f"--cluster {cluster}: no Dask scheduler answers there within {CONNECT_TIMEOUT_S:g} s ({error}); "
                "give a scheduler's address (tcp://host:8786) or local[:N]"
            ) from None
    # a non-daemonic worker may start processes (multiprocessing refuses that in a daemonic one)
    stack.enter_context(dask.config.set({"distributed.worker.daemon": False}))
    local = stack.enter_context(
        LocalCluster(
            n_workers=workers or jobs, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=40
        )
    )
    return stack.enter_context(Client(local))


def run_points(
    fn: Callable[..., T], calls: Sequence[tuple[Any, ...]], cluster: str | None = None, jobs: int | None = None
) -> Iterator[tuple[int, T]]:
    """(index into ``calls``, ``fn(*calls[index])``) as each call finishes; a call that raises
    raises PointError with its index."""
    jobs = jobs or os.cpu_count() or 1
    with ExitStack() as stack:
        if cluster is None:
            # workers die with this process (PR_SET_PDEATHSIG) and are out of the terminal's
            # process group: a Ctrl-C or SIGTERM stops the command, and with it every worker
            pool = ProcessPoolExecutor(max_workers=jobs, initializer=die_with_parent)
            try:
                futures = {pool.submit(fn, *args): k for k, args in enumerate(calls)}
                for future in as_completed(futures):
                    yield futures[future], _result(future.result, futures[future])
            except BaseException:
                pool.shutdown(wait=False, cancel_futures=True)
                raise
            pool.shutdown()
            return
        from dask.distributed import as_completed as dask_completed

        client = _client(cluster, jobs, stack)
        tasks = {client.submit(fn, *args, pure=False): k for k, args in enumerate(calls)}
        for task in dask_completed(list(tasks)):
            yield tasks[task], _result(task.result, tasks[task])


def _result(get: Callable[[], T], index: int) -> T:
    try:
        return get()
    except Exception as error:
        raise PointError(index, error) from error
