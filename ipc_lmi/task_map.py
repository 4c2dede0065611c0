"""
Where independent tasks run: this process, local processes or a Dask cluster. No ROS.

One mapping for every study that splits into tasks fixed in advance (the sweep's chunks, the
boundary checks' chunks, the spec design's candidates): ``map_chunks`` runs
``function(*task)`` for each task and returns the results in the order of the tasks, so a
result cannot depend on where or in which order the tasks ran, only on the tasks. The caller
keeps every task self-contained (its own random stream, simulator and solver), so 1 worker,
K local processes and a Dask cluster give the same bits (on machines with the same numpy and
CPU kind; design notes section 5).
"""
from __future__ import annotations

from concurrent.futures import as_completed, Future, ProcessPoolExecutor
from typing import Any, Callable, Iterator, Sequence, TypeVar

from ipc_lmi.errors import ConfigError

T = TypeVar('T')


def _gather(futures: dict[Any, int], done: Iterator[Any], progress: Callable[[T], None]
            ) -> dict[int, T]:
    results: dict[int, T] = {}
    for future in done:
        results[futures[future]] = future.result()
        progress(results[futures[future]])
    return results


def map_chunks(function: Callable[..., T], tasks: Sequence[tuple[Any, ...]], *,
               workers: int = 1, client: Any = None,
               progress: Callable[[T], None] = lambda result: None) -> list[T]:
    """
    Return ``[function(*task) for task in tasks]``, run where asked, in the order of ``tasks``.

    ``client`` (a ``distributed.Client``) maps the tasks on its cluster; otherwise ``workers``
    local processes (1: this process). ``function`` and the tasks must pickle for anything but
    this process. ``progress`` gets each result as it arrives.
    """
    if client is not None:
        from distributed import as_completed as dask_completed
        futures = {client.submit(function, *task, pure=False): i for i, task in enumerate(tasks)}
        results = _gather(futures, dask_completed(futures), progress)
    elif workers <= 1 or len(tasks) <= 1:
        results = {}
        for i, task in enumerate(tasks):
            results[i] = function(*task)
            progress(results[i])
    else:
        with ProcessPoolExecutor(max_workers=min(workers, len(tasks))) as pool:
            submitted: dict[Future[T], int] = {
                pool.submit(function, *task): i for i, task in enumerate(tasks)}
            results = _gather(submitted, as_completed(submitted), progress)
    return [results[i] for i in range(len(tasks))]


def dask_client(address: str) -> Any:
    """Return a ``distributed.Client`` of the scheduler at ``address`` (ConfigError if none)."""
    try:
        from distributed import Client
    except ImportError as err:
        raise ConfigError('a Dask scheduler needs Dask distributed (pip install -r '
                          'requirements.txt)') from err
    try:
        return Client(address, timeout=30)
    except (OSError, TimeoutError, ValueError) as err:
        raise ConfigError(f'cannot reach the Dask scheduler {address}: {err}') from err
