"""``mmx``: the command line. Each command parses its arguments and calls one pipeline
function that returns data; errors in user input exit with code 2 and one paragraph.

Extra scenes (e.g. for tests) can be made visible with ``MMX_EXTRA_SCENES`` (see
:mod:`pipeline.registry`).
"""
from __future__ import annotations

import json
import math
import os
import re
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from pipeline.spec import Spec, SpecError, load_spec
from pipeline.store import OutputError, StoreError, ensure_writable

app = typer.Typer(
    name="mmx",
    help="Experiment pipeline of mmx: run parameter sweeps from TOML specs into NetCDF, "
         "draw figures and keep regression tables.\n\n"
         "Typical use: `mmx validate SPEC`, `mmx sweep SPEC --table`, `mmx plot "
         "results/runs/NAME`, `mmx check`. Extra scene modules can be loaded with the "
         "environment variable MMX_EXTRA_SCENES (module names or .py paths, separated "
         "by ':').",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
    rich_markup_mode=None,
)

USER_ERRORS = (SpecError, OutputError, StoreError)

from pipeline.cli_bench import bench_app  # noqa: E402  (after app: the sub-app of `mmx bench`)

app.add_typer(bench_app, name="bench")


def _version_callback(value: bool) -> None:
    if value:
        from pipeline.provenance import mmx_version

        typer.echo(f"mmx {mmx_version()}")
        raise typer.Exit()


@app.callback()
def _main(version: bool = typer.Option(False, "--version", is_eager=True,
                                       callback=_version_callback,
                                       help="Print the version of mmx and exit.")) -> None:
    pass


def _err_console() -> Console:
    return Console(stderr=True, highlight=False, soft_wrap=True)


def _fail(e: Exception, code: int = 2) -> None:
    typer.echo(f"mmx: error: {e}", err=True)
    raise typer.Exit(code)


@dataclass
class Validation:
    """Result of :func:`validate`: the spec, its case count and the scene's warnings."""

    spec: Spec
    n_cases: int
    warnings: list[str]


def validate(path: str | Path) -> Validation:
    """Load and check a spec without running it (raises :class:`SpecError`)."""
    spec = load_spec(path)
    warnings = list(spec.scene_obj.warnings(spec))
    return Validation(spec, spec.n_cases, warnings)


@app.command("validate")
def validate_cmd(spec: Path = typer.Argument(..., help="Spec file (TOML).", show_default=False,
                                         metavar="SPEC")
                 ) -> None:
    """Check SPEC without running it: print the scene's warnings and the number of cases.

    A bad spec exits with code 2 and one paragraph naming the file, the key and what is
    allowed; nothing is written.
    """
    try:
        v = validate(spec)
    except USER_ERRORS as e:
        _fail(e)
    for w in v.warnings:
        typer.echo(f"warning: {w}")
    dims = " x ".join(f"{k}[{len(vals)}]" for k, vals in v.spec.sweep.items()) or "no swept keys"
    typer.echo(f"{spec}: OK: name {v.spec.name!r}, scene {v.spec.scene!r}, "
               f"{v.n_cases} cases ({dims})")


@app.command("sweep")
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
        _fail(ValueError("give either --workers or --scheduler, not both"))
    if workers is not None and workers < 1:
        _fail(ValueError(f"--workers must be a whole number >= 1, not {workers} "
                         "(leave it out to run every case in this process)"))
    if scheduler is not None and not scheduler.strip():
        _fail(ValueError("--scheduler needs an address such as tcp://HOST:8786"))
    try:
        s = load_spec(spec)
    except USER_ERRORS as e:
        _fail(e)
    for w in s.scene_obj.warnings(s):  # as `mmx validate` prints them; the sweep still runs
        typer.echo(f"warning: {w}", err=True)
    progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                        MofNCompleteColumn(), TimeElapsedColumn(),
                        TextColumn("{task.fields[case]}"), console=_err_console())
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
        _fail(e)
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


@app.command("table")
def table_cmd(
    run: Path = typer.Argument(..., help="Run folder or summary .nc file.", show_default=False,
                              metavar="DIR_OR_FILE"),
    tables: Optional[Path] = typer.Option(None, "--tables",
                                          help="Tables folder [default: results/tables]."),
) -> None:
    """Write the regression table <tables>/<name>.csv from a stored summary.

    Tables are written only by mmx: comment lines record the spec path, its sha256 and
    the mmx version; columns are the swept keys and the scalar data variables.
    """
    from pipeline.tables import write_table

    try:
        path = write_table(run, tables)
    except USER_ERRORS as e:
        _fail(e)
    typer.echo(f"wrote {path}")


@app.command("plot")
def plot_cmd(
    run: Path = typer.Argument(..., help="Run folder or summary .nc file.", show_default=False,
                              metavar="DIR_OR_FILE"),
    out: Optional[Path] = typer.Option(
        None, "--out", "-o",
        help="Figure folder [default: DIR/figures for a run folder DIR, <folder of the "
             "file>/figures for a summary file]. The committed figures are rewritten only "
             "with an explicit --out results/figures."),
) -> None:
    """Regenerate the figures of a run from its NetCDF summary alone (PNG and PDF).

    By default the figures go next to the run (DIR/figures/), so plotting a scratch run
    leaves the checkout's results/figures/ untouched.
    """
    from pipeline.plots import make_figures

    try:
        paths = make_figures(run, out)
    except USER_ERRORS as e:
        _fail(e)
    for p in paths:
        typer.echo(f"wrote {p}")


@app.command("check")
def check_cmd(
    names: Optional[list[str]] = typer.Argument(
        None, metavar="[TABLE]...", show_default=False,
        help="Check only these tables (names such as fig1a) [default: every table]."),
    tables: Optional[Path] = typer.Option(None, "--tables",
                                          help="Tables folder [default: results/tables]."),
    all_cases: bool = typer.Option(False, "--all",
                                   help="Recompute every row, not only the fast subset."),
) -> None:
    """Recompute the stored tables' cases and compare with the stored values.

    By default only the fast subset is recomputed: the cases the scene declares cheap
    (Scene.is_fast, e.g. n <= 80 for the derivatives scene) or, in a table without one,
    its cheapest case, so every table is guarded; --all recomputes every row. Numbers
    are compared with the scene's relative tolerance (printed; default rtol = 1e-6; an
    error of the derivatives scene also within its row's recorded rounding floor
    round_<t>, a largest eigenvalue of the stability scene within 1e-9 of the spectrum's
    size), integers and text exactly; timing columns are never compared. Each table
    is OK, FAILED or NOT VERIFIED (nothing recomputed). Exit code 1 and a diff unless
    every table is OK.
    """
    from pipeline.check import check_tables, format_report

    try:
        report = check_tables(tables, all_cases=all_cases, names=names,
                              progress=lambda p: typer.echo(f"checking {p} ...", err=True))
    except USER_ERRORS as e:
        _fail(e)
    typer.echo(format_report(report))
    if not report.ok:
        raise typer.Exit(1)


def toml_value(value) -> str:
    """``value`` spelled as in a TOML spec: ``true``/``false``, strings in double quotes,
    lists in brackets, floats as TOML reads them back (``1e-05``, ``inf``, ``nan``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)  # shortest round-trip form: 0.00025, 100000.0, 1e-05, 1e+20
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return str(value)


_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`(?:([^`<]*?)\s*<[^`>]*>|~?(?:[\w.]*\.)?([^`]*))`")


def plain_text(text: str) -> str:
    """Docstring text without reStructuredText markup: ``code`` -> code,
    :func:`~pkg.name` -> name, `x` -> x."""
    text = _ROLE.sub(lambda m: m.group(1) if m.group(1) is not None else m.group(2), text)
    text = re.sub(r"``([^`]*)``", r"\1", text)
    return re.sub(r"`([^`]*)`", r"\1", text)


def _toml_quotes(text: str) -> str:
    """Single-quoted words of a description ('poly:D') in TOML's double quotes."""
    return re.sub(r"'([^'\s][^']*)'", r'"\1"', text)


def _accepts(p) -> str:
    """What parameter ``p`` accepts, with choices spelled as TOML values."""
    if list in p.types:
        from pipeline.scene import _type_words

        text = "a list of " + (_type_words(p.item_type) if p.item_type else "values")
        if p.choices:
            text += " from " + ", ".join(toml_value(c) for c in p.choices)
    elif p.choices:
        text = "one of " + ", ".join(toml_value(c) for c in p.choices)
    else:
        from pipeline.scene import _type_word

        text = _type_word(p.types)
    extra = _toml_quotes(getattr(p.check, "allowed", "") if p.check else "")
    if not extra:
        return text
    # "an integer >= 2", "a number in [0.0, 0.5]", but "a string: "sinsin" or "poly:D""
    glue = " " if re.match(r"[<>=]|in [\[(]", extra) else ": "
    return f"{text}{glue}{extra}"


def scene_summary(name: str, scene) -> str:
    """First line of a scene's docstring (or its module's), as plain text."""
    doc = (type(scene).__doc__ or sys.modules[type(scene).__module__].__doc__ or "").strip()
    first = plain_text(doc.splitlines()[0]) if doc else ""
    return re.sub(rf"^Scene {re.escape(name)}:\s*", "", first)


def scene_help(name: str, scene) -> str:
    """The text of ``mmx scenes NAME``: every parameter, its default as a TOML value, what
    it accepts and its description."""
    lines = [f"{name}: {scene_summary(name, scene)}",
             "Parameters (a key goes under [params] with one value, or under [sweep] with a "
             "list of values); defaults as TOML values:"]
    for p in scene.params.values():
        head = f"{p.name} (required)" if p.required else f"{p.name} = {toml_value(p.default)}"
        if not p.sweepable:
            head += "   (not sweepable: [params] only)"
        doc = plain_text(p.doc)
        lines.append(f"  {head}")
        lines.append(f"      {doc + '; ' if doc else ''}{_accepts(p)}")
    return "\n".join(lines)


@app.command("scenes")
def scenes_cmd(name: Optional[str] = typer.Argument(None, help="Show one scene's parameters.")
               ) -> None:
    """List the registered scenes, or the parameters of one scene (plain text; defaults
    spelled as in a TOML spec)."""
    from pipeline.registry import SCENES, unknown_scene_message

    if name is None:
        for key, scene in sorted(SCENES.items()):
            typer.echo(f"{key}: {scene_summary(key, scene)}")
        return
    if name not in SCENES:
        _fail(ValueError(unknown_scene_message(name, SCENES)))
    typer.echo(scene_help(name, SCENES[name]))


def main() -> None:  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
