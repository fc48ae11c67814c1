"""``mmx sweep``: the command, its progress bar and how an interrupted sweep ends.

The command parses its options and calls :func:`pipeline.runner.run_sweep` (serially, or
on a Dask cluster from :func:`pipeline.distributed.dask_client`); it shows a progress bar
naming the running case, and on Ctrl-C prints one line (how many cases were kept, the
command that resumes) and exits with :data:`INTERRUPTED`, at once if a case thread is
still inside native code. It is registered on the app in :mod:`pipeline.cli`.
"""
from __future__ import annotations

import os
import shlex
import sys
from pathlib import Path
from typing import Optional

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from pipeline.cli_common import USER_ERRORS, err_console, fail
from pipeline.spec import Spec, load_spec
from pipeline.store import ensure_writable

__all__ = ["sweep_cmd", "interrupt_line", "INTERRUPTED"]


def sweep_cmd(
    spec: Path = typer.Argument(..., help="Spec file (TOML).", show_default=False,
                                         metavar="SPEC"),
    out: Optional[Path] = typer.Option(None, "--out", "-o",
                                       help="Run folder [default: results/runs/<name>/]."),
    table: bool = typer.Option(False, "--table",
                               help="Also write the regression table <tables>/<name>.csv."),
    tables: Optional[Path] = typer.Option(None, "--tables",
                                          help="Tables folder [default: results/tables]."),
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
    corrupted), so an interrupted sweep resumes. With --table the stored table
    <tables>/<name>.csv used by `mmx check` is (re)written from the summary.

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
    from pipeline.distributed import ClusterError, dask_client
    from pipeline.runner import SweepFailed, check_out_dir, default_out, run_sweep
    from pipeline.tables import write_table

    if workers is not None and scheduler is not None:
        fail(ValueError("give either --workers or --scheduler, not both"))
    if workers is not None and workers < 1:
        fail(ValueError(f"--workers must be a whole number >= 1, not {workers} "
                         "(leave it out to run every case in this process)"))
    if scheduler is not None and not scheduler.strip():
        fail(ValueError("--scheduler needs an address such as tcp://HOST:8786"))
    try:
        s = load_spec(spec)
    except USER_ERRORS as e:
        fail(e)
    for w in s.scene_obj.warnings(s):  # as `mmx validate` prints them; the sweep still runs
        typer.echo(f"warning: {w}", err=True)
    progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                        MofNCompleteColumn(), TimeElapsedColumn(),
                        TextColumn("{task.fields[case]}"), console=err_console())
    task = progress.add_task(s.name, total=s.n_cases, case="", start=False)

    distributed = workers is not None or scheduler is not None
    in_flight = 0
    reported = False  # the interrupt line was printed

    shown = False  # the bar is on screen

    def stop_bar() -> None:
        # once: rich's Progress.stop prints an empty line on each call when the
        # console is not interactive
        nonlocal shown
        if shown:
            shown = False
            progress.stop()

    def on_event(ev) -> None:  # a pipeline.runner.SweepEvent
        nonlocal in_flight, shown
        if ev.kind == "start":  # the output folder is ready: show the bar
            progress.start()
            progress.start_task(task)
            shown = True
            return
        label = ev.case.label()
        if ev.kind == "submitted":
            in_flight += 1
            text = f"{in_flight} on the cluster"
        elif ev.kind in ("computed", "failed") and distributed:
            in_flight -= 1
            text = f"{in_flight} on the cluster; {ev.kind} {label}"
        else:  # running (the case now being computed), reused, computed
            text = f"{ev.kind} {label}"
        progress.update(task, completed=ev.done, case=text)

    def log(msg: str) -> None:
        progress.console.print(msg, markup=False, highlight=False, soft_wrap=True)

    try:
        if not distributed:
            try:
                result = run_sweep(s, out, progress=on_event, log=log, force=force)
            finally:
                stop_bar()
        else:
            # check the run folder before starting or reaching a cluster
            out_dir = Path(out) if out is not None else default_out(s)
            check_out_dir(s, out_dir, force=force)
            ensure_writable(out_dir)
            address = scheduler.strip() if scheduler else None
            with dask_client(workers=workers, scheduler=address, log=log) as client:
                try:
                    result = run_sweep(s, out, progress=on_event, log=log, client=client,
                                       force=force)
                except KeyboardInterrupt as e:
                    # say so now: closing a local cluster takes a few seconds
                    stop_bar()
                    typer.echo(interrupt_line(e, s, spec, out, table=table, tables=tables,
                                              force=force), err=True)
                    reported = True
                    raise
                finally:
                    stop_bar()
        table_path = write_table(result.summary, tables) if table else None
    except (*USER_ERRORS, ClusterError) as e:
        fail(e)
    except SweepFailed as e:
        typer.echo(f"mmx: error: {e}\nFor a full traceback, run the sweep without --workers "
                   "and --scheduler (it stops at the first failing case).", err=True)
        raise typer.Exit(1)
    except KeyboardInterrupt as e:
        stop_bar()
        _report_interrupt(e, s, spec, out, table=table, tables=tables, force=force,
                          reported=reported)
    typer.echo(f"wrote {result.summary_path} ({len(result.computed)} computed, "
               f"{len(result.reused)} reused)")
    if table_path is not None:
        typer.echo(f"wrote {table_path}")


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


def interrupt_line(e: KeyboardInterrupt, s: Spec, spec_arg: Path, out: Optional[Path], *,
                   table: bool, tables: Optional[Path], force: bool) -> str:
    """``interrupted: K of N cases kept in DIR/cases; resume with: mmx sweep SPEC ...``"""
    from pipeline.runner import SweepInterrupted, default_out
    from pipeline.store import case_path

    if isinstance(e, SweepInterrupted):
        out_dir, kept, total, forced = e.out_dir, len(e.kept), e.total, e.forced
    else:  # before or after the cases ran (cluster start, table): count the files
        out_dir = Path(out) if out is not None else default_out(s)
        kept = sum(case_path(out_dir, c).exists() for c in s.cases())
        total, forced = s.n_cases, force
    cmd = ["mmx", "sweep", str(spec_arg)]
    if out is not None:
        cmd += ["--out", str(out)]
    if table:
        cmd += ["--table"] + (["--tables", str(tables)] if tables is not None else [])
    if forced:
        cmd += ["--force"]
    return (f"interrupted: {kept} of {total} cases kept in {out_dir / 'cases'}; "
            f"resume with: {shlex.join(cmd)}")


def _report_interrupt(e: KeyboardInterrupt, s: Spec, spec_arg: Path, out: Optional[Path], *,
                      table: bool, tables: Optional[Path], force: bool,
                      reported: bool = False) -> None:
    """Print the one line of an interrupted sweep (unless ``reported``) and exit with
    :data:`INTERRUPTED`; at once (:func:`_hard_exit`) if a case thread is still busy."""
    import signal
    import threading

    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if in_main else None
    try:
        if not reported:
            typer.echo(interrupt_line(e, s, spec_arg, out, table=table, tables=tables,
                                      force=force), err=True)
        abandoned = getattr(e, "abandoned", None)
        if abandoned is not None and abandoned.is_alive():
            _hard_exit(INTERRUPTED)
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    raise typer.Exit(INTERRUPTED)
