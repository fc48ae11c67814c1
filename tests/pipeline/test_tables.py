"""Stored error tables and a summary as text (pipeline.tables): the header and columns, what
``mmx table`` prints, and where a table may be written."""
from __future__ import annotations

import json

import numpy as np
import xarray as xr

from pipeline.spec import load_spec

from support.cli import _table_setup, mmx, sweep
from support.toy import TOY_SPEC


def test_table_header_and_columns(toy_spec, tmp_path, monkeypatch):
    table = _table_setup(toy_spec, tmp_path, monkeypatch)
    lines = table.read_text().splitlines()
    header = [line for line in lines if line.startswith("#")]
    assert any(line == "# spec: toy.toml" for line in header)
    assert any(line.startswith("# spec_sha256: " + load_spec(toy_spec).sha256) for line in header)
    assert any(line.startswith("# mmx_version: ") for line in header)
    body = [line for line in lines if not line.startswith("#")]
    # variables along `time` are flattened into one column per output time
    assert body[0] == "method,a,err_u,n_fallback,time_total,series@time=0.0,series@time=0.5,series@time=1.0"
    assert body[1].startswith("plus,1,0.5,1,0.001,") and len(body) == 9
    # `mmx table DIR --out FILE` writes the same rows
    res = mmx("table", tmp_path / "run", "--out", tmp_path / "t2" / "toyrun.csv")
    assert res.exit_code == 0, res.output
    again = (tmp_path / "t2" / "toyrun.csv").read_text().splitlines()
    assert [x for x in again if not x.startswith("# date")] == [
        x for x in lines if not x.startswith("# date")]


def test_table_prints_the_swept_keys_and_the_errors_and_writes_nothing(toy_spec, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    sweep(toy_spec, tmp_path / "run")
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    res = mmx("table", tmp_path / "run")
    assert res.exit_code == 0, res.output
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before  # nothing written
    lines = res.output.splitlines()
    assert lines[0] == "toyrun (scene toy, spec toy.toml): 8 cases"
    assert lines[1].split() == ["method", "a", "err_u"]  # the errors by default
    rows = [line.split() for line in lines[3:11]]
    assert rows[0] == ["plus", "1", "0.5"] and rows[7] == ["times", "8", "0.000977"]  # 3 digits
    assert "5 more columns (n_fallback, time_total, series@time=0.0" in lines[11]
    assert "--out FILE" in lines[11]
    # --columns chooses (shell-style patterns, repeatable); a variable along time is one column per time
    res = mmx("table", tmp_path / "run", "--columns", "series@*", "-c", "n_fallback")
    assert res.exit_code == 0, res.output
    assert res.output.splitlines()[1].split() == ["method", "a", "n_fallback", "series@time=0.0",
                                                  "series@time=0.5", "series@time=1.0"]
    assert mmx("table", tmp_path / "nothing").exit_code == 2


def test_table_shows_the_headline_columns_a_scene_names():
    """A materials run is about its misclassified area: the convection scene names
    ``label_error`` a headline column beside the errors, so the default view shows it."""
    from pipeline.tables import table_text

    t = np.array([0.5, 1.0])
    ds = xr.Dataset({"err_T": (("method", "time"), [[1e-3, 2e-3], [3e-3, 4e-3]]),
                     "label_error": (("method", "time"), [[0.0, 0.0], [0.012, 0.0]]),
                     "n_steps": (("method",), [64, 128])},
                    coords={"method": ["ido", "mado"], "time": t})
    ds.attrs = {"scene": "convection", "title": "disk", "swept_keys": json.dumps(["method"])}
    lines = table_text(ds).splitlines()
    assert lines[1].split() == ["method", "err_T@time=1.0", "label_error@time=1.0"]
    assert lines[4].split() == ["mado", "0.004", "0"]
    # without a label the view is the errors alone, as before
    lines = table_text(ds.drop_vars("label_error")).splitlines()
    assert lines[1].split() == ["method", "err_T@time=1.0"]


def test_table_out_may_not_write_the_stored_tables_for_a_spec_outside_the_checkout(
        toy_spec, tmp_path, monkeypatch):
    from pipeline import tables

    checkout = tmp_path / "checkout"
    (checkout / "experiments").mkdir(parents=True)
    monkeypatch.setattr(tables, "checkout", lambda: checkout)
    sweep(toy_spec, tmp_path / "run")
    target = checkout / "results" / "tables" / "toyrun.csv"
    res = mmx("table", tmp_path / "run", "--out", target)
    assert res.exit_code == 2 and "stored tables" in res.output, res.output
    assert not target.exists()


def test_sweep_table_of_a_spec_outside_the_checkout_stays_next_to_the_run(toy_spec, tmp_path,
                                                                           monkeypatch):
    """results/tables is what the tests recompute: a spec of one's own never writes there
    (its table goes next to the run), and --tables pointing there is refused before
    anything runs."""
    from pipeline import tables

    checkout = tmp_path / "checkout"
    (checkout / "experiments").mkdir(parents=True)
    monkeypatch.setattr(tables, "checkout", lambda: checkout)
    monkeypatch.chdir(checkout)  # even run from the checkout
    res = sweep(toy_spec, tmp_path / "run", "--table")
    assert (tmp_path / "run" / "toyrun.csv").is_file()
    assert "next to the run" in res.output and not (checkout / "results").exists()
    stored = checkout / "results" / "tables"
    res = mmx("sweep", toy_spec, "--out", tmp_path / "run2", "--table", "--tables", stored)
    assert res.exit_code == 2, res.output
    assert "stored tables" in res.output and "Leave out --tables" in res.output
    assert not (tmp_path / "run2").exists() and not stored.exists()


def test_sweep_table_of_a_checkout_spec_writes_the_stored_table_relative_to_the_checkout(
        tmp_path, monkeypatch):
    from pipeline import tables
    from pipeline.check import check_tables

    checkout = tmp_path / "checkout"
    (checkout / "experiments").mkdir(parents=True)
    spec = checkout / "experiments" / "toy.toml"
    spec.write_text(TOY_SPEC)
    monkeypatch.setattr(tables, "checkout", lambda: checkout)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # not the checkout: the header is still relative to it
    res = sweep(spec.resolve(), tmp_path / "run", "--table")
    table = checkout / "results" / "tables" / "toyrun.csv"
    assert f"wrote {table}" in res.output and "next to the run" not in res.output
    assert "# spec: experiments/toy.toml" in table.read_text().splitlines()
    assert not (tmp_path / "run" / "toyrun.csv").exists()
    # `mmx check` finds it there by default, and the spec through the checkout
    report = check_tables()
    assert [t.path.resolve() for t in report.tables] == [table.resolve()] and report.ok
