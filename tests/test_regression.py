"""CI regression: recompute the fast subset of every stored error table and compare.

The tables in ``results/tables`` are written by ``mmx sweep --table`` (never by hand);
this is ``mmx check`` run as a test: every fast case (or, in a table without one, its
cheapest case) is recomputed in-process and each non-timing column compared with the
scene's stated tolerance (derivatives: rtol 1e-6, widened per row by its recorded
condition number; convection and stability: rtol 1e-5). A table of which nothing was
recomputed fails (NOT VERIFIED): a check that compared nothing is no guard.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.check import CheckReport, Recomputed, check_table, format_report

ROOT = Path(__file__).resolve().parents[1]
TABLES = sorted((ROOT / "results" / "tables").glob("*.csv"))


@pytest.fixture(scope="module")
def recomputed():
    """The cases recomputed for the tables checked so far: a case several tables hold (the
    stability tables share rows, fig1a and methods too) is computed once."""
    return Recomputed()


@pytest.mark.skipif(not TABLES, reason="no stored tables")
@pytest.mark.parametrize("table", TABLES, ids=[t.stem for t in TABLES])
def test_stored_table_has_not_drifted(table, monkeypatch, recomputed):
    monkeypatch.chdir(ROOT)  # spec paths in the table headers are relative to the checkout
    res = check_table(table, recomputed=recomputed)
    assert res.n_checked > 0, format_report(CheckReport([res]))
    assert res.status == "OK", format_report(CheckReport([res]))
