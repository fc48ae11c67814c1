"""``mmx``: the command line. Each command parses its arguments and calls one pipeline
function that returns data; errors in user input exit with code 2 and one paragraph.

This module is the application (``pipeline.cli:app``, the ``mmx`` entry point) and its
small commands (``validate``, ``table``, ``plot``, ``check``, ``scenes``); ``mmx sweep``
is in :mod:`pipeline.cli_sweep`, ``mmx bench`` in :mod:`pipeline.cli_bench`, the text of
``mmx scenes`` in :mod:`pipeline.scene_text`.

Extra scenes (e.g. for tests) can be made visible with ``MMX_EXTRA_SCENES`` (see
:mod:`pipeline.registry`).
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Optional

import typer

from pipeline.cli_common import fail, plural, user_errors
from pipeline.cli_sweep import INTERRUPTED, sweep_cmd

if TYPE_CHECKING:  # pragma: no cover
    from pipeline.spec import Spec

__all__ = ["app", "main", "validate", "Validation", "USER_ERRORS", "INTERRUPTED", "interrupt_line",
           "plain_text", "scene_help", "scene_summary", "toml_value"]

# Names re-exported lazily (PEP 562): importing this module, which `mmx --help` and
# `mmx --version` do, loads neither the scenes nor xarray (tests/pipeline/test_cli.py checks it).
_LAZY = {"USER_ERRORS": "pipeline.cli_common", "interrupt_line": "pipeline.cli_sweep",
         "plain_text": "pipeline.scene_text", "scene_help": "pipeline.scene_text",
         "scene_summary": "pipeline.scene_text", "toml_value": "pipeline.scene_text"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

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


@dataclass
class Validation:
    """Result of :func:`validate`: the spec, its case count and the scene's warnings."""

    spec: Spec
    n_cases: int
    warnings: list[str]


def validate(path: str | Path) -> Validation:
    """Load and check a spec without running it (raises :class:`SpecError`)."""
    from pipeline.spec import load_spec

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
    except user_errors() as e:
        fail(e)
    for w in v.warnings:
        typer.echo(f"warning: {w}")
    dims = " x ".join(f"{k}[{len(vals)}]" for k, vals in v.spec.sweep.items()) or "no swept keys"
    typer.echo(f"{spec}: OK: name {v.spec.name!r}, scene {v.spec.scene!r}, "
               f"{plural(v.n_cases, 'case')} ({dims})")


app.command("sweep")(sweep_cmd)  # here: the commands are listed in this order


@app.command("table")
def table_cmd(
    run: Path = typer.Argument(..., help="Run folder or summary .nc file.", show_default=False,
                              metavar="DIR_OR_FILE"),
    out: Optional[Path] = typer.Option(
        None, "--out", "-o", metavar="FILE", show_default=False,
        help="Write the whole table (every column, full precision) as CSV to FILE (a folder: "
             "FILE/<name>.csv) instead of printing it. Not into the checkout's results/tables "
             "for a spec outside its experiments/."),
    columns: Optional[list[str]] = typer.Option(
        None, "--columns", "-c", metavar="PATTERN", show_default=False,
        help="Show the columns matching PATTERN (shell-style: 'nu_*', 'err_T@*', '*'); "
             "repeat for more [default: the scene's headline columns, the errors err_* (and a "
             "material's label_error), at the last output time]."),
) -> None:
    """Print the table of a stored summary: one row per case, the swept keys and the main
    numeric columns (to 3 digits).

    Nothing is written unless --out FILE is given. The stored tables results/tables/*.csv
    that `mmx check` and the tests recompute are written by `mmx sweep SPEC --table` of a
    spec in the checkout's experiments/.
    """
    from pipeline.tables import table_folder, table_text, write_table

    try:
        if out is None:
            typer.echo(table_text(run, columns))
            return
        from pipeline.store import open_summary

        ds = open_summary(run)
        folder = out if out.is_dir() else out.parent
        table_folder(ds.attrs.get("spec_path") or None, folder, run)  # refuses results/tables
        path = write_table(ds, out)
    except user_errors() as e:
        fail(e)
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
    leaves the checkout's results/figures/ untouched. A figure the summary cannot give
    (one that needs a key the sweep did not vary, or a variable it did not record) is skipped with one line saying
    why; the others are still written.
    """
    from pipeline.plots import make_figures

    skipped: list[str] = []
    try:
        paths = make_figures(run, out, skipped=skipped)
    except user_errors() as e:
        fail(e)
    for p in paths:
        typer.echo(f"wrote {p}")
    for note in skipped:
        typer.echo(f"skipped {note}")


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
    except user_errors() as e:
        fail(e)
    typer.echo(format_report(report))
    if not report.ok:
        raise typer.Exit(1)


@app.command("scenes")
def scenes_cmd(name: Optional[str] = typer.Argument(None, help="Show one scene's parameters.")
               ) -> None:
    """List the registered scenes, or the parameters of one scene (plain text; defaults
    spelled as in a TOML spec)."""
    from pipeline.registry import SCENES, unknown_scene_message
    from pipeline.scene_text import scene_help, scene_summary

    if name is None:
        for key, scene in sorted(SCENES.items()):
            typer.echo(f"{key}: {scene_summary(key, scene)}")
        return
    if name not in SCENES:
        fail(ValueError(unknown_scene_message(name, SCENES)))
    typer.echo(scene_help(name, SCENES[name]))


def main() -> None:  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
