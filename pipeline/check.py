"""``mmx check``: recompute the cases of stored tables and compare with the stored values.

For each ``<tables>/<name>.csv`` the spec is found from the table header, its sha256 is
compared with the recorded one, and the cases are recomputed with
:func:`pipeline.runner.run_case` (in memory; nothing is written). By default only the
*fast subset* is recomputed: the cases for which the scene's ``is_fast(case)`` is true
(e.g. ``n <= 80`` for the derivatives scene); ``all_cases=True`` recomputes every row.

Comparison: integer and boolean values and text exactly; other numbers with
``|new - stored| <= atol + rtol * |stored|`` using the scene's ``rtol``/``atol``
(default rtol = 1e-6, atol = 0); NaN equals NaN. Timing columns are never compared.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.runner import run_case
from pipeline.scenes import SCENES
from pipeline.spec import SpecError, load_spec
from pipeline.tables import DEFAULT_TABLES, TableError, flat_values, fmt_value, read_table

__all__ = ["Mismatch", "TableCheck", "CheckReport", "check_table", "check_tables",
           "find_spec", "format_report"]


@dataclass
class Mismatch:
    """One difference: a row (``label``), a column, stored and recomputed text."""

    label: str
    column: str
    stored: str
    recomputed: str
    detail: str = ""

    def __str__(self) -> str:
        s = f"{self.label}: {self.column}: stored {self.stored}, recomputed {self.recomputed}"
        return s + (f" ({self.detail})" if self.detail else "")


@dataclass
class TableCheck:
    """Outcome for one table.

    Attributes:
        path: the table.
        spec: the spec path used ("" if not found).
        rtol, atol: tolerance used.
        n_rows, n_checked: rows in the table / rows recomputed.
        ignored: timing columns not compared.
        problems: reasons the table could not be checked at all (spec missing/changed...).
        mismatches: value differences.
    """

    path: Path
    spec: str = ""
    rtol: float = 0.0
    atol: float = 0.0
    n_rows: int = 0
    n_checked: int = 0
    subset: str = "fast"
    ignored: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    mismatches: list[Mismatch] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems and not self.mismatches


@dataclass
class CheckReport:
    tables: list[TableCheck]

    @property
    def ok(self) -> bool:
        return all(t.ok for t in self.tables)


def find_spec(recorded: str, table_path: Path) -> Path | None:
    """Locate the spec named in a table header: as given (absolute or relative to the
    working directory), else relative to each folder above the table."""
    p = Path(recorded)
    if p.is_absolute():
        return p if p.is_file() else None
    for base in (Path.cwd(), *Path(table_path).resolve().parents):
        if (base / p).is_file():
            return base / p
    return None


def _numeric(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def _compare(stored: str, value: object, rtol: float, atol: float) -> str | None:
    """None if equal within tolerance, else a short explanation."""
    if isinstance(value, np.ndarray):
        value = value.item()
    if isinstance(value, np.generic):
        value = value.item()
    new_text = fmt_value(value)
    if not isinstance(value, float):  # bool, int, text: exact
        return None if new_text == stored else "exact comparison"
    old = _numeric(stored)
    if old is None:
        return "stored value is not a number"
    if math.isnan(old) and math.isnan(value):
        return None
    if math.isinf(old) or math.isinf(value):
        return None if old == value else "infinite value differs"
    diff = abs(value - old)
    if diff <= atol + rtol * abs(old):
        return None
    rel = diff / abs(old) if old else math.inf
    return f"relative difference {rel:.3g} > rtol"


def check_table(path: str | Path, all_cases: bool = False) -> TableCheck:
    """Recompute and compare one table (see module docstring)."""
    path = Path(path)
    res = TableCheck(path, subset="all" if all_cases else "fast")
    try:
        table = read_table(path)
    except TableError as e:
        res.problems.append(str(e))
        return res
    res.n_rows = len(table.rows)
    spec_file = find_spec(table.header["spec"], path)
    if spec_file is None:
        res.problems.append(f"spec {table.header['spec']!r} named in the header not found")
        return res
    res.spec = str(spec_file)
    try:
        spec = load_spec(spec_file)
    except SpecError as e:
        res.problems.append(str(e))
        return res
    scene = SCENES[spec.scene]
    res.rtol, res.atol = scene.rtol, scene.atol
    if spec.sha256 != table.header["spec_sha256"]:
        res.problems.append(
            f"spec {spec_file} changed since the table was written (sha256 "
            f"{table.header['spec_sha256'][:12]}... recorded, {spec.sha256[:12]}... now); "
            f"rerun `mmx sweep {spec_file} --table` to regenerate it")
        return res
    keys = list(spec.dims)
    if table.columns[: len(keys)] != keys:
        res.problems.append(f"columns {table.columns[:len(keys)]} do not start with the "
                            f"swept keys {keys}")
        return res
    value_cols = table.columns[len(keys):]
    res.ignored = [c for c in value_cols
                   if c in table.timing or ((m := scene.meta(c.partition("@")[0])) is not None and m.timing)]
    rows = {tuple(r[: len(keys)]): r for r in table.rows}
    seen = set()
    for case in spec.iter_cases():
        label = ", ".join(f"{k}={fmt_value(v)}" for k, v in case.coords.items()) or "(single case)"
        key = tuple(fmt_value(case.coords[k]) for k in keys)
        seen.add(key)
        row = rows.get(key)
        if row is None:
            res.mismatches.append(Mismatch(label, "(row)", "missing", "expected"))
            continue
        if not (all_cases or scene.is_fast(dict(case.params))):
            continue
        ds = run_case(spec.scene, case.params)
        res.n_checked += 1
        values = flat_values(ds)
        scalars = set(values)
        for col, stored in zip(value_cols, row[len(keys):]):
            if col in res.ignored:
                continue
            if col not in scalars:
                res.mismatches.append(Mismatch(label, col, stored, "(not produced)"))
                continue
            why = _compare(stored, values[col], res.rtol, res.atol)
            if why:
                res.mismatches.append(Mismatch(label, col, stored, fmt_value(values[col]),
                                               why))
        for col in sorted(scalars - set(value_cols)):
            res.mismatches.append(Mismatch(label, col, "(no column)", fmt_value(values[col]),
                                           "variable not in the table"))
    for key in rows:
        if key not in seen:
            label = ", ".join(f"{k}={v}" for k, v in zip(keys, key))
            res.mismatches.append(Mismatch(label, "(row)", "present", "not in the spec"))
    return res


def check_tables(tables_dir: str | Path | None = None, all_cases: bool = False,
                 progress=None) -> CheckReport:
    """Check every ``*.csv`` table in ``tables_dir`` (default ``results/tables``)."""
    folder = Path(tables_dir) if tables_dir is not None else DEFAULT_TABLES
    if not folder.is_dir():
        raise TableError(f"tables folder {folder} does not exist")
    out = []
    for p in sorted(folder.glob("*.csv")):
        if progress:
            progress(p)
        out.append(check_table(p, all_cases=all_cases))
    return CheckReport(out)


def format_report(report: CheckReport, max_lines: int = 50) -> str:
    """Readable text of a report: one block per table, mismatches as a diff."""
    if not report.tables:
        return "no tables to check"
    lines = []
    for t in report.tables:
        status = "OK" if t.ok else "FAILED"
        tol = f"rtol = {t.rtol:g}, atol = {t.atol:g}" if t.spec else ""
        which = "all rows" if t.subset == "all" else "fast subset; --all for every row"
        lines.append(f"{status}: {t.path}: recomputed {t.n_checked} of {t.n_rows} rows "
                     f"({which}){', ' + tol if tol else ''}"
                     f"{'; timing columns not compared: ' + ', '.join(t.ignored) if t.ignored else ''}")
        for p in t.problems:
            lines.append(f"  ! {p}")
        for m in t.mismatches[:max_lines]:
            lines.append(f"  - {m}")
        if len(t.mismatches) > max_lines:
            lines.append(f"  ... and {len(t.mismatches) - max_lines} more mismatches")
    return "\n".join(lines)

