"""Dask connections: every dask.distributed Client capilla makes comes from `dask_client`.
Importing this module costs nothing: dask loads inside the functions."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator

from plugin.errors import UsageError

CONNECT_TIMEOUT_S = 5.0  # an unreachable scheduler is an error after this long


@contextlib.contextmanager
def dask_client(scheduler: str | None, workers: int = 1) -> Iterator[object]:
    """A Client of the scheduler at `scheduler`, or, when that is None, of a LocalCluster of
    `workers` processes with one thread each (each task uses its own threads). An address where
    no scheduler answers within CONNECT_TIMEOUT_S is a UsageError (exit 2)."""
    from dask.distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, ValueError, TimeoutError) as e:
            raise UsageError(
                f"--scheduler {scheduler}: no Dask scheduler reachable there ({e})"
            ) from None
        try:
            yield client
        finally:
            client.close()
        return
    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,  # not the nannies' notes on slow worker shutdowns
        ) as local,
        Client(local) as client,
    ):
        yield client


def finished(futures) -> Iterator[tuple[object, object]]:
    """(future, result) as each future finishes; the first failure raises its exception."""
    from dask.distributed import as_completed

    for fut in as_completed(list(futures)):
        yield fut, fut.result()
