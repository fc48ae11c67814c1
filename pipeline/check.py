"""``mmx check``: recompute the cases of stored tables and compare with the stored values.

For each ``<tables>/<name>.csv`` the spec is found from the table header, its sha256 is
compared with the recorded one, and the cases are recomputed with
:func:`pipeline.cases.run_case` (in memory; nothing is written). By default only the
*fast subset* is recomputed: the cases for which the scene's ``is_fast(case)`` is true
(e.g. ``n <= 80`` for the derivatives scene) and, in a table without any fast case, its
cheapest case by the scene's ``cost(case)`` estimate, so that every table is guarded by
at least one recomputed row; ``all_cases=True`` recomputes every row.

Outcome per table: ``OK`` (rows recomputed, all equal within tolerance), ``FAILED`` (a
difference, or the table cannot be checked: spec missing or changed, malformed file) or
``NOT VERIFIED`` (nothing was recomputed, e.g. every row needs an optional package this
machine lacks): a check that compared nothing is not a pass, and ``mmx check`` exits 1.

Comparison: integer and boolean values and text exactly; other numbers with
``|new - stored| <= atol + rtol * |stored|`` using the tolerance the scene gives for that
stored row (:meth:`pipeline.scene.Scene.tolerance`: the scene's ``rtol``/``atol``, default
rtol = 1e-6, atol = 0, widened by the derivatives scene to the rounding floor each row records for its errors,
``round_<t>``); NaN equals NaN.
Timing columns are never compared.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pipeline.cases import run_case
from pipeline.points import case_id
from pipeline.registry import SCENES
from pipeline.spec import SpecError, load_spec
from pipeline.tables import TableError, checkout, default_tables, flat_values, fmt_value, read_table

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
        subset: ``"all"``, ``"fast"`` or ``"cheapest"`` (no fast row: the cheapest one).
        seconds: wall time of the recomputation.
        widened: values compared with a tolerance other than the scene's (``"row: column"``:
            (rtol, atol)).
        skipped: rows this machine cannot recompute (an optional package missing), with why.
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
    seconds: float = 0.0
    widened: dict[str, tuple[float, float]] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    ignored: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    mismatches: list[Mismatch] = field(default_factory=list)

    @property
    def verified(self) -> bool:
        """Whether at least one row was recomputed."""
        return self.n_checked > 0

    @property
    def status(self) -> str:
        """``OK``, ``FAILED`` or ``NOT VERIFIED`` (see the module docstring)."""
        if self.problems or self.mismatches:
            return "FAILED"
        return "OK" if self.verified else "NOT VERIFIED"

    @property
    def ok(self) -> bool:
        return self.status == "OK"


@dataclass
class CheckReport:
    tables: list[TableCheck]

    @property
    def ok(self) -> bool:
        return all(t.ok for t in self.tables)


def find_spec(recorded: str, table_path: Path) -> Path | None:
    """Locate the spec named in a table header: as given (absolute or relative to the
    working directory), else relative to the checkout, else to each folder above the table."""
    p = Path(recorded)
    if p.is_absolute():
        return p if p.is_file() else None
    root = checkout()
    for base in (Path.cwd(), *([root] if root is not None else []), *Path(table_path).resolve().parents):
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
        if new_text == stored:
            return None
        if isinstance(value, int) and not isinstance(value, bool) and _numeric(stored) == value:
            return None  # an integer column that also holds NaN is written as floats ("0.0")
        return "exact comparison"
    old = _numeric(stored)
    if old is None:
        return "stored value is not a number"
    if math.isnan(old) and math.isnan(value):
        return None
    if math.isnan(old) or math.isnan(value):
        return "NaN against a number"
    if math.isinf(old) or math.isinf(value):
        return None if old == value else "infinite value differs"
    diff = abs(value - old)
    tol = atol + rtol * abs(old)
    if diff <= tol:
        return None
    rel = diff / abs(old) if old else math.inf
    return (f"relative difference {rel:.3g}; |new - stored| = {diff:.3g} > atol + rtol·|stored| "
            f"= {tol:.3g}")


def _unavailable(scene, case) -> str | None:
    """Why ``case`` cannot run on this machine (an optional package missing), or None."""
    for key, value in case.params.items():
        why = scene.unavailable_value(key, value)
        if why:
            return why
    return None


def _selected(scene, cases, all_cases: bool) -> tuple[set[str], str]:
    """Ids of the cases to recompute (among those this machine can run) and the subset's name."""
    cases = [c for c in cases if _unavailable(scene, c) is None]
    if all_cases:
        return {c.id for c in cases}, "all"
    fast = {c.id for c in cases if scene.is_fast(dict(c.params))}
    if fast or not cases:
        return fast, "fast"
    cheapest = min(cases, key=lambda c: scene.cost(dict(c.params)))
    return {cheapest.id}, "cheapest"


class Recomputed:
    """The cases recomputed so far, by scene, scene version and case id, with their values
    (:func:`pipeline.tables.flat_values`): a case that several tables hold (the stability
    tables share their baseline rows, fig1a and methods share fig1a's) is computed once
    for all of them, and so is one of cases whose equivalent parameters are equal (a grid
    method's with another start noise). Results are deterministic, so a shared value is
    the value each table would have recomputed. ``n_reused`` counts the cases taken from
    here.

    The cases run with one cache per scene, as a sweep's cases do (a reference solution, a
    lattice of exact labels), and :meth:`table` runs a table's cases in the sweep's order
    (:func:`pipeline.runner.order_cases`: those that can share are consecutive)."""

    def __init__(self):
        self._values: dict[tuple, dict] = {}
        self._caches: dict[str, dict] = {}
        self.n_reused = 0

    def table(self, spec, scene, cases) -> dict[str, dict]:
        """``{case id: values}`` of ``cases`` of ``spec``, the missing ones computed in the
        sweep's order."""
        from pipeline.runner import order_cases

        out = {}
        for case in order_cases(spec, list(cases)):
            key = (spec.scene, scene.version, case_id(spec.scene, scene.equivalent(dict(case.params))))
            if key in self._values:
                self.n_reused += 1
            else:
                self._values[key] = self._run(spec.scene, case)
            out[case.id] = self._values[key]
        return out

    def _run(self, scene_name: str, case) -> dict:
        return flat_values(run_case(scene_name, case.params, self._caches.setdefault(scene_name, {})))


def check_table(path: str | Path, all_cases: bool = False, recomputed: Recomputed | None = None) -> TableCheck:
    """Recompute and compare one table (see module docstring); ``recomputed``: the cases
    computed for other tables of the same check, reused where this table holds them."""
    path = Path(path)
    t_start = time.perf_counter()
    res = TableCheck(path, subset="all" if all_cases else "fast")
    try:
        return _check_table(path, all_cases, res, recomputed if recomputed is not None else Recomputed())
    finally:
        res.seconds = time.perf_counter() - t_start


def _check_table(path: Path, all_cases: bool, res: TableCheck, recomputed: Recomputed) -> TableCheck:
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
    cases = spec.cases()
    chosen, res.subset = _selected(scene, cases, all_cases)
    recomputed_values = recomputed.table(spec, scene, [c for c in cases if c.id in chosen and tuple(
        fmt_value(c.coords[k]) for k in keys) in rows])
    for case in cases:
        label = ", ".join(f"{k}={fmt_value(v)}" for k, v in case.coords.items()) or "(single case)"
        key = tuple(fmt_value(case.coords[k]) for k in keys)
        seen.add(key)
        row = rows.get(key)
        if row is None:
            res.mismatches.append(Mismatch(label, "(row)", "missing", "expected"))
            continue
        if case.id not in chosen:
            why = _unavailable(scene, case)
            if why:
                res.skipped.append(f"{label}: {why}")
            continue
        values = recomputed_values[case.id]
        res.n_checked += 1
        scalars = set(values)
        stored_row = dict(zip(value_cols, row[len(keys):]))
        for col, stored in stored_row.items():
            if col in res.ignored:
                continue
            if col not in scalars:
                if _absent(stored):  # a variable this case skips, NaN beside the cases that have it
                    continue
                res.mismatches.append(Mismatch(label, col, stored, "(not produced)"))
                continue
            rtol, atol = scene.tolerance(stored_row, col)
            if (rtol, atol) != (res.rtol, res.atol):
                res.widened[f"{label}: {col}"] = (rtol, atol)
            why = _compare(stored, values[col], rtol, atol)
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
                 progress=None, names: list[str] | None = None) -> CheckReport:
    """Check every ``*.csv`` table in ``tables_dir`` (default: the checkout's
    ``results/tables``, :func:`pipeline.tables.default_tables`), or only
    the tables ``names`` (table names such as ``fig1a``; an unknown name is a
    :class:`TableError` listing the tables there)."""
    folder = Path(tables_dir) if tables_dir is not None else default_tables()
    if not folder.is_dir():
        raise TableError(f"tables folder {folder} does not exist")
    paths = sorted(folder.glob("*.csv"))
    if names:
        have = {p.stem: p for p in paths}
        unknown = [n for n in names if Path(n).stem not in have]
        if unknown:
            raise TableError(f"no table {', '.join(map(repr, unknown))} in {folder}; tables there: "
                             f"{', '.join(sorted(have)) or 'none'}")
        paths = [have[Path(n).stem] for n in dict.fromkeys(names)]
    out = []
    recomputed = Recomputed()  # a case that several tables hold is computed once
    for p in paths:
        if progress:
            progress(p)
        out.append(check_table(p, all_cases=all_cases, recomputed=recomputed))
    return CheckReport(out)


def _num(x: float) -> str:
    """``1e-6``, ``0``, ``2.5e-13``: a tolerance as one writes it (no ``1e-06``)."""
    text = f"{x:.2g}"
    mantissa, e, exponent = text.partition("e")
    return f"{mantissa}e{int(exponent)}" if e else text


def _plural(count: int, word: str, words: str | None = None) -> str:
    return f"{count} {word if count == 1 else (words or word + 's')}"


def _tolerance_text(t: TableCheck) -> str:
    """``tolerance: rtol 1e-6, atol 0; 72 values (err_fxx, ...) with their row's own atol
    (...)``: what :func:`_compare` applied (``|new - stored| <= atol + rtol·|stored|``). Values
    whose row widened the atol, and values whose column has an rtol of its own, are named
    apart."""
    text = f"tolerance: rtol {_num(t.rtol)}, atol {_num(t.atol)}"
    by_atol = {k: v for k, v in t.widened.items() if v[1] != t.atol}
    by_rtol = {k: v for k, v in t.widened.items() if v[1] == t.atol}
    for group, kind in ((by_atol, "atol"), (by_rtol, "rtol")):
        if not group:
            continue
        columns = ", ".join(dict.fromkeys(k.rpartition(": ")[2] for k in group))
        if kind == "atol":
            atols = [a for _, a in group.values()]
            span = _num(min(atols)) if min(atols) == max(atols) else f"{_num(min(atols))} to {_num(max(atols))}"
            rtols = sorted({r for r, _ in group.values()} - {t.rtol})
            other = f", rtol {', '.join(map(_num, rtols))}" if rtols else ""
            text += (f"; {_plural(len(group), 'value')} ({columns}) with their row's own atol ({span}{other}, "
                     "from what the row records: a rounding floor, a spectrum's size)")
        else:
            rtols = sorted({r for r, _ in group.values()})
            text += (f"; {_plural(len(group), 'value')} ({columns}) within their column's own rtol "
                     f"({', '.join(map(_num, rtols))})")
    return text


def format_report(report: CheckReport, max_lines: int = 50) -> str:
    """Readable text of a report: one block per table, mismatches as a diff."""
    if not report.tables:
        return "no tables to check"
    lines = []
    which_text = {"all": "all rows", "fast": "fast subset; --all for every row",
                  "cheapest": "no fast row, so the cheapest one; --all for every row"}
    for t in report.tables:
        rows = "row" if t.n_rows == 1 else "rows"
        lines.append(f"{t.status}: {t.path}: recomputed {t.n_checked} of {t.n_rows} {rows} "
                     f"({which_text[t.subset]}) in {t.seconds:.1f} s")
        if t.spec and t.verified:
            lines.append(f"  {_tolerance_text(t)}")
        if t.ignored:
            lines.append(f"  timing columns not compared: {', '.join(t.ignored)}")
        if t.skipped:
            lines.append(f"  {_plural(len(t.skipped), 'row')} not recomputable here: {t.skipped[0]}"
                         + (" ..." if len(t.skipped) > 1 else ""))
        if t.status == "NOT VERIFIED" and t.spec:
            lines.append("  ! no row was recomputed, so nothing was compared")
        for p in t.problems:
            lines.append(f"  ! {p}")
        for m in t.mismatches[:max_lines]:
            lines.append(f"  - {m}")
        if len(t.mismatches) > max_lines:
            lines.append(f"  ... and {_plural(len(t.mismatches) - max_lines, 'more mismatch', 'more mismatches')}")
    return "\n".join(lines)


def _absent(stored) -> bool:
    """True for a stored cell that holds no value (empty or NaN)."""
    if stored is None:
        return True
    if isinstance(stored, str):
        text = stored.strip().lower()
        if text in ("", "nan"):
            return True
        try:
            return bool(np.isnan(float(text)))
        except ValueError:
            return False
    try:
        return bool(np.isnan(float(stored)))
    except (TypeError, ValueError):
        return False
