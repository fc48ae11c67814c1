"""Stored error tables ``results/tables/<name>.csv``, written only by mmx.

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

__all__ = ["DEFAULT_TABLES", "write_table", "read_table", "Table", "fmt_value",
           "table_columns", "flat_values", "TABLE_DIMS", "TableError"]

DEFAULT_TABLES = Path("results") / "tables"
MAGIC = "# mmx table"
HEADER_KEYS = ("name", "scene", "spec", "spec_sha256", "mmx_version", "git_commit", "date",
               "timing_columns")


class TableError(StoreError):
    """A table file is missing or malformed."""


def fmt_value(v: Any) -> str:
    """Canonical text of one cell: ``true``/``false``, ints as is, floats by ``repr``."""
    if isinstance(v, np.ndarray) and v.ndim == 0:
        v = v.item()
    if isinstance(v, np.generic):
        v = v.item()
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


def _display_path(p: str) -> str:
    """``p`` relative to the working directory if it lies below it, else absolute."""
    if not p:
        return ""
    path = Path(p).resolve()
    try:
        return path.relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return path.as_posix()


def write_table(summary: str | Path | xr.Dataset, tables_dir: str | Path | None = None,
                timing: list[str] | None = None) -> Path:
    """Write ``<tables_dir>/<name>.csv`` (default ``results/tables``) from a summary.

    ``timing`` names the timing columns (recorded in the header); by default those whose
    metadata in the scene or central table says ``timing``.
    """
    ds = summary if isinstance(summary, xr.Dataset) else open_summary(summary)
    keys, scalars = table_columns(ds)
    if timing is None:
        from pipeline.registry import SCENES
        from pipeline.variables import VARIABLES

        scene = SCENES.get(ds.attrs["scene"])
        def meta(v: str):
            return scene.meta(v) if scene else VARIABLES.get(v)
        timing = [v for v in scalars if (m := meta(v.partition("@")[0])) is not None and m.timing]
    folder = ensure_writable(Path(tables_dir) if tables_dir is not None else DEFAULT_TABLES)
    path = folder / f"{ds.attrs.get('title', 'table')}.csv"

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
    buf.write(f"{MAGIC} -- written by mmx (`mmx table` / `mmx sweep --table`); do not edit: "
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
