"""``mmx sweep``: the command, its progress display and how an interrupted sweep ends.

The command parses its options and calls :func:`pipeline.runner.run_sweep` (serially, or
on a Dask cluster from :func:`pipeline.distributed.dask_client`). Its progress
(:class:`SweepDisplay`) goes to standard error: a first line naming the cases and the
run folder (absolute), then one whole line per finished case (its label, what happened and
its seconds), and in a terminal below them a bar naming the running case and how far that
case is (what the scene reports through :mod:`pipeline.progress`, e.g. ``t = 0.012 of 0.3,
40 steps``, or the one-off ``compiling kernels``), redrawn at most four times a second; in a
log (not a terminal) instead a line every 30 s from inside a long case. On
Ctrl-C it prints one line (how many cases were kept, the command that resumes) and exits
with :data:`INTERRUPTED`, at once if a case thread is still inside native code. It is
registered on the app in :mod:`pipeline.cli`; nothing heavy is imported before the
command runs.
"""
from __future__ import annotations

import os
import shlex
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Optional

import typer

from pipeline.cli_common import err_console, fail, plural, user_errors

if TYPE_CHECKING:  # pragma: no cover
    from rich.console import Console

    from pipeline.spec import Spec

__all__ = ["sweep_cmd", "interrupt_line", "INTERRUPTED", "SweepDisplay", "Invocation"]


def sweep_cmd(
    spec: Path = typer.Argument(..., help="Spec file (TOML).", show_default=False,
                                         metavar="SPEC"),
    out: Optional[Path] = typer.Option(None, "--out", "-o",
                                       help="Run folder [default: results/runs/<name>/]."),
    table: bool = typer.Option(
        False, "--table",
        help="Also write the table <name>.csv: into the checkout's results/tables (the stored "
             "tables `mmx check` and the tests recompute) for a spec in its experiments/, "
             "next to the run (DIR/<name>.csv) for any other spec."),
    tables: Optional[Path] = typer.Option(
        None, "--tables",
        help="Folder of the --table CSV instead [not the checkout's results/tables for a "
             "spec outside its experiments/: that is refused, exit code 2]."),
    workers: Optional[int] = typer.Option(
        None, "--workers", "-w", metavar="K", show_default=False,
        help="Run the cases in K local worker processes (a Dask LocalCluster, one thread "
             "each; they inherit the environment, e.g. MMX_EXTRA_SCENES) [default: run "
             "every case in this process]."),
    scheduler: Optional[str] = typer.Option(
        None, "--scheduler", metavar="ADDRESS", show_default=False,
        help="Submit the cases to a running Dask scheduler, e.g. tcp://HOST:8786 (from "
             "`dask scheduler` + `dask worker`, dask-jobqueue, ...). The workers need mmx "
             "installed (pip install) and the same MMX_EXTRA_SCENES; they need no access "
             "to the run folder. Not together with --workers."),
    force: bool = typer.Option(
        False, "--force",
        help="Run even if the run folder holds another spec's results (its summary.nc "
             "names another spec or scene, or its case files do); without it that is "
             "refused (exit code 2, nothing written)."),
) -> None:
    """Run the cartesian product of SPEC's [sweep] lists and write DIR/summary.nc.

    Each case is stored as DIR/cases/<case_id>.nc as soon as it finishes; running again
    skips stored cases (recomputing any whose parameters changed or whose file is
    corrupted), so an interrupted sweep resumes. With --table the table <name>.csv is
    (re)written from the summary: the stored table results/tables/<name>.csv that `mmx
    check` and the tests recompute for a spec in the checkout's experiments/ (its header
    names the spec relative to the checkout), DIR/<name>.csv for any other spec.

    Progress goes to standard error: a first line with the number of cases and the run
    folder (the default results/runs/<name> is under the current directory), one line per
    finished case (label, computed/reused/failed, seconds), and in a terminal a bar with
    the running case and how far it is (in a log: a line every 30 s inside a long case).

    With --workers or --scheduler each case runs as a Dask task; the workers return
    the results and this process writes the case files (atomically, as results arrive),
    so the summary is the same as that of a serial run. A case that raises is reported
    with its id and parameters while the other cases complete and are stored; the
    command then exits with code 1 without writing summary.nc (never a summary with
    holes), and running it again recomputes only the failed cases. A worker dying
    mid-case makes Dask run the case on another worker.

    A run folder belongs to one spec: if DIR holds the results of a spec of another name
    or scene, the sweep is refused (exit code 2, nothing written) unless --force is
    given; the same spec runs into its own folder (and resumes there) as always.

    Ctrl-C (SIGINT) stops the sweep within about a second, also while a case is inside
    a long native computation: the finished cases stay stored, no summary is written,
    one line says how many cases were kept and how to resume, and the exit code is 130.
    The case that was running is abandoned (this process then ends at once, without
    waiting for it); no half-written file is left.
    """
    from pipeline.distributed import ClusterError
    from pipeline.runner import SweepFailed

    how = Invocation(spec, out, table, tables, force, workers, scheduler)
    how.check()
    s, folder, table_dir = how.load()
    for w in s.scene_obj.warnings(s):  # as `mmx validate` prints them; the sweep still runs
        typer.echo(f"warning: {w}", err=True)
    display = SweepDisplay(s.name, s.n_cases, err_console(), distributed=how.distributed)
    # said once the run folder is accepted, before any case
    display.first_line = (f"{s.name}: {plural(s.n_cases, 'case')} into {folder.path.resolve()}"
                          + (f" ({folder.path} under the current directory; --out chooses another folder)"
                             if out is None else ""))
    try:
        result = _run(how, s, folder, display)
        table_path = _write_table(result, s, table_dir)
    except (*user_errors(), ClusterError) as e:
        fail(e)
    except SweepFailed as e:
        typer.echo(f"mmx: error: {e}\nFor a full traceback, run the sweep without --workers "
                   "and --scheduler (it stops at the first failing case).", err=True)
        raise typer.Exit(1)
    except KeyboardInterrupt as e:
        display.stop()
        _report_interrupt(e, s, how)
    typer.echo(f"wrote {result.summary_path} ({len(result.computed)} computed, "
               f"{len(result.reused)} reused)")
    if table_path is not None:
        typer.echo(f"wrote {table_path}{_table_where(how, s)}")


@dataclass(frozen=True)
class Invocation:
    """How ``mmx sweep`` was called: the spec file and the options."""

    spec: Path
    out: Optional[Path] = None
    table: bool = False
    tables: Optional[Path] = None
    force: bool = False
    workers: Optional[int] = None
    scheduler: Optional[str] = None

    @property
    def distributed(self) -> bool:
        return self.workers is not None or self.scheduler is not None

    def check(self) -> None:
        """The cluster options, checked (exit code 2 with what is allowed)."""
        if self.workers is not None and self.scheduler is not None:
            fail(ValueError("give either --workers or --scheduler, not both"))
        if self.workers is not None and self.workers < 1:
            fail(ValueError(f"--workers must be a whole number >= 1, not {self.workers} "
                             "(leave it out to run every case in this process)"))
        if self.scheduler is not None and not self.scheduler.strip():
            fail(ValueError("--scheduler needs an address such as tcp://HOST:8786"))

    def load(self):
        """``(spec, run folder, table folder or None)``; a bad spec or table folder is refused
        (exit code 2) before anything runs."""
        from pipeline.folders import RunFolder
        from pipeline.spec import load_spec
        from pipeline.tables import table_folder

        try:
            s = load_spec(self.spec)
            folder = RunFolder.of(s, self.out, force=self.force)
            # where the table goes is decided (and refused) before anything runs
            return s, folder, table_folder(s.path, self.tables, folder.path) if self.table else None
        except user_errors() as e:
            fail(e)

    def resume(self, forced: bool) -> list[str]:
        """The command that resumes (``--force`` if it overrode the folder's owner)."""
        cmd = ["mmx", "sweep", str(self.spec)]
        if self.out is not None:
            cmd += ["--out", str(self.out)]
        if self.table:
            cmd += ["--table"] + (["--tables", str(self.tables)] if self.tables is not None else [])
        return cmd + (["--force"] if forced else [])


def _run(how: Invocation, s: "Spec", folder, display: "SweepDisplay"):
    """The sweep, in this process or on a Dask cluster; the display stopped after it."""
    from pipeline.distributed import dask_client
    from pipeline.executors import DaskExecutor
    from pipeline.progress import listening
    from pipeline.runner import run_sweep

    if not how.distributed:
        try:
            # the scene's reports from inside a case reach the bar (serial cases only)
            with listening(display.inside):
                return run_sweep(s, folder, progress=display.on_event, log=display.log)
        finally:
            display.stop()
    folder.check(s)  # the run folder before starting or reaching a cluster
    for note in folder.prepare():
        display.log(note)
    address = how.scheduler.strip() if how.scheduler else None
    with dask_client(workers=how.workers, scheduler=address, log=display.log) as client:
        try:
            return run_sweep(s, folder, DaskExecutor(client), progress=display.on_event, log=display.log)
        except KeyboardInterrupt as e:
            # say so now: closing a local cluster takes a few seconds
            display.stop()
            typer.echo(interrupt_line(e, s, how), err=True)
            e.reported = True
            raise
        finally:
            display.stop()


def _write_table(result, s: "Spec", table_dir: Optional[Path]) -> Optional[Path]:
    from pipeline.tables import write_table

    if table_dir is None:
        return None
    name = result.summary.attrs.get("title", s.name)
    return write_table(result.summary, table_dir / f"{name}.csv")


def _table_where(how: Invocation, s: "Spec") -> str:
    from pipeline.tables import spec_in_checkout

    if how.tables is None and not spec_in_checkout(s.path):
        return (" (next to the run: the spec is not in the checkout's experiments/, and "
                "results/tables holds only the tables the tests recompute)")
    return ""


class SweepDisplay:
    """The progress of ``mmx sweep`` on ``console`` (standard error).

    One line per finished case, ``[k/N] <label>: computed in 1.2 s`` (``reused``, ``failed
    after ...``), printed whole, and the notes of :meth:`log`. In a terminal
    (``console.is_terminal``) they stay above a rich bar: the spec's name, cases done of
    ``total``, the elapsed time and what is happening (``running <label>`` and, from
    :meth:`inside`, how far that case is, which also moves the bar on by that fraction of
    a case), redrawn at most four times a second. In a log (a file, a pipe) a running case
    gets a line every :attr:`HEARTBEAT` seconds instead.
    """

    REFRESH = 4.0  # redraws per second of the bar
    MIN_INTERVAL = 0.2  # seconds between two updates from inside a case
    HEARTBEAT = 30.0  # seconds between two lines from inside a running case in a log

    def __init__(self, name: str, total: int, console: "Console", *, distributed: bool = False,
                 terminal: bool | None = None):
        self.console = console
        self.total = total
        self.distributed = distributed
        self.terminal = console.is_terminal if terminal is None else terminal
        self._lock = threading.Lock()
        self._running = ""  # label of the case running in this process
        self._last = 0.0  # time of the last inside update shown
        self._beat = 0.0  # time of the case's start or of its last line in a log
        self._started = 0.0  # time the running case started
        self.first_line = ""  # said at the start event (the run folder is ready)
        self._in_flight = 0
        self._done = 0  # cases finished
        self._shown = False
        self._progress = None
        if self.terminal:
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                                       TimeElapsedColumn)

            self._progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                                      MofNCompleteColumn(), TimeElapsedColumn(),
                                      TextColumn("{task.fields[case]}"), console=console,
                                      refresh_per_second=self.REFRESH)
            self._task = self._progress.add_task(name, total=total, case="", start=False)

    # ------------------------------------------------------------------ events
    def on_event(self, ev) -> None:
        """A :class:`pipeline.runner.SweepEvent` (called in the sweep's thread)."""
        if ev.kind == "start":
            if self.first_line:
                self.log(self.first_line)
            if self._progress is not None:
                self._progress.start()
                self._progress.start_task(self._task)
                self._shown = True
            return
        label = ev.case.label()
        self._done = ev.done
        if ev.kind == "submitted":
            self._in_flight += 1
        elif ev.kind in ("computed", "failed") and self.distributed:
            self._in_flight -= 1
        if ev.kind in ("running", "computed", "failed"):
            with self._lock:
                self._running = label if ev.kind == "running" else ""
                self._last = 0.0
                self._beat = self._started = time.monotonic()
        if ev.kind in ("computed", "reused", "failed"):
            self._line(ev, label)  # in a terminal above the bar, so that the lines remain
        if self._progress is None:
            return
        if ev.kind == "submitted":
            text = f"{self._in_flight} on the cluster"
        elif ev.kind in ("computed", "failed") and self.distributed:
            text = f"{self._in_flight} on the cluster; {ev.kind} {label}"
        else:  # running (the case now being computed), reused, computed
            text = f"{ev.kind} {label}"
        self._progress.update(self._task, completed=ev.done, case=text)

    def _line(self, ev, label: str) -> None:
        seconds = getattr(ev, "seconds", None)
        if ev.kind == "reused":
            same = getattr(ev, "same_as", None)
            what = "reused (stored file)" if same is None else f"reused (the result of {same.label()})"
        elif seconds is None:
            what = ev.kind
        else:
            what = f"{ev.kind} {'in' if ev.kind == 'computed' else 'after'} {seconds:.1f} s"
        self.log(f"[{ev.done}/{ev.total}] {label}: {what}")

    def inside(self, done: float, total: float, text: str) -> None:
        """A report from inside the running case (:func:`pipeline.progress.report`; called
        in the case's thread): in a terminal shown beside its label, at most every
        :attr:`MIN_INTERVAL` seconds; in a log one line every :attr:`HEARTBEAT` seconds
        (``[k/N] <label>: running for 31 s, t = 0.012 of 0.3, 40 steps``)."""
        now = time.monotonic()
        with self._lock:
            if not self._running or now - self._last < self.MIN_INTERVAL:
                return
            self._last = now
            label = self._running
            beat = self._progress is None and now - self._beat >= self.HEARTBEAT
            if beat:
                self._beat = now
        if beat:
            what = text or f"{done:.4g} of {total:.4g}"
            self.log(f"[{self._done + 1}/{self.total}] {label}: running for {now - self._started:.0f} s, {what}")
        if self._progress is not None:
            what = text or f"{done:.4g} of {total:.4g}"
            # the bar moves on by the running case's fraction too
            fraction = min(max(done / total, 0.0), 1.0) if total > 0 else 0.0
            self._progress.update(self._task, completed=self._done + fraction,
                                  case=f"running {label}  {what}")

    def log(self, msg: str) -> None:
        """A note (a recomputed file, a skipped value), above the bar or as a line."""
        if self._progress is not None:
            self._progress.console.print(msg, markup=False, highlight=False, soft_wrap=True)
        else:
            typer.echo(msg, err=True)

    def stop(self) -> None:
        """Take the bar off the screen (once: rich's Progress.stop prints a line per call
        on a console that is not interactive)."""
        if self._shown:
            self._shown = False
            self._progress.stop()


INTERRUPTED = 130
"""Exit code of an interrupted sweep (128 + SIGINT, as a shell reports Ctrl-C)."""


def _hard_exit(code: int) -> None:  # pragma: no cover - ends the process
    """End the process now, without waiting for a case thread that is still inside native
    code (an orderly exit would join the core's thread pools first)."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # noqa: BLE001
            pass
    os._exit(code)


def interrupt_line(e: KeyboardInterrupt, s: "Spec", how: Invocation) -> str:
    """``interrupted: K of N cases kept in DIR/cases; resume with: mmx sweep SPEC ...``"""
    from pipeline.folders import RunFolder
    from pipeline.runner import SweepInterrupted

    if isinstance(e, SweepInterrupted):
        out_dir, kept, total, forced = e.out_dir, len(e.kept), e.total, e.forced
    else:  # before or after the cases ran (cluster start, table): count the files
        folder = RunFolder.of(s, how.out)
        out_dir = folder.path
        kept = sum(folder.case_path(c).exists() for c in s.cases())
        total, forced = s.n_cases, how.force
    return (f"interrupted: {kept} of {plural(total, 'case')} kept in {out_dir / 'cases'}; "
            f"resume with: {shlex.join(how.resume(forced))}")


def _report_interrupt(e: KeyboardInterrupt, s: "Spec", how: Invocation) -> None:
    """Print the one line of an interrupted sweep (unless it was printed already) and exit
    with :data:`INTERRUPTED`; at once (:func:`_hard_exit`) if a case thread is still busy."""
    import signal
    import threading

    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if in_main else None
    try:
        if not getattr(e, "reported", False):
            typer.echo(interrupt_line(e, s, how), err=True)
        abandoned = getattr(e, "abandoned", None)
        if abandoned is not None and abandoned.is_alive():
            _hard_exit(INTERRUPTED)
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    raise typer.Exit(INTERRUPTED)
