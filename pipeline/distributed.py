"""Dask clusters for distributed sweeps: a local cluster (``--workers``) or a running scheduler.

:func:`dask_client` starts or reaches the cluster and closes it on exit; what runs on it is
the :class:`pipeline.executors.DaskExecutor` (one task per case, results back to this
process, which writes every case file).
"""
from __future__ import annotations

import logging
from contextlib import contextmanager
from typing import TYPE_CHECKING, Callable, Iterator

if TYPE_CHECKING:  # pragma: no cover
    from distributed import Client

__all__ = ["ClusterError", "dask_client", "CONNECT_TIMEOUT", "one_line"]


def one_line(text: str, limit: int = 500) -> str:
    """``text`` on one line (whitespace runs collapsed), at most ``limit`` characters."""
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


CONNECT_TIMEOUT = 10.0
"""Seconds :func:`dask_client` tries to reach a scheduler before giving up."""


class ClusterError(Exception):
    """A Dask cluster cannot be started or its scheduler cannot be reached."""


def _probe_scheduler(address: str, timeout: float) -> None:
    """Open and close one connection to ``address`` (raises :class:`ClusterError`).

    Done before creating the :class:`distributed.Client`, whose failed construction
    leaves an object that prints a traceback when garbage-collected.
    """
    import asyncio

    from distributed.comm import connect

    async def probe() -> None:
        comm = await connect(address, timeout=timeout)
        await comm.close()

    try:
        asyncio.run(probe())
    except ValueError as e:  # unparsable address
        raise ClusterError(f"invalid Dask scheduler address {address!r} ({e}); give the "
                           "address printed by `dask scheduler`, e.g. tcp://HOST:8786"
                           ) from None
    except Exception as e:
        raise ClusterError(
            f"cannot reach the Dask scheduler at {address!r} within {timeout:g} s "
            f"({one_line(f'{type(e).__name__}: {e}', 300)}). Give the address printed by "
            "`dask scheduler` (e.g. tcp://HOST:8786) and check that it is running and "
            "reachable from here.") from None


@contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None, *,
                timeout: float | None = None,
                log: Callable[[str], None] | None = None) -> Iterator["Client"]:
    """A :class:`distributed.Client` for :func:`pipeline.runner.run_sweep`, closed (with its
    cluster) on exit.

    Exactly one of:

    * ``workers=K``: a :class:`distributed.LocalCluster` of K worker processes with one
      thread each (they inherit this process's environment, so ``MMX_EXTRA_SCENES``
      applies to them), each computing on one thread: their environment sets one mmx
      thread (``MMX_WORKERS=1``) and one BLAS / OpenMP thread per process;
    * ``scheduler=ADDRESS``: a running scheduler (``dask scheduler`` + ``dask worker``,
      dask-jobqueue, ...). Its workers must have mmx installed (``pip install``) and the
      same ``MMX_EXTRA_SCENES`` as this process. Inside a Dask worker mmx uses one thread
      per task unless the worker's environment sets ``MMX_WORKERS``.

    Raises :class:`ClusterError` if the cluster cannot be started or the scheduler is not
    reachable within ``timeout`` seconds (default :data:`CONNECT_TIMEOUT`), ValueError
    for bad arguments.
    """
    if (workers is None) == (scheduler is None):
        raise ValueError("give exactly one of workers= and scheduler=")
    if workers is not None and workers < 1:
        raise ValueError(f"workers must be >= 1, not {workers}")
    from distributed import Client, LocalCluster

    timeout = CONNECT_TIMEOUT if timeout is None else float(timeout)
    cluster = None
    if scheduler is not None:
        _probe_scheduler(scheduler, timeout)
        try:
            client = Client(scheduler, timeout=timeout, set_as_default=False)
        except Exception as e:
            raise ClusterError(f"cannot connect to the Dask scheduler at {scheduler!r}: "
                               f"{one_line(f'{type(e).__name__}: {e}', 300)}") from None
        if log:
            n = len(client.nthreads())
            log(f"connected to the Dask scheduler at {scheduler} ({n} worker"
                f"{'' if n == 1 else 's'}"
                f"{'; cases wait until workers join' if n == 0 else ''})")
    else:
        try:
            # silence_logs: the workers' own error logs would repeat, with tracebacks,
            # what run_sweep reports per failed case
            # one thread per worker process, and inside it one mmx thread and one BLAS
            # thread: the worker processes are the pool that owns the cores (mmsph_core.threads)
            one = {"MMX_WORKERS": "1", "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
            cluster = LocalCluster(n_workers=workers, processes=True, threads_per_worker=1,
                                   dashboard_address=None, silence_logs=logging.CRITICAL, env=one)
            client = Client(cluster, set_as_default=False)
        except Exception as e:
            if cluster is not None:
                cluster.close()
            raise ClusterError(f"cannot start a local Dask cluster of {workers} worker "
                               f"processes: {one_line(f'{type(e).__name__}: {e}', 300)}"
                               ) from None
        if log:
            log(f"started a local Dask cluster: {workers} worker process"
                f"{'' if workers == 1 else 'es'}, 1 thread each")
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
