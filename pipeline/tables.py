"""Stored error tables ``results/tables/<name>.csv``, written only by mmx; a summary as text.

The checkout's ``results/tables`` are recomputed by ``pytest`` (tests/test_regression.py)
and ``mmx check``, so only a spec of the checkout's ``experiments/`` writes there
(:func:`table_folder`: ``mmx sweep --table`` of any other spec writes the table next to
its run); the header names the spec relative to the checkout. ``mmx table DIR`` prints a
summary's main columns (:func:`table_text`) and writes a CSV only when asked to.

A table is a CSV file whose first lines are ``# key: value`` comments recording where it
came from (spec path, spec sha256, mmx version, ...), followed by a header row and one row
per case in the spec's cartesian order. Columns: the swept keys, then every data variable
of the summary that has no dimension besides the swept keys. Floats are written with
``repr`` (shortest text that reads back to the same double), so nothing is lost.

``mmx check`` reads the header to find the spec, recomputes cases and compares
(:mod:`pipeline.check`).
"""
from __future__ import annotations

import csv
import fnmatch
import io
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from pipeline.provenance import mmx_version, utc_now
from pipeline.store import OutputError, StoreError, ensure_writable, open_summary

__all__ = ["DEFAULT_TABLES", "default_tables", "checkout", "spec_in_checkout", "table_folder",
           "write_table", "table_text", "read_table", "Table", "fmt_value", "table_columns",
           "flat_values", "TABLE_DIMS", "TableError"]

DEFAULT_TABLES = Path("results") / "tables"
MAGIC = "# mmx table"
HEADER_KEYS = ("name", "scene", "spec", "spec_sha256", "mmx_version", "git_commit", "date",
               "timing_columns")


class TableError(StoreError):
    """A table file is missing or malformed."""


def _plain(v: Any) -> Any:
    """A numpy scalar or 0-d array as the Python value it holds; anything else as it is."""
    if isinstance(v, np.ndarray) and v.ndim == 0:
        v = v.item()
    if isinstance(v, np.generic):
        v = v.item()
    return v


def fmt_value(v: Any) -> str:
    """Canonical text of one cell: ``true``/``false``, ints as is, floats by ``repr``."""
    v = _plain(v)
    if isinstance(v, bytes):
        v = v.decode()
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    return str(v)


#: non-swept dims whose values become separate columns (``err_T@time=0.1``)
TABLE_DIMS = ("time",)


def flat_values(ds: xr.Dataset, keys: list[str] | tuple[str, ...] = ()) -> dict[str, Any]:
    """Every table cell of one case: scalars by name, and variables along one of
    :data:`TABLE_DIMS` as ``<var>@<dim>=<value>`` (``ds`` must not carry the swept dims)."""
    out: dict[str, Any] = {}
    for v in ds.data_vars:
        da = ds[v]
        dims = [d for d in da.dims if d not in keys]
        if not dims:
            out[str(v)] = da.values
        elif len(dims) == 1 and dims[0] in TABLE_DIMS and dims[0] in ds.coords:
            for i, c in enumerate(ds[dims[0]].values):
                out[f"{v}@{dims[0]}={fmt_value(c)}"] = da.isel({dims[0]: i}).values
    return out


def table_columns(ds: xr.Dataset) -> tuple[list[str], list[str]]:
    """(swept keys, value columns) of a summary: scalar variables along the swept keys,
    and variables with one extra dim of :data:`TABLE_DIMS` flattened to one column per value."""
    keys = json.loads(ds.attrs.get("swept_keys", "[]"))
    cols = []
    for v in ds.data_vars:
        dims = [d for d in ds[v].dims if d not in keys]
        if not dims:
            cols.append(str(v))
        elif len(dims) == 1 and dims[0] in TABLE_DIMS and dims[0] in ds.coords:
            cols.extend(f"{v}@{dims[0]}={fmt_value(c)}" for c in ds[dims[0]].values)
    return keys, cols


def _cell(ds: xr.Dataset, col: str, keys: list[str], index: tuple[int, ...]) -> Any:
    var, _, extra = col.partition("@")
    da = ds[var]
    sel = {k: index[keys.index(k)] for k in keys if k in da.dims}
    if extra:
        dim, _, value = extra.partition("=")
        pos = [fmt_value(c) for c in ds[dim].values].index(value)
        sel[dim] = pos
    return da.isel(sel).values


def checkout() -> Path | None:
    """The checkout of mmx these modules were imported from (the folder holding
    ``pipeline/``, ``experiments/`` and ``pyproject.toml``), or None for an installed copy."""
    root = Path(__file__).resolve().parent.parent
    if (root / "pyproject.toml").is_file() and (root / "experiments").is_dir():
        return root
    return None


def default_tables() -> Path:
    """The stored tables: ``results/tables`` of the checkout (else of the working directory)."""
    root = checkout()
    if root is None:
        return DEFAULT_TABLES
    folder = root / DEFAULT_TABLES
    try:  # as the user would type it, when run from the checkout
        return folder.relative_to(Path.cwd().resolve())
    except ValueError:
        return folder


def _below(path: Path, folder: Path) -> bool:
    try:
        path.resolve().relative_to(folder.resolve())
        return True
    except ValueError:
        return False


def spec_in_checkout(spec_path: str | Path | None) -> bool:
    """Whether the spec file lies in the checkout's ``experiments/`` (only those specs
    write the stored tables ``results/tables``)."""
    root = checkout()
    return bool(spec_path) and root is not None and _below(Path(spec_path), root / "experiments")


def _display_path(p: str) -> str:
    """``p`` relative to the checkout if it lies in it, else relative to the working
    directory if it lies below it, else absolute (``mmx check`` looks a relative path up
    from the working directory and from every folder above the table)."""
    if not p:
        return ""
    path = Path(p).resolve()
    for base in (checkout(), Path.cwd()):
        if base is not None and _below(path, base):
            return path.relative_to(base.resolve()).as_posix()
    return path.as_posix()


def table_folder(spec_path: str | Path | None, tables: str | Path | None,
                 run_dir: str | Path) -> Path:
    """Where ``mmx sweep --table`` writes ``<name>.csv``, decided before the sweep runs.

    * ``tables`` given: that folder, unless it is the checkout's ``results/tables`` and the
      spec is not in the checkout's ``experiments/`` (:class:`OutputError`: those tables
      are recomputed by ``pytest`` and ``mmx check``, so a run of one's own must not land
      there);
    * a spec in ``experiments/``: the checkout's ``results/tables``;
    * any other spec: the run folder itself, next to ``summary.nc``.
    """
    if tables is not None:
        folder = Path(tables)
        stored = default_tables()
        if folder.resolve() == stored.resolve() and not spec_in_checkout(spec_path):
            raise OutputError(
                f"{folder} holds the checkout's stored tables, which `pytest` and `mmx check` "
                f"recompute; only a spec in {checkout() / 'experiments' if checkout() else 'experiments/'} "
                f"writes there, and {spec_path or 'this spec'} is not one. Leave out --tables to "
                f"write the table next to the run ({Path(run_dir)}), or give another folder.")
        return folder
    if spec_in_checkout(spec_path):
        return default_tables()
    return Path(run_dir)


def _select(columns: list[str], patterns: list[str] | None, timing: set[str],
            numeric: set[str], headline: tuple[str, ...] = ("err_*",)) -> list[str]:
    """The value columns :func:`table_text` shows (see there)."""
    if patterns:
        return [c for c in columns if any(fnmatch.fnmatchcase(c, p) for p in patterns)]
    shown = [c for c in columns if c not in timing and c in numeric]
    errors = [c for c in shown if any(fnmatch.fnmatchcase(c.partition("@")[0], p) for p in headline)]
    if errors:
        shown = errors
    last: dict[str, str] = {}  # a variable along time: its last output time only
    for c in shown:
        last[c.partition("@")[0]] = c
    return [c for c in shown if last[c.partition("@")[0]] == c]


def _text_cell(v: Any) -> str:
    v = _plain(v)
    if isinstance(v, float):
        return f"{v:.3g}"
    return fmt_value(v)


def table_text(summary: str | Path | xr.Dataset, columns: list[str] | None = None) -> str:
    """A stored summary as aligned text for the terminal (``mmx table DIR``).

    Rows are the cases (the swept keys first); the value columns are those matching one
    of the ``fnmatch`` patterns ``columns``, by default the scene's headline columns
    (:attr:`pipeline.scene.Scene.headline`: the errors ``err_*``, and a convection run's
    ``label_error``; a variable along time at its last output time only) or, in a summary
    without any, every numeric column but the timings. Numbers to 3 significant digits; a last line names the
    columns left out.
    """
    ds = summary if isinstance(summary, xr.Dataset) else open_summary(summary)
    keys, cols = table_columns(ds)
    timing = set(_timing_columns(ds, cols))
    shape = tuple(ds.sizes[k] for k in keys)
    coord_vals = {k: ds[k].values for k in keys}
    indices = list(np.ndindex(*shape))
    cells = {c: [_cell(ds, c, keys, i) for i in indices] for c in cols}
    numeric = {c for c, vs in cells.items()
               if all(np.asarray(v).dtype.kind in "iuf" for v in vs)}
    from pipeline.registry import SCENES

    scene = SCENES.get(ds.attrs.get("scene", ""))
    shown = _select(cols, columns, timing, numeric, scene.headline if scene is not None else ("err_*",))
    head = keys + shown
    body = [[_text_cell(coord_vals[k][i]) for k, i in zip(keys, index)]
            + [_text_cell(cells[c][r]) for c in shown] for r, index in enumerate(indices)]
    right = [False] * len(keys) + [c in numeric for c in shown]
    for j, k in enumerate(keys):
        right[j] = coord_vals[k].dtype.kind in "iuf"
    widths = [max([len(h)] + [len(row[j]) for row in body]) for j, h in enumerate(head)]

    def line(cells_: list[str]) -> str:
        return "  ".join(c.rjust(w) if r else c.ljust(w) for c, w, r in zip(cells_, widths, right)).rstrip()

    spec = _display_path(str(ds.attrs.get("spec_path", "")))
    out = [f"{ds.attrs.get('title', '')} (scene {ds.attrs.get('scene', '?')}"
           f"{', spec ' + spec if spec else ''}): {len(body)} "
           f"{'case' if len(body) == 1 else 'cases'}", line(head), line(["-" * w for w in widths])]
    out += [line(row) for row in body]
    hidden = [c for c in cols if c not in shown]
    if hidden:
        listed = ", ".join(hidden[:6]) + (", ..." if len(hidden) > 6 else "")
        out.append(f"{len(hidden)} more {'column' if len(hidden) == 1 else 'columns'} ({listed}): "
                   "--columns PATTERN shows them (shell-style; --columns '*' shows all); "
                   "--out FILE writes every column as CSV")
    return "\n".join(out)


def _timing_columns(ds: xr.Dataset, columns: list[str]) -> list[str]:
    """The columns whose metadata (the scene's table, else the central one) says ``timing``."""
    from pipeline.registry import SCENES
    from pipeline.variables import VARIABLES

    scene = SCENES.get(ds.attrs.get("scene", ""))

    def meta(v: str):
        return scene.meta(v) if scene else VARIABLES.get(v)

    return [v for v in columns if (m := meta(v.partition("@")[0])) is not None and m.timing]


def write_table(summary: str | Path | xr.Dataset, path: str | Path,
                timing: list[str] | None = None) -> Path:
    """Write the table of a summary to the CSV file ``path`` (atomically); a folder
    ``path`` gets ``<path>/<name>.csv``. Returns the file written.

    ``timing`` names the timing columns (recorded in the header); by default those whose
    metadata in the scene or central table says ``timing``. Where tables go is decided by
    the caller (:func:`table_folder` for ``mmx sweep --table``).
    """
    ds = summary if isinstance(summary, xr.Dataset) else open_summary(summary)
    keys, scalars = table_columns(ds)
    if timing is None:
        timing = _timing_columns(ds, scalars)
    path = Path(path)
    if path.is_dir():
        path = path / f"{ds.attrs.get('title', 'table')}.csv"
    ensure_writable(path.parent)

    header = {
        "name": ds.attrs.get("title", ""),
        "scene": ds.attrs["scene"],
        "spec": _display_path(str(ds.attrs.get("spec_path", ""))),
        "spec_sha256": ds.attrs.get("spec_sha256", ""),
        "mmx_version": mmx_version(),
        "git_commit": ds.attrs.get("git_commit", "unknown"),
        "date": utc_now(),
        "timing_columns": " ".join(timing),
    }
    buf = io.StringIO()
    buf.write(f"{MAGIC} -- written by mmx (`mmx sweep --table`, `mmx table --out`); do not edit: "
              "`mmx check` recomputes and compares it\n")
    for k in HEADER_KEYS:
        buf.write(f"# {k}: {header[k]}\n")
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(keys + scalars)
    shape = tuple(ds.sizes[k] for k in keys)
    coord_vals = {k: ds[k].values for k in keys}
    for index in np.ndindex(*shape):
        row = [fmt_value(coord_vals[k][i]) for k, i in zip(keys, index)]
        for v in scalars:
            row.append(fmt_value(_cell(ds, v, keys, index)))
        writer.writerow(row)

    tmp = path.with_name("." + path.name + ".tmp")
    try:
        tmp.write_text(buf.getvalue())
        os.replace(tmp, path)
    except OSError as e:
        raise OutputError(f"cannot write table {path}: {e.strerror or e}") from None
    return path


@dataclass
class Table:
    """A parsed table.

    Attributes:
        path: the CSV file.
        header: the ``# key: value`` comments.
        columns: column names.
        rows: cells as text.
    """

    path: Path
    header: dict[str, str]
    columns: list[str]
    rows: list[list[str]]

    @property
    def timing(self) -> list[str]:
        return self.header.get("timing_columns", "").split()


def read_table(path: str | Path) -> Table:
    """Parse a table written by :func:`write_table`; :class:`TableError` if malformed."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise TableError(f"cannot read table {path}: {e}") from None
    lines = text.splitlines()
    if not lines or not lines[0].startswith(MAGIC):
        raise TableError(f"{path} is not an mmx table (first line must start with {MAGIC!r})")
    header: dict[str, str] = {}
    body_start = len(lines)
    for i, line in enumerate(lines[1:], start=1):
        if not line.startswith("#"):
            body_start = i
            break
        k, sep, v = line[1:].strip().partition(":")
        if sep:
            header[k.strip()] = v.strip()
    missing = [k for k in ("scene", "spec", "spec_sha256") if not header.get(k)]
    if missing:
        raise TableError(f"{path}: header lacks {', '.join(missing)}")
    body = list(csv.reader(lines[body_start:]))
    if not body:
        raise TableError(f"{path}: no column header row")
    columns, rows = body[0], body[1:]
    for n, r in enumerate(rows, start=1):
        if len(r) != len(columns):
            raise TableError(f"{path}: data row {n} has {len(r)} cells, expected {len(columns)}")
    return Table(path, header, columns, rows)
