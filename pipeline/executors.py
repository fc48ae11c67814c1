"""Executors: compute the points of a sweep and yield ``(point, result)`` as each finishes.

An executor knows nothing of the run folder, the summary or progress reports. Its
``run(scene, points)`` reads the points to compute from an iterable, lazily, and yields,
in completion order, each point with its result: the case's :class:`xarray.Dataset`
(:func:`pipeline.cases.run_case`) or a :class:`pipeline.cases.CaseFailure`.
:func:`pipeline.runner.run_sweep` does everything else: it decides which points need
computing (reusing stored cases), stores every case file, reports progress and writes
the summary. ``started`` names, as a :class:`pipeline.runner.SweepEvent` kind, what
handing a point to the executor means.

* :class:`SerialExecutor` (``started = "running"``): one point at a time in this
  process, in the order given, so that consecutive cases share the scene's cache (the
  executor's own, :attr:`SerialExecutor.caches`); it
  takes the next point only when the previous one is done. Each case runs in a worker
  thread (in a copy of the caller's context, so that a :func:`pipeline.progress.listening`
  around the sweep hears the scene's reports) while the calling (main) thread waits in short timed waits, so Ctrl-C
  (KeyboardInterrupt) is seen within a fraction of a second even while a case is inside
  a long native call that releases the GIL (numpy, LAPACK, numba), which would not see
  the interrupt until it returns. The worker thread only computes. A case that raises
  stops the sweep with its own exception and traceback. On an interrupt while the case
  is still busy, :class:`Abandoned` (a KeyboardInterrupt) carries its thread: it is left
  to the process's exit, and the scene's cache is dropped so that a later case does not
  share it with that thread.
* :class:`DaskExecutor` (``started = "submitted"``): every point is one Dask task
  (:func:`pipeline.worker.run_on_worker`: ``run_case(scene, params)`` with the worker's
  scene cache), submitted as it is handed over; the workers only compute
  and return the Dataset, so they need no access to, or shared filesystem with, the run
  folder, there is exactly one writer (the caller), and a file exists only once its
  result reached the client, so the resume rules are the serial ones and results never
  depend on which worker ran a case. Each worker process keeps its own scene caches (a
  :class:`pipeline.worker.SceneCaches` plugin) and cases run in no guaranteed order, so
  scenes must not let results depend on the cache.
  A worker that dies mid-case makes the scheduler run the case again on another worker
  (Dask's ``distributed.scheduler.allowed-failures``, default 3, after which the case
  fails with ``KilledWorker``). A case that raises is not retried (``retries=0``: the
  pipeline's cases are deterministic) and comes back as a :class:`CaseFailure` with its
  error and where it was raised, while the other cases go on. Tasks not finished when
  the executor is closed (an interrupt) are cancelled, so none is left running on a
  shared cluster.
"""
from __future__ import annotations

import contextvars
import signal
import threading
import traceback as _traceback
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Iterator, Union

import xarray as xr

from pipeline.cases import CaseFailure, run_case
from pipeline.distributed import one_line
from pipeline.points import SweepPoint

if TYPE_CHECKING:  # pragma: no cover
    from distributed import Client

__all__ = ["Result", "SerialExecutor", "DaskExecutor", "Abandoned", "POLL", "CtrlC"]

Result = Union[xr.Dataset, CaseFailure]
"""What an executor yields with each point: the case's Dataset, or why there is none."""


# ----------------------------------------------------------------------------- Ctrl-C
class CtrlC:
    """How a sweep takes Ctrl-C (SIGINT) in the main thread: never lost, never inside a file.

    Python raises KeyboardInterrupt wherever the main thread happens to be, and two places
    lose it: a finalizer or a callback from C code, where Python discards the exception
    (the sweep ran on to its end), and a library in the middle of its own locking (xarray's
    netCDF writes and reads: a lock left held that the write's cleanup then waited for, so
    the sweep hung). While :meth:`active`, a SIGINT is first recorded; outside
    :meth:`deferred` blocks it then raises KeyboardInterrupt at once, as before (a wait
    for a case ends within :data:`POLL`); inside one (the file I/O) it is raised when the
    block ends; and :meth:`check` raises it again if it was discarded. In another thread
    than the main one, or when SIGINT has a handler of someone else's, nothing changes.
    """

    def __init__(self) -> None:
        self.requested = False
        self._depth = 0

    @contextmanager
    def active(self) -> Iterator["CtrlC"]:
        """Take SIGINT for the block (main thread, default handler only)."""
        mine = (threading.current_thread() is threading.main_thread()
                and signal.getsignal(signal.SIGINT) is signal.default_int_handler)
        previous = signal.signal(signal.SIGINT, self._handler) if mine else None
        try:
            yield self
        finally:
            if mine:
                signal.signal(signal.SIGINT, previous)

    def _handler(self, signum, frame) -> None:
        self.requested = True
        if self._depth == 0:
            raise KeyboardInterrupt

    @contextmanager
    def deferred(self, then_check: bool = True) -> Iterator[None]:
        """A block that a SIGINT does not interrupt; it is raised when the block ends
        (unless ``then_check`` is false: the block finished the sweep's work)."""
        self._depth += 1
        try:
            yield
        finally:
            self._depth -= 1
        if then_check:
            self.check()

    def check(self) -> None:
        """Raise KeyboardInterrupt if a SIGINT came (and was not raised, or was discarded)."""
        if self.requested and self._depth == 0:
            raise KeyboardInterrupt


# ----------------------------------------------------------------------------- serial
POLL = 0.1
"""Seconds between checks for KeyboardInterrupt while a case runs in its thread."""


class Abandoned(KeyboardInterrupt):
    """KeyboardInterrupt while a case was still busy; ``thread`` is its worker thread (a
    daemon inside the scene's code that never writes a file)."""

    def __init__(self, thread: threading.Thread):
        super().__init__()
        self.thread = thread


def _run_in_thread(scene_name: str, point: SweepPoint, caches: dict[str, dict]) -> xr.Dataset:
    """``run_case(scene_name, point.params, caches[scene_name])`` in a daemon thread; this
    thread waits in short timed waits so that KeyboardInterrupt reaches it at once (then
    :class:`Abandoned` if the case is still busy, its scene's cache dropped from ``caches``:
    the abandoned thread may still be using it)."""
    box: dict[str, Any] = {}
    finished = threading.Event()
    # the case runs in this thread's context: what listens here (pipeline.progress) hears
    # the scene's reports from the worker thread too
    context = contextvars.copy_context()

    def work() -> None:
        try:
            box["result"] = run_case(scene_name, point.params, caches.setdefault(scene_name, {}))
        except BaseException as e:  # noqa: BLE001 - handed to the waiting thread
            box["error"] = e
        finally:
            finished.set()

    worker = threading.Thread(target=context.run, args=(work,), name=f"mmx-case-{point.id}",
                              daemon=True)
    worker.start()
    try:
        while not finished.wait(POLL):
            pass
    except KeyboardInterrupt:
        if worker.is_alive():
            caches.pop(scene_name, None)
            raise Abandoned(worker) from None
        raise
    if "error" in box:
        raise box["error"]
    return box["result"]


class SerialExecutor:
    """Every point in this process, one at a time, in the order given (see the module).

    Attributes:
        caches: the scene caches of its cases, one dict per scene (consecutive cases share
            what a scene keeps there; a new executor starts empty).
    """

    started = "running"

    def __init__(self):
        self.caches: dict[str, dict] = {}

    def run(self, scene_name: str, points: Iterable[SweepPoint]
            ) -> Iterator[tuple[SweepPoint, Result]]:
        for point in points:
            yield point, _run_in_thread(scene_name, point, self.caches)


# ----------------------------------------------------------------------------- Dask
def _failure(point: SweepPoint, future: Any) -> CaseFailure:
    """Describe why ``future`` (status not ``finished``) has no result."""
    from distributed import KilledWorker

    if future.status == "cancelled":
        return CaseFailure(point, "cancelled (the task was cancelled or the connection to "
                                  "the scheduler was lost)")
    try:
        exc = future.exception()
        tb = future.traceback()
    except Exception as e:  # the error itself could not be fetched
        return CaseFailure(point, one_line(f"{type(e).__name__}: {e}"))
    if isinstance(exc, KilledWorker):
        return CaseFailure(point, f"KilledWorker: every worker that ran it died "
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
    return CaseFailure(point, one_line(f"{type(exc).__name__}: {exc}"), where)


class DaskExecutor:
    """Every point as one task on a Dask cluster (see the module).

    Attributes:
        client: a :class:`distributed.Client` (e.g. from :func:`pipeline.distributed.dask_client`).
        retries: passed to ``Client.submit``: re-runs after an exception (a worker dying
            is handled by the scheduler's ``allowed-failures`` regardless).
    """

    started = "submitted"

    def __init__(self, client: "Client", retries: int = 0):
        self.client = client
        self.retries = retries

    def run(self, scene_name: str, points: Iterable[SweepPoint]
            ) -> Iterator[tuple[SweepPoint, Result]]:
        from distributed import as_completed

        from pipeline.worker import SceneCaches, run_on_worker

        self.client.register_plugin(SceneCaches())  # each worker's scene caches (idempotent by name)
        # Keys unique per sweep: two clients on one scheduler never share a task, and the
        # dashboard groups the tasks as "run_case".
        token = uuid.uuid4().hex[:8]
        pending: dict[Any, SweepPoint] = {}
        try:
            for point in points:
                future = self.client.submit(run_on_worker, scene_name, point.params, pure=False,
                                            retries=self.retries,
                                            key=f"run_case-{point.id}-{token}")
                pending[future] = point
            if not pending:
                return
            completed = as_completed(list(pending), loop=self.client.loop)
            for future in completed:
                if future.status in ("lost", "pending"):
                    # Its result was lost with a worker that died before we fetched it: the
                    # scheduler computes it again since we still hold the future; wait again.
                    completed.add(future)
                    continue
                point = pending.pop(future)
                result: Result
                if future.status == "finished":
                    try:
                        result = future.result()
                    except Exception as e:  # e.g. the result cannot be deserialised here
                        result = CaseFailure(point, one_line(f"{type(e).__name__}: {e}"))
                else:
                    result = _failure(point, future)
                future.release()  # free the worker's copy now
                yield point, result
                del result
        finally:
            if pending:  # interrupted: do not leave our tasks running on a shared cluster
                self.client.cancel(list(pending))
