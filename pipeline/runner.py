"""Run a sweep: order the cases, reuse or compute each one, store it, assemble ``summary.nc``.

This module is the orchestration only. :func:`run_sweep` is handed what it uses: the
spec, the run folder (:class:`~pipeline.folders.RunFolder`: the rules of what a run folder
holds, reuse and atomic writes included), the executor (:mod:`pipeline.executors`: serial
in this process by default, or Dask) and where progress goes. It takes the sweep's points
in :func:`order_cases` order, reuses each stored case the folder can give back, hands the
others to the executor, which yields each point with its result as it finishes, has the
folder write every case file, reports progress (:class:`SweepEvent`) and assembles the
summary (:mod:`pipeline.summary`) from the stored case files, either way.

* A case that fails on Dask is reported and the others kept (:class:`SweepFailed`, no
  summary); serially, the first exception propagates.
* On KeyboardInterrupt (Ctrl-C) :func:`run_sweep` raises :class:`SweepInterrupted` saying
  how many cases are stored; a serial case still busy is abandoned (its daemon thread is
  left to the process's exit) and no summary is written.

The run folder's rules (:class:`RunFolder`, :func:`default_out`, :func:`check_out_dir`,
:class:`FolderInUse`) are in :mod:`pipeline.folders` and re-exported here.
"""
from __future__ import annotations

import threading
import time
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

import xarray as xr

from pipeline.cases import CaseFailure, run_case, summary_part
from pipeline.executors import Abandoned, CtrlC, DaskExecutor, SerialExecutor
from pipeline.folders import FolderInUse, RunFolder, check_out_dir, default_out
from pipeline.points import case_id
from pipeline.spec import Spec, SweepPoint, drop_unavailable
from pipeline.store import case_attrs
from pipeline.summary import assemble_summary

# assemble_summary, run_case and the run folder's names are re-exported: callers import them here
__all__ = ["order_cases", "assemble_summary", "run_sweep", "run_case", "SweepResult", "default_out",
           "SweepFailed", "SweepInterrupted", "SweepEvent", "ProgressFn", "FolderInUse", "check_out_dir", "RunFolder"]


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
        computed, reused: case ids computed in this call / taken from existing files
            (a stored case's, or the stored result of an equivalent case).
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
            * ``"reused"``: ``case`` was taken from its stored file, not computed, or
              (``same_as``) its file is a copy of the result of that equivalent case;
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
    same_as: SweepPoint | None = None


ProgressFn = Callable[[SweepEvent], None]
"""``progress(event)``, called in the thread that called :func:`run_sweep` (see
:class:`SweepEvent`)."""


# ----------------------------------------------------------------------------- sweeps
def _inode(path: Path) -> int | None:
    try:
        return path.stat().st_ino
    except OSError:
        return None


def run_sweep(spec: Spec, folder: RunFolder | str | Path | None = None,
              executor: SerialExecutor | DaskExecutor | None = None, progress: ProgressFn | None = None,
              log: Callable[[str], None] | None = None) -> SweepResult:
    """Run every case of ``spec`` not already stored in ``folder`` and write the summary.

    ``folder`` is the :class:`~pipeline.folders.RunFolder` (a path is one, without
    ``force``; None: the spec's default folder): it must not hold another spec's results
    (:class:`FolderInUse` before anything is written, unless its ``force``). Each finished
    case is written atomically to ``cases/<case_id>.nc`` so an interrupted sweep resumes
    where it stopped; stored cases are reused only if their recorded parameters and scene
    version match (else, or if unreadable, recomputed with a message). The summary is
    always assembled from the stored case files, so a resumed sweep gives the same summary
    as an uninterrupted one. Cases whose equivalent parameters are equal
    (:meth:`pipeline.scene.Scene.equivalent`) are computed once; the others get a copy of
    the result with their own case attributes and ``mmx_same_as`` naming the case computed.

    ``executor`` computes the cases (default: a :class:`~pipeline.executors.SerialExecutor`,
    every case in this process, in a worker thread, one at a time, the first exception
    propagating; a :class:`~pipeline.executors.DaskExecutor` submits them to a cluster and
    this process stores them as they complete: if any fails, the others are still
    completed and stored, and :class:`SweepFailed` is raised instead of writing a summary).
    ``progress`` gets a :class:`SweepEvent` per step: ``start``, then per case ``running``
    (before it is computed) and ``computed``, or ``reused``; ``log`` the notes
    (:attr:`SweepResult.messages`).

    KeyboardInterrupt (Ctrl-C) becomes :class:`SweepInterrupted`, raised within about
    0.1 s also while a case is in native code; the cases stored so far are kept, no
    summary is written. A SIGINT that arrives while a case file is written or read takes
    effect once that file is done, and one that Python discarded (raised in a finalizer)
    still stops the sweep (:class:`pipeline.executors.CtrlC`).

    Raises :class:`pipeline.store.OutputError` if the folder cannot be written.
    """
    spec, skipped = drop_unavailable(spec)  # before anything is written
    if not isinstance(folder, RunFolder):
        folder = RunFolder.of(spec, folder)
    overridden = folder.check(spec)  # before anything is written
    sweep = _Sweep(spec, folder, executor if executor is not None else SerialExecutor(), progress, log)
    sweep.forced = bool(overridden)
    for msg in overridden + folder.prepare() + skipped:
        sweep.note(msg)
    return sweep.run()


def _same_as(ds: xr.Dataset, first: SweepPoint, case: SweepPoint, scene) -> xr.Dataset:
    """``first``'s result as ``case``'s (their equivalent parameters are equal): its own
    case attributes, and ``mmx_same_as`` naming the case computed."""
    out = ds.copy()
    out.attrs.update(case_attrs(case.scene, dict(case.params), scene.version))
    out.attrs["mmx_same_as"] = first.id
    return out


class _Sweep:
    """One call of :func:`run_sweep`: the cases, what became of each, the reports."""

    def __init__(self, spec, folder, executor, progress, log):
        self.spec, self.folder, self.executor = spec, folder, executor
        self.progress, self.log = progress, log
        self.scene = spec.scene_obj
        self.cases = order_cases(spec, spec.cases())
        self.parts: dict[tuple[int, ...], xr.Dataset] = {}
        self.computed: list[str] = []
        self.reused: list[str] = []
        self.failures: list[CaseFailure] = []
        self.messages: list[str] = []
        self.running: SweepPoint | None = None  # the case the serial executor is computing
        self.storing: dict[str, tuple[Path, int | None]] = {}  # case id -> (file, inode before)
        self.started: dict[str, float] = {}  # case id -> time of its running/submitted report
        self.done = 0
        self.forced = False  # force overrode the folder's owner (a rerun needs it again)
        self.ctrl_c = CtrlC()  # a SIGINT is never lost, and never lands inside a file's I/O
        self.first_of: dict[str, SweepPoint] = {}  # equivalent case id -> the case computed for it
        self.twins: dict[str, list[SweepPoint]] = {}  # case id -> the cases that wait for its result

    def note(self, msg: str) -> None:
        self.messages.append(msg)
        if self.log:
            self.log(msg)

    def report(self, kind: str, case: SweepPoint | None = None, seconds: float | None = None,
               same_as: SweepPoint | None = None) -> None:
        if self.progress:
            self.progress(SweepEvent(kind, self.done, len(self.cases), case, seconds, same_as))

    def finished(self, kind: str, case: SweepPoint, same_as: SweepPoint | None = None) -> None:
        self.done += 1
        t0 = self.started.pop(case.id, None)
        self.report(kind, case, None if t0 is None else time.perf_counter() - t0, same_as)

    def to_compute(self) -> Iterator[SweepPoint]:
        """The cases without a reusable file, handed over as the executor asks for them
        (the serial one asks for the next only when the last is done)."""
        for case in self.cases:
            with self.ctrl_c.deferred():
                stored = self.folder.stored(case, self.scene, self.note)
            key = case_id(case.scene, self.scene.equivalent(dict(case.params)))
            if stored is None:
                first = self.first_of.setdefault(key, case)
                if first is not case:  # the same result as a case computed or reused in this sweep
                    self.twin(first, case)
                    continue
                if self.executor.started == "running":
                    self.running = case
                self.started[case.id] = time.perf_counter()
                self.report(self.executor.started, case)
                yield case
            else:
                self.first_of.setdefault(key, case)
                self.reused.append(case.id)
                self.parts[case.index] = summary_part(stored, self.scene)
                self.finished("reused", case)

    def twin(self, first: SweepPoint, case: SweepPoint) -> None:
        """``case`` has ``first``'s result: a copy of it once it is stored, its failure if it
        failed; until then ``case`` waits (:attr:`twins`)."""
        failed = next((f for f in self.failures if f.case.id == first.id), None)
        if failed is not None:
            self.failures.append(failure := CaseFailure(case, failed.error, failed.where))
            self.note(f"case failed: {failure.describe()}")
            self.finished("failed", case)
        elif first.id in self.computed or first.id in self.reused:
            done = self.folder.stored(first, self.scene)
            copy = self.store(_same_as(done, first, case, self.scene), case, self.reused)  # taken, not computed
            self.parts[case.index] = summary_part(copy, self.scene)
            self.finished("reused", case, same_as=first)
        else:
            self.twins.setdefault(first.id, []).append(case)

    def store(self, ds: xr.Dataset, case: SweepPoint, done: list[str] | None = None) -> xr.Dataset:
        """Write a case; ``done`` (default ``computed``) lists it once its file is in place."""
        path = self.folder.case_path(case)
        self.storing[case.id] = (path, _inode(path))
        with self.ctrl_c.deferred():
            stored = self.folder.store(ds, case, self.scene, self.spec)
            (self.computed if done is None else done).append(case.id)
            del self.storing[case.id]
        return stored

    def interrupted(self, abandoned: threading.Thread | None = None) -> SweepInterrupted:
        kept = set(self.computed) | set(self.reused)
        # a case interrupted while being stored is kept if its new file is in place
        # (write_atomic renames a complete file onto the path: a new inode)
        kept |= {cid for cid, (path, before) in self.storing.items() if _inode(path) not in (None, before)}
        return SweepInterrupted(self.folder.path, [c.id for c in self.cases if c.id in kept], len(self.cases),
                                self.running, abandoned, forced=self.forced)

    def _results(self) -> None:
        """Every case computed (or failed) and stored, as the executor yields them."""
        # closing: an interrupt while this loop stores a case also cancels the
        # executor's remaining work (Dask tasks)
        with self.ctrl_c.active(), closing(self.executor.run(self.spec.scene, self.to_compute())) as results:
            for case, result in results:
                self.running = None
                if isinstance(result, CaseFailure):
                    self.failures.append(result)
                    self.note(f"case failed: {result.describe()}")
                    self.finished("failed", case)
                else:
                    self.parts[case.index] = summary_part(self.store(result, case), self.scene)
                    del result
                    self.finished("computed", case)
                for waiting in self.twins.pop(case.id, []):
                    self.twin(case, waiting)
                self.ctrl_c.check()

    def run(self) -> SweepResult:
        try:
            self.report("start")
            self._results()
            rank = {c.id: i for i, c in enumerate(self.cases)}
            self.computed.sort(key=rank.__getitem__)
            if self.failures:
                raise SweepFailed(self.folder.path, sorted(self.failures, key=lambda f: rank[f.case.id]),
                                  self.computed, self.reused, self.messages)
            summary = assemble_summary(self.spec, self.parts)
            # a Ctrl-C during this write comes after the last case: the summary is finished
            with self.ctrl_c.active(), self.ctrl_c.deferred(then_check=False):
                summary_path = self.folder.write_summary(summary)
        except Abandoned as e:
            raise self.interrupted(e.thread) from None
        except SweepInterrupted:
            raise
        except KeyboardInterrupt:
            raise self.interrupted() from None
        return SweepResult(summary, self.folder.path, summary_path, self.computed, self.reused, self.messages)
