"""Run a sweep: order the cases, reuse or compute each one, assemble ``summary.nc``.

:func:`run_case` is the unit of work: a top-level, picklable function of plain data
(scene name, parameter dict) returning an :class:`xarray.Dataset`, so cases are shipped to
Dask workers unchanged.

Two execution paths share the reuse rules and the summary assembly:

* serial (default, ``client=None``): every case runs in this process, in
  :func:`order_cases` order, so consecutive cases share the scene ``cache``;
* distributed (``client=`` a :class:`distributed.Client`, see :func:`dask_client`): each
  case to compute is one task ``run_case(scene, params)``. Workers only compute and
  return the Dataset; **this process (the client) writes every case file**, atomically
  with :func:`pipeline.store.write_atomic`, as results arrive. Why: workers need no
  access to, or shared filesystem with, the run folder (a cluster's nodes need not see
  it); there is exactly one writer, so no two workers can race on a file; and a file
  exists only once its result reached the client, so the resume rules are unchanged
  (finished cases are skipped on restart, changed-spec or corrupted ones recomputed) and
  results never depend on which worker ran a case. Each worker process has its own
  scene ``cache`` (the module-level ``_CACHES`` of that process) and cases run in no
  guaranteed order, so scenes must not let results depend on the cache.

  A worker that dies mid-case makes the scheduler run the case again on another worker
  (Dask's ``distributed.scheduler.allowed-failures``, default 3, after which the case
  fails with ``KilledWorker``). A case that raises is not retried (``retries=0``, since
  the pipeline's cases are deterministic) and is reported with its id, parameters and
  error while the other cases complete and are kept; :class:`SweepFailed` is raised at
  the end and no summary is written, as a summary with holes would be mistaken for a
  complete one. Rerunning recomputes only the failed cases.
"""
from __future__ import annotations

import json
import logging
import traceback as _traceback
import uuid
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterator

import numpy as np
import xarray as xr

from pipeline.provenance import git_commit, mmx_version, utc_now
from pipeline.scene import Scene
from pipeline.scenes import SCENES
from pipeline.spec import Case, Spec, drop_unavailable
from pipeline.store import (case_attrs, case_path, ensure_writable, read_case,
                            remove_stale_tmp, write_atomic)

if TYPE_CHECKING:  # pragma: no cover
    from distributed import Client

__all__ = ["SceneError", "run_case", "order_cases", "summary_part", "assemble_summary",
           "run_sweep", "SweepResult", "default_out", "CaseFailure", "SweepFailed",
           "ClusterError", "dask_client", "CONNECT_TIMEOUT"]

_CACHES: dict[str, dict] = {}


class SceneError(RuntimeError):
    """A scene returned something the pipeline cannot store (a bug in the scene)."""


def run_case(scene_name: str, case: dict[str, Any]) -> xr.Dataset:
    """Compute one case: ``SCENES[scene_name].run(case, cache)`` plus metadata.

    The result carries CF ``units``/``long_name`` on every variable (from the scene's
    table or :data:`pipeline.variables.VARIABLES`) and the case attributes
    (:func:`pipeline.store.case_attrs`) identifying it. ``cache`` is a per-process dict
    per scene.
    """
    if scene_name not in SCENES:
        raise SceneError(f"scene {scene_name!r} is not registered in this process "
                         f"(registered: {', '.join(sorted(SCENES)) or 'none'}); a Dask "
                         "worker needs mmx installed and the same MMX_EXTRA_SCENES as the "
                         "client")
    scene = SCENES[scene_name]
    params = dict(case)
    ds = scene.run(dict(params), _CACHES.setdefault(scene_name, {}))
    if not isinstance(ds, xr.Dataset):
        raise SceneError(f"scene {scene_name!r}: run() returned {type(ds).__name__}, "
                         "not an xarray.Dataset")
    clash = [d for d in [*ds.dims, *ds.variables] if d in scene.params]
    if clash:
        raise SceneError(f"scene {scene_name!r}: result uses parameter name(s) "
                         f"{sorted(set(map(str, clash)))} as dims/variables")
    ds = ds.copy()
    for name, var in ds.variables.items():
        meta = scene.meta(str(name))
        if meta is None:
            if name in ds.data_vars:
                raise SceneError(
                    f"scene {scene_name!r}: variable {name!r} has no metadata; declare "
                    "it in the scene's `variables` or in pipeline.variables.VARIABLES")
            continue
        var.attrs.setdefault("units", meta.units)
        var.attrs.setdefault("long_name", meta.long_name)
    # the scene's own attributes (e.g. a blow-up diagnostic) stay; the identifying ones win
    ds.attrs = {**ds.attrs, **case_attrs(scene_name, params, scene.version)}
    return ds


def order_cases(spec: Spec, cases: list[Case]) -> list[Case]:
    """Stable order in which cases with equal swept ``share_keys`` values are consecutive."""
    keys = [k for k in spec.scene_obj.share_keys if k in spec.sweep]
    pos = {k: spec.dims.index(k) for k in keys}
    return sorted(cases, key=lambda c: tuple(c.index[pos[k]] for k in keys))


def summary_part(ds: xr.Dataset, scene: Scene) -> xr.Dataset:
    """The variables of a case result that go into the summary: those whose dims are a
    subset of ``scene.summary_dims`` (scalars always)."""
    allowed = set(scene.summary_dims)
    keep = [v for v in ds.data_vars if set(ds[v].dims) <= allowed]
    part = ds[keep]
    drop = [c for c in part.coords if not set(part[c].dims) <= allowed]
    part = part.drop_vars(drop).drop_encoding()
    part.attrs = {}
    return part


def _coord_attrs(scene: Scene, key: str) -> dict[str, str]:
    p = scene.params[key]
    attrs = {"long_name": p.doc or key}
    if p.units:
        attrs["units"] = p.units
    return attrs


def _json_attr(obj: Any) -> str:
    return json.dumps(obj, sort_keys=False)


def assemble_summary(spec: Spec, parts: dict[tuple[int, ...], xr.Dataset]) -> xr.Dataset:
    """Combine per-case summary parts into one Dataset, one dimension per swept key in
    spec order, so ``ds.sel(method="mado", n=80)`` works."""
    scene = spec.scene_obj
    keys = list(spec.dims)
    if not keys:
        ds = parts[()]
    else:
        def nest(prefix: tuple[int, ...]) -> Any:
            depth = len(prefix)
            if depth == len(keys):
                part = parts[prefix]
                return part.expand_dims({k: [spec.sweep[k][i]] for k, i in zip(keys, prefix)})
            return [nest(prefix + (i,)) for i in range(len(spec.sweep[keys[depth]]))]

        ds = xr.combine_nested(nest(()), concat_dim=keys, data_vars="all", coords="different",
                               compat="equals", join="outer", combine_attrs="drop_conflicts")
        ds = ds.transpose(*keys, ...)
        for k in keys:
            ds[k].attrs = _coord_attrs(scene, k)
    ds.attrs = {
        "title": spec.name,
        "description": spec.description,
        "scene": spec.scene,
        "scene_version": str(scene.version),
        "conventions": scene.conventions,
        "spec": spec.text,
        "spec_path": str(Path(spec.path).resolve()) if spec.path else "",
        "spec_sha256": spec.sha256,
        "swept_keys": _json_attr(keys),
        "fixed_params": _json_attr(spec.fixed),
        "n_cases": np.int64(spec.n_cases),
        "mmx_version": mmx_version(),
        "git_commit": git_commit(),
        "date": utc_now(),
    }
    return ds


def default_out(spec: Spec) -> Path:
    """Default run folder ``results/runs/<name>/`` (relative to the working directory)."""
    return Path("results") / "runs" / spec.name


@dataclass
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes:
        summary: the assembled summary (as written to ``summary_path``).
        out_dir, summary_path: where it was written.
        computed, reused: case ids computed in this call / taken from existing files.
        messages: notes such as recomputed corrupted files.
    """

    summary: xr.Dataset
    out_dir: Path
    summary_path: Path
    computed: list[str] = field(default_factory=list)
    reused: list[str] = field(default_factory=list)
    messages: list[str] = field(default_factory=list)


@dataclass
class CaseFailure:
    """A case of a distributed sweep that produced no result.

    Attributes:
        case: the case.
        error: ``"ExceptionType: message"`` (one line).
        where: innermost frame of the worker's traceback (``file:line in function``), if known.
    """

    case: Case
    error: str
    where: str = ""

    def describe(self) -> str:
        loc = f" (at {self.where})" if self.where else ""
        return f"case {self.case.id} ({self.case.label()}): {self.error}{loc}"


class SweepFailed(Exception):
    """Some cases of a distributed sweep failed; the others were stored, no summary written.

    Attributes: ``out_dir``, ``failures`` (:class:`CaseFailure`, in case order),
    ``computed``, ``reused`` (case ids), ``messages`` (as in :class:`SweepResult`).
    """

    def __init__(self, out_dir: Path, failures: list[CaseFailure], computed: list[str],
                 reused: list[str], messages: list[str]):
        self.out_dir = Path(out_dir)
        self.failures = failures
        self.computed = computed
        self.reused = reused
        self.messages = messages
        summary = self.out_dir / "summary.nc"
        total = len(failures) + len(computed) + len(reused)
        old = (f"; the existing {summary} is from an earlier run and was left unchanged"
               if summary.exists() else "")
        head = (f"{len(failures)} of {total} cases failed, so {summary} was not written "
                f"(a summary with missing cases is never written){old}. The "
                f"{len(computed) + len(reused)} good cases ({len(computed)} computed, "
                f"{len(reused)} reused) are stored in {self.out_dir / 'cases'}; running the "
                "sweep again recomputes only the failed cases. Failed cases:")
        super().__init__("\n".join([head, *("  " + f.describe() for f in failures)]))


ProgressFn = Callable[[int, int, Case, bool], None]
"""``progress(done, total, case, reused)``; called once with ``done=0`` before the first case."""


def _store_case(ds: xr.Dataset, path: Path, case: Case, scene: Scene) -> xr.Dataset:
    """Write a computed case atomically and read it back (the summary is built from files)."""
    write_atomic(ds, path)
    got = read_case(path, case, scene.version)
    if got.dataset is None:  # pragma: no cover - the file was just written
        raise SceneError(f"cannot read back {path}: {got.reason}")
    return got.dataset


def run_sweep(spec: Spec, out: str | Path | None = None, *,
              progress: ProgressFn | None = None,
              log: Callable[[str], None] | None = None,
              client: "Client | None" = None,
              retries: int = 0) -> SweepResult:
    """Run every case of ``spec`` not already stored under ``out`` and write the summary.

    Each finished case is written atomically to ``out/cases/<case_id>.nc`` so an
    interrupted sweep resumes where it stopped; stored cases are reused only if their
    recorded parameters and scene version match (else, or if unreadable, recomputed with
    a message). The summary is always assembled from the stored case files, so a resumed
    sweep gives the same summary as an uninterrupted one.

    With ``client`` (a :class:`distributed.Client`, e.g. from :func:`dask_client`) the
    cases to compute are submitted as Dask tasks (``retries`` is passed to
    ``Client.submit``: re-runs after an exception; a worker dying is handled by the
    scheduler's ``allowed-failures`` regardless) and stored by this process as they
    complete. If any case fails, the others are still completed and stored, and
    :class:`SweepFailed` is raised instead of writing a summary. Without ``client`` every
    case runs in this process and the first exception propagates.

    Raises :class:`pipeline.store.OutputError` if ``out`` cannot be written.
    """
    spec, skipped = drop_unavailable(spec)  # before anything is written
    scene = spec.scene_obj
    out_dir = Path(out) if out is not None else default_out(spec)
    ensure_writable(out_dir)
    cases_dir = ensure_writable(out_dir / "cases")
    messages: list[str] = []

    def note(msg: str) -> None:
        messages.append(msg)
        if log:
            log(msg)

    for p in remove_stale_tmp(cases_dir):
        note(f"removed unfinished temporary file {p}")
    for msg in skipped:
        note(msg)

    cases = order_cases(spec, spec.cases())
    if progress:
        progress(0, len(cases), cases[0], False)
    parts: dict[tuple[int, ...], xr.Dataset] = {}
    computed: list[str] = []
    reused: list[str] = []
    if client is None:
        for i, case in enumerate(cases):
            path = case_path(out_dir, case)
            got = read_case(path, case, scene.version)
            if got.dataset is None:
                if got.reason:
                    note(got.reason)
                stored = _store_case(run_case(spec.scene, case.params), path, case, scene)
                computed.append(case.id)
                was_reused = False
            else:
                stored = got.dataset
                reused.append(case.id)
                was_reused = True
            parts[case.index] = summary_part(stored, scene)
            if progress:
                progress(i + 1, len(cases), case, was_reused)
    else:
        failures = _sweep_on_client(client, spec, cases, out_dir, parts, computed, reused,
                                    progress, note, retries)
        if failures:
            raise SweepFailed(out_dir, failures, computed, reused, messages)

    summary = assemble_summary(spec, parts)
    summary_path = write_atomic(summary, out_dir / "summary.nc")
    return SweepResult(summary, out_dir, summary_path, computed, reused, messages)


# ----------------------------------------------------------------------------- Dask
def _one_line(text: str, limit: int = 500) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _failure(case: Case, future: Any) -> CaseFailure:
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


def _sweep_on_client(client: "Client", spec: Spec, cases: list[Case], out_dir: Path,
                     parts: dict[tuple[int, ...], xr.Dataset], computed: list[str],
                     reused: list[str], progress: ProgressFn | None,
                     note: Callable[[str], None], retries: int) -> list[CaseFailure]:
    """Reuse stored cases, compute the others as Dask tasks and store each result here.

    Fills ``parts``, ``computed`` and ``reused``; returns the failed cases (case order).
    """
    from distributed import as_completed

    scene = spec.scene_obj
    total = len(cases)
    done = 0

    def advance(case: Case, was_reused: bool) -> None:
        nonlocal done
        done += 1
        if progress:
            progress(done, total, case, was_reused)

    todo: list[Case] = []
    for case in cases:
        got = read_case(case_path(out_dir, case), case, scene.version)
        if got.dataset is None:
            if got.reason:
                note(got.reason)
            todo.append(case)
        else:
            reused.append(case.id)
            parts[case.index] = summary_part(got.dataset, scene)
            advance(case, True)
    if not todo:
        return []

    # Keys unique per sweep: two clients on one scheduler never share a task, and the
    # dashboard groups the tasks as "run_case".
    token = uuid.uuid4().hex[:8]
    pending = {client.submit(run_case, spec.scene, case.params, pure=False, retries=retries,
                             key=f"run_case-{case.id}-{token}"): case
               for case in todo}
    failures: list[CaseFailure] = []
    ok: set[str] = set()
    try:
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
                stored = _store_case(ds, case_path(out_dir, case), case, scene)
                parts[case.index] = summary_part(stored, scene)
                ok.add(case.id)
                del ds
            else:
                failures.append(failure)
                note(f"case failed: {failure.describe()}")
            advance(case, False)
    finally:
        if pending:  # interrupted: do not leave our tasks running on a shared cluster
            client.cancel(list(pending))
    computed.extend(c.id for c in todo if c.id in ok)
    rank = {c.id: i for i, c in enumerate(cases)}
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
