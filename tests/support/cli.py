"""The ``mmx`` commands through typer's CliRunner, as the tests call them: ``mmx(...)`` (or
``cli(...)``), a sweep that must succeed, a table written by a sweep, and ``mmx plot``."""
from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from pipeline.cli import app


runner = CliRunner()


def mmx(*args: str | Path):
    return runner.invoke(app, [str(a) for a in args])


def sweep(spec: Path, out: Path, *extra):
    res = mmx("sweep", spec, "--out", out, *extra)
    assert res.exit_code == 0, res.output
    return res


def _table_setup(toy_spec, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    tables = tmp_path / "tables"
    res = sweep(toy_spec, tmp_path / "run", "--table", "--tables", tables)
    assert "toyrun.csv" in res.output
    return tables / "toyrun.csv"


def _plot(run, monkeypatch=None):
    from typer.testing import CliRunner

    from pipeline.cli import app

    return CliRunner().invoke(app, ["plot", str(run)])


def cli(*args):
    return CliRunner().invoke(app, [str(a) for a in args])
