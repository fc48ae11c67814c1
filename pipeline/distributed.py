"""Distributed sweeps on Dask: a local cluster (``--workers``) or a running scheduler.

Each case to compute is one task ``run_case(scene, params)``. Workers only compute and
return the Dataset; **the client writes every case file** (with
:func:`pipeline.cases.store_case`, atomically, as results arrive). Why: workers need no
access to, or shared filesystem with, the run folder (a cluster's nodes need not see it);
there is exactly one writer, so no two workers can race on a file; and a file exists only
once its result reached the client, so the resume rules are unchanged (finished cases are
skipped on restart, changed-spec or corrupted ones recomputed) and results never depend on
which worker ran a case. Each worker process has its own scene cache and cases run in no
guaranteed order, so scenes must not let results depend on the cache.

A worker that dies mid-case makes the scheduler run the case again on another worker
(Dask's ``distributed.scheduler.allowed-failures``, default 3, after which the case fails
with ``KilledWorker``). A case that raises is not retried (``retries=0``, since the
pipeline's cases are deterministic) and is reported with its id, parameters and error
while the other cases complete and are kept; :func:`pipeline.runner.run_sweep` then raises
:class:`pipeline.runner.SweepFailed` and writes no summary, as a summary with holes would
be mistaken for a complete one. Rerunning recomputes only the failed cases.
"""
from __future__ import annotations

import logging
import traceback as _traceback
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterator

import xarray as xr

from pipeline.cases import CaseFailure, run_case, stored_case, summary_part
from pipeline.spec import Spec, SweepPoint

if TYPE_CHECKING:  # pragma: no cover
    from distributed import Client

__all__ = ["sweep_on_client", "ClusterError", "dask_client", "CONNECT_TIMEOUT"]


def _one_line(text: str, limit: int = 500) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _failure(case: SweepPoint, future: Any) -> CaseFailure:
    """Describe why ``future`` (status not ``finished``) has no result."""
    from distributed import KilledWorker

    if future.status == "cancelled":
        return CaseFailure(case, "cancelled (the task was cancelled or the connection to "
                                 "the scheduler was lost)")
    try:
        exc = future.exception()
        tb = future.traceback()
    except Exception as e:  # the error itself could not be fetched
        return CaseFailure(case, _one_line(f"{type(e).__name__}: {e}"))
    if isinstance(exc, KilledWorker):
        return CaseFailure(case, f"KilledWorker: every worker that ran it died "
                                 f"({exc.allowed_failures + 1} attempts, the scheduler's "
                                 "distributed.scheduler.allowed-failures + 1); see the "
                                 "worker logs")
    where = ""
    try:
        frames = _traceback.extract_tb(tb) if tb is not None else []
        if frames:
            f = frames[-1]
            where = f"{Path(f.filename).name}:{f.lineno} in {f.name}"
    except Exception:  # pragma: no cover - a traceback that cannot be read
        pass
    return CaseFailure(case, _one_line(f"{type(exc).__name__}: {exc}"), where)


def sweep_on_client(client: "Client", spec: Spec, cases: list[SweepPoint], out_dir: Path,
                     parts: dict[tuple[int, ...], xr.Dataset], computed: list[str],
                     reused: list[str], report: Callable[..., None],
                     note: Callable[[str], None], retries: int,
                     store: Callable[[xr.Dataset, SweepPoint], xr.Dataset]) -> list[CaseFailure]:
    """Reuse stored cases, compute the others as Dask tasks and store each result here
    with ``store(ds, case)`` (which appends to ``computed`` as each file is written, so an
    interrupt knows what is kept).

    Fills ``parts``, ``computed`` (in case order at the end) and ``reused``; returns the
    failed cases (case order).
    """
    from distributed import as_completed

    scene = spec.scene_obj
    done = 0

    def advance(case: SweepPoint, kind: str) -> None:
        nonlocal done
        done += 1
        report(kind, done, case)

    todo: list[SweepPoint] = []
    for case in cases:
        ds = stored_case(out_dir, case, scene, note)
        if ds is None:
            todo.append(case)
        else:
            reused.append(case.id)
            parts[case.index] = summary_part(ds, scene)
            advance(case, "reused")
    if not todo:
        return []

    # Keys unique per sweep: two clients on one scheduler never share a task, and the
    # dashboard groups the tasks as "run_case".
    token = uuid.uuid4().hex[:8]
    pending = {}
    failures: list[CaseFailure] = []
    try:
        for case in todo:
            pending[client.submit(run_case, spec.scene, case.params, pure=False,
                                  retries=retries, key=f"run_case-{case.id}-{token}")] = case
            report("submitted", done, case)
        completed = as_completed(list(pending), loop=client.loop)
        for future in completed:
            if future.status in ("lost", "pending"):
                # Its result was lost with a worker that died before we fetched it: the
                # scheduler computes it again since we still hold the future; wait again.
                completed.add(future)
                continue
            case = pending.pop(future)
            failure = None
            if future.status == "finished":
                try:
                    ds = future.result()
                except Exception as e:  # e.g. the result cannot be deserialised here
                    failure = CaseFailure(case, _one_line(f"{type(e).__name__}: {e}"))
            else:
                failure = _failure(case, future)
            future.release()  # free the worker's copy now
            if failure is None:
                stored = store(ds, case)
                parts[case.index] = summary_part(stored, scene)
                del ds
                advance(case, "computed")
            else:
                failures.append(failure)
                note(f"case failed: {failure.describe()}")
                advance(case, "failed")
    finally:
        if pending:  # interrupted: do not leave our tasks running on a shared cluster
            client.cancel(list(pending))
    rank = {c.id: i for i, c in enumerate(cases)}
    computed.sort(key=rank.__getitem__)
    return sorted(failures, key=lambda f: rank[f.case.id])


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
            f"({_one_line(f'{type(e).__name__}: {e}', 300)}). Give the address printed by "
            "`dask scheduler` (e.g. tcp://HOST:8786) and check that it is running and "
            "reachable from here.") from None


@contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None, *,
                timeout: float | None = None,
                log: Callable[[str], None] | None = None) -> Iterator["Client"]:
    """A :class:`distributed.Client` for :func:`run_sweep`, closed (with its cluster) on exit.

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
                               f"{_one_line(f'{type(e).__name__}: {e}', 300)}") from None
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
                               f"processes: {_one_line(f'{type(e).__name__}: {e}', 300)}"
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
