"""Run a sweep: order the cases, reuse or compute each one, store it, assemble ``summary.nc``.

This module is the orchestration only. :func:`run_sweep` takes the sweep's points in
:func:`order_cases` order, reuses each stored case it can (the rules are in
:mod:`pipeline.cases`), hands the others to an executor (:mod:`pipeline.executors`:
serial in this process by default, or Dask with ``client=``) that yields each point with
its result as it finishes, and itself writes every case file (atomically), reports
progress (:class:`SweepEvent`) and assembles the summary (:mod:`pipeline.summary`) from
the stored case files, either way.

* A case that fails on Dask is reported and the others kept (:class:`SweepFailed`, no
  summary); serially, the first exception propagates.
* On KeyboardInterrupt (Ctrl-C) :func:`run_sweep` raises :class:`SweepInterrupted` saying
  how many cases are stored; a serial case still busy is abandoned (its daemon thread is
  left to the process's exit) and no summary is written.

The run folder's rules (:func:`default_out`, :func:`check_out_dir`, :class:`FolderInUse`)
are in :mod:`pipeline.folders` and re-exported here.
"""
from __future__ import annotations

import threading
import time
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterator

import xarray as xr

from pipeline.cases import CaseFailure, run_case, store_case, stored_case, summary_part
from pipeline.executors import Abandoned, CtrlC, DaskExecutor, SerialExecutor
from pipeline.folders import FolderInUse, check_out_dir, default_out
from pipeline.spec import Spec, SweepPoint, drop_unavailable
from pipeline.store import case_path, ensure_writable, remove_stale_tmp, write_atomic
from pipeline.summary import assemble_summary

if TYPE_CHECKING:  # pragma: no cover
    from distributed import Client

# assemble_summary, run_case and the run folder's names are re-exported: callers import them here
__all__ = ["order_cases", "assemble_summary", "run_sweep", "run_case", "SweepResult", "default_out",
           "SweepFailed", "SweepInterrupted", "SweepEvent", "ProgressFn", "FolderInUse", "check_out_dir"]


def order_cases(spec: Spec, cases: list[SweepPoint]) -> list[SweepPoint]:
    """Stable order in which cases with equal swept ``share_keys`` values are consecutive."""
    keys = [k for k in spec.scene_obj.share_keys if k in spec.sweep]
    pos = {k: spec.dims.index(k) for k in keys}
    return sorted(cases, key=lambda c: tuple(c.index[pos[k]] for k in keys))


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
        good = len(computed) + len(reused)
        head = (f"{len(failures)} of {total} {'case' if total == 1 else 'cases'} failed, so "
                f"{summary} was not written (a summary with missing cases is never written)"
                f"{old}. The {good} good {'case' if good == 1 else 'cases'} ({len(computed)} "
                f"computed, {len(reused)} reused) {'is' if good == 1 else 'are'} stored in "
                f"{self.out_dir / 'cases'}; running the sweep again recomputes only the failed "
                f"{'case' if len(failures) == 1 else 'cases'}. Failed "
                f"{'case' if len(failures) == 1 else 'cases'}:")
        super().__init__("\n".join([head, *("  " + f.describe() for f in failures)]))


class SweepInterrupted(KeyboardInterrupt):
    """A sweep stopped by KeyboardInterrupt (Ctrl-C, SIGINT); no summary was written.

    Attributes:
        out_dir: the run folder; its ``cases/`` keeps every case finished before.
        kept: ids of this spec's cases stored there (reused or computed), case order.
        total: number of cases of the spec.
        running: the case that was running (serial path) or None.
        abandoned: the worker thread of ``running`` if it was still busy (a daemon
            thread inside the scene's code; it never writes a file), else None.
        forced: whether ``force=True`` overrode :func:`check_out_dir` (a rerun into
            the same folder then needs it again).
    """

    def __init__(self, out_dir: Path, kept: list[str], total: int,
                 running: SweepPoint | None = None, abandoned: threading.Thread | None = None,
                 forced: bool = False):
        self.out_dir = Path(out_dir)
        self.kept = kept
        self.total = total
        self.running = running
        self.abandoned = abandoned
        self.forced = forced
        super().__init__(f"interrupted: {len(kept)} of {total} {'case' if total == 1 else 'cases'} "
                         f"kept in {self.out_dir / 'cases'}")


@dataclass(frozen=True)
class SweepEvent:
    """One report of :func:`run_sweep` to its ``progress`` callback.

    Attributes:
        kind: what happened:

            * ``"start"``: once, when the run folder is ready, before any case
              (``case`` is None);
            * ``"running"``: the serial path is about to compute ``case``; it is
              reported *before* the scene's ``run`` starts, so a progress display names
              the case being computed;
            * ``"submitted"``: the distributed path hands ``case`` to the cluster (cases
              run there concurrently, in no guaranteed order);
            * ``"reused"``: ``case`` was taken from its stored file, not computed;
            * ``"computed"``: ``case`` was computed and its file written;
            * ``"failed"``: distributed path only, ``case`` produced no result.

            Every case gets exactly one of ``reused``, ``computed`` or ``failed``; a
            ``computed`` or ``failed`` case had a ``running`` or ``submitted`` report
            first.
        done: cases finished (reused, computed or failed), this one included.
        total: number of cases of the sweep.
        case: the case, or None for ``start``.
        seconds: for ``computed`` and ``failed``, the wall time since the case's
            ``running`` (serial: its computation and the writing of its file) or
            ``submitted`` report (distributed: its time on the cluster, waiting included);
            else None.
    """

    kind: str
    done: int
    total: int
    case: SweepPoint | None = None
    seconds: float | None = None


ProgressFn = Callable[[SweepEvent], None]
"""``progress(event)``, called in the thread that called :func:`run_sweep` (see
:class:`SweepEvent`)."""


# ----------------------------------------------------------------------------- sweeps
def _inode(path: Path) -> int | None:
    try:
        return path.stat().st_ino
    except OSError:
        return None


def run_sweep(spec: Spec, out: str | Path | None = None, *,
              progress: ProgressFn | None = None,
              log: Callable[[str], None] | None = None,
              client: "Client | None" = None,
              retries: int = 0, force: bool = False) -> SweepResult:
    """Run every case of ``spec`` not already stored under ``out`` and write the summary.

    Each finished case is written atomically to ``out/cases/<case_id>.nc`` so an
    interrupted sweep resumes where it stopped; stored cases are reused only if their
    recorded parameters and scene version match (else, or if unreadable, recomputed with
    a message). The summary is always assembled from the stored case files, so a resumed
    sweep gives the same summary as an uninterrupted one.

    ``out`` must not hold another spec's results (:func:`check_out_dir`): that raises
    :class:`FolderInUse` before anything is written, unless ``force``.

    ``progress`` gets a :class:`SweepEvent` per step: ``start``, then per case
    ``running`` (before it is computed) and ``computed``, or ``reused``.

    With ``client`` (a :class:`distributed.Client`, e.g. from :func:`pipeline.distributed.dask_client`) the
    cases to compute are submitted as Dask tasks (:class:`pipeline.executors.DaskExecutor`;
    ``retries`` is passed to ``Client.submit``: re-runs after an exception; a worker dying
    is handled by the scheduler's ``allowed-failures`` regardless) and stored by this
    process as they complete. If any case fails, the others are still completed and
    stored, and :class:`SweepFailed` is raised instead of writing a summary. Without
    ``client`` every case runs in this process (:class:`pipeline.executors.SerialExecutor`:
    in a worker thread, one at a time) and the first exception propagates.

    KeyboardInterrupt (Ctrl-C) becomes :class:`SweepInterrupted`, raised within about
    0.1 s also while a case is in native code; the cases stored so far are kept, no
    summary is written. A SIGINT that arrives while a case file is written or read takes
    effect once that file is done, and one that Python discarded (raised in a finalizer)
    still stops the sweep (:class:`pipeline.executors.CtrlC`).

    Raises :class:`pipeline.store.OutputError` if ``out`` cannot be written.
    """
    spec, skipped = drop_unavailable(spec)  # before anything is written
    scene = spec.scene_obj
    out_dir = Path(out) if out is not None else default_out(spec)
    overridden = check_out_dir(spec, out_dir, force=force)
    ensure_writable(out_dir)
    cases_dir = ensure_writable(out_dir / "cases")
    messages: list[str] = []

    def note(msg: str) -> None:
        messages.append(msg)
        if log:
            log(msg)

    for msg in overridden:
        note(msg)
    for p in remove_stale_tmp(cases_dir):
        note(f"removed unfinished temporary file {p}")
    for msg in skipped:
        note(msg)

    executor = SerialExecutor() if client is None else DaskExecutor(client, retries)
    cases = order_cases(spec, spec.cases())
    total = len(cases)
    parts: dict[tuple[int, ...], xr.Dataset] = {}
    computed: list[str] = []
    reused: list[str] = []
    failures: list[CaseFailure] = []
    running: SweepPoint | None = None  # the case the serial executor is computing
    storing: dict[str, tuple[Path, int | None]] = {}  # case id -> (file, inode before)
    done = 0
    started: dict[str, float] = {}  # case id -> time of its running/submitted report
    ctrl_c = CtrlC()  # a SIGINT is never lost, and never lands inside a file's I/O

    def report(kind: str, case: SweepPoint | None = None, seconds: float | None = None) -> None:
        if progress:
            progress(SweepEvent(kind, done, total, case, seconds))

    def finished(kind: str, case: SweepPoint) -> None:
        nonlocal done
        done += 1
        t0 = started.pop(case.id, None)
        report(kind, case, None if t0 is None else time.perf_counter() - t0)

    def to_compute() -> Iterator[SweepPoint]:
        """The cases without a reusable file, handed over as the executor asks for them
        (the serial one asks for the next only when the last is done)."""
        nonlocal running
        for case in cases:
            with ctrl_c.deferred():
                stored = stored_case(out_dir, case, scene, note)
            if stored is None:
                if executor.started == "running":
                    running = case
                started[case.id] = time.perf_counter()
                report(executor.started, case)
                yield case
            else:
                reused.append(case.id)
                parts[case.index] = summary_part(stored, scene)
                finished("reused", case)

    def store(ds: xr.Dataset, case: SweepPoint) -> xr.Dataset:
        """Write a computed case; ``computed`` lists it once its file is in place."""
        path = case_path(out_dir, case)
        storing[case.id] = (path, _inode(path))
        with ctrl_c.deferred():
            stored = store_case(ds, path, case, scene, spec.name, spec.path)
            computed.append(case.id)
            del storing[case.id]
        return stored

    def interrupted(abandoned: threading.Thread | None = None) -> SweepInterrupted:
        kept = set(computed) | set(reused)
        # a case interrupted while being stored is kept if its new file is in place
        # (write_atomic renames a complete file onto the path: a new inode)
        kept |= {cid for cid, (path, before) in storing.items()
                 if _inode(path) not in (None, before)}
        return SweepInterrupted(out_dir, [c.id for c in cases if c.id in kept], total,
                                running, abandoned, forced=bool(overridden))

    try:
        report("start")
        # closing: an interrupt while this loop stores a case also cancels the
        # executor's remaining work (Dask tasks)
        with ctrl_c.active(), closing(executor.run(spec.scene, to_compute())) as results:
            for case, result in results:
                running = None
                if isinstance(result, CaseFailure):
                    failures.append(result)
                    note(f"case failed: {result.describe()}")
                    finished("failed", case)
                else:
                    parts[case.index] = summary_part(store(result, case), scene)
                    del result
                    finished("computed", case)
                ctrl_c.check()
        rank = {c.id: i for i, c in enumerate(cases)}
        computed.sort(key=rank.__getitem__)
        if failures:
            raise SweepFailed(out_dir, sorted(failures, key=lambda f: rank[f.case.id]),
                              computed, reused, messages)
        summary = assemble_summary(spec, parts)
        # a Ctrl-C during this write comes after the last case: the summary is finished
        with ctrl_c.active(), ctrl_c.deferred(then_check=False):
            summary_path = write_atomic(summary, out_dir / "summary.nc")
    except Abandoned as e:
        raise interrupted(e.thread) from None
    except SweepInterrupted:
        raise
    except KeyboardInterrupt:
        raise interrupted() from None
    return SweepResult(summary, out_dir, summary_path, computed, reused, messages)
