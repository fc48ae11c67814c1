"""Benchmark results out: the one CSV writer of ``mmx bench`` (and the median of repeated records).

Every benchmark declares the columns of its CSV, in order; :func:`write_csv` writes exactly
those, so a table's header does not depend on which rows a run happened to produce, and a
row with a column the table does not have (a misspelt key, a record that changed) is an
error before anything is written.
"""
from __future__ import annotations

import csv
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

__all__ = ["median", "write_csv"]


def median(records: Iterable[Mapping], key: str) -> float:
    """Median of ``key`` over the records that have it and where it is not NaN (NaN if none)."""
    vals = [r[key] for r in records if key in r and r[key] == r[key]]
    return float(np.median(vals)) if vals else float("nan")


def write_csv(path: str | Path, rows: Sequence[Mapping], columns: Sequence[str], *,
              optional: Iterable[str] = (), append: bool = False) -> Path:
    """Write ``rows`` to the CSV ``path`` with the header ``columns``; returns the path.

    The contract:

    * the header is ``columns``, in that order, written once: when the file is new, or
      always without ``append`` (the file is replaced);
    * with ``append`` and an existing file, its header must hold the same columns (in any
      order; rows follow the file's order), otherwise ``ValueError``: appending never
      shifts values into another column;
    * every key of a row must be a column (``ValueError`` naming the unknown ones), and
      every column not in ``optional`` must be in every row (``ValueError`` naming the
      missing ones); optional columns a row lacks are left empty;
    * the rows are checked before the file is touched: a refused call writes nothing.
    """
    columns = list(columns)
    if len(set(columns)) != len(columns):
        raise ValueError(f"repeated CSV columns: {columns}")
    known, optional = set(columns), set(optional)
    if optional - known:
        raise ValueError(f"optional columns {sorted(optional - known)} are not columns of the table")
    for i, row in enumerate(rows):
        unknown = [k for k in row if k not in known]
        missing = [c for c in columns if c not in row and c not in optional]
        if unknown or missing:
            raise ValueError(f"row {i} does not fit the columns of {path}: "
                             + "; ".join(part for part in (f"unknown {unknown}" if unknown else "",
                                                           f"missing {missing}" if missing else "") if part))
    path = Path(path)
    header = columns
    new = not (append and path.exists() and path.stat().st_size > 0)
    if not new:
        with open(path, newline="") as fh:
            header = next(csv.reader(fh), [])
        if set(header) != known or len(header) != len(columns):
            raise ValueError(f"cannot append to {path}: its columns {header} are not the table's {columns}")
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w" if new else "a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=header)
        if new:
            writer.writeheader()
        writer.writerows(rows)
    return path
