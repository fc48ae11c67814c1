"""NetCDF storage (pipeline.store): atomic writes, case files read back (missing, corrupt, other
parameters), the umask, unwritable folders, and a run folder without a summary."""
from __future__ import annotations

import os

import pytest
import xarray as xr
from typer.testing import CliRunner

from pipeline.cases import run_case
from pipeline.cli import app
from pipeline.spec import load_spec, parse_spec
from pipeline.store import read_case, write_atomic

from support.cli import mmx
from support.toy import TOY_SPEC


def test_write_atomic_replaces_and_leaves_no_temp(tmp_path):
    path = tmp_path / "x.nc"
    write_atomic(xr.Dataset({"v": 1.0}), path)
    write_atomic(xr.Dataset({"v": 2.0}), path)
    assert xr.load_dataset(path)["v"].item() == 2.0
    assert [p.name for p in tmp_path.iterdir()] == ["x.nc"]


def test_failed_write_keeps_old_file_and_removes_temp(tmp_path):
    path = tmp_path / "x.nc"
    write_atomic(xr.Dataset({"v": 1.0}), path)
    bad = xr.Dataset({"v": ((), object())})  # cannot be encoded
    with pytest.raises(Exception):
        write_atomic(bad, path)
    assert xr.load_dataset(path)["v"].item() == 1.0
    assert [p.name for p in tmp_path.iterdir()] == ["x.nc"]


def test_read_case_missing_corrupt_other_params(tmp_path):
    spec = parse_spec(TOY_SPEC)
    c0, c1 = spec.cases()[:2]
    path = tmp_path / "c.nc"
    got = read_case(path, c0, "1")
    assert got.dataset is None and got.reason == ""
    write_atomic(run_case("toy", c0.params), path)
    assert read_case(path, c0, "1").dataset is not None
    assert "other parameters" in read_case(path, c1, "1").reason
    assert "scene version" in read_case(path, c0, "2").reason
    path.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 20)
    assert "corrupted" in read_case(path, c0, "1").reason


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_every_file_a_run_writes_follows_the_umask(toy_spec, tmp_path, umask):
    """Case files and summary.nc were written 0600 (a temporary file's mode) while the
    figures followed the umask: a folder shared by a group was half unreadable."""
    old = os.umask(umask)
    try:
        out = tmp_path / "run"
        res = CliRunner().invoke(app, ["sweep", str(toy_spec), "--out", str(out), "--table"])
        assert res.exit_code == 0, res.output
        assert CliRunner().invoke(app, ["plot", str(out)]).exit_code == 0
        files = [p for p in out.rglob("*") if p.is_file()]
    finally:
        os.umask(old)
    kinds = {p.suffix for p in files}
    assert {".nc", ".png", ".pdf", ".csv"} <= kinds, kinds
    modes = {str(p.relative_to(out)): oct(p.stat().st_mode & 0o777) for p in files}
    assert set(modes.values()) == {oct(0o666 & ~umask)}, modes


def test_unwritable_out_dir_exits_2_with_clear_message(toy_spec, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("I am a regular file")
    res = mmx("sweep", toy_spec, "--out", blocker / "run")
    assert res.exit_code == 2, res.output
    assert "cannot write to output folder" in res.output and "Traceback" not in res.output


def test_plot_missing_summary_exits_2(tmp_path):
    res = mmx("plot", tmp_path)
    assert res.exit_code == 2 and "no summary" in res.output


def test_table_and_plot_of_an_interrupted_run_say_so_and_how_to_finish_it(toy_spec, tmp_path):
    """``mmx table`` on a run folder whose sweep stopped said only "no summary file": it now
    says the sweep did not finish, how many cases are kept, and the command that finishes it."""
    from pipeline.runner import SweepInterrupted, run_sweep

    out = tmp_path / "run"

    def stop_after_three(ev):
        if ev.kind == "computed" and ev.done == 3:
            raise KeyboardInterrupt

    with pytest.raises(SweepInterrupted):
        run_sweep(load_spec(toy_spec), out, progress=stop_after_three)
    for cmd in ("table", "plot"):
        res = mmx(cmd, out)
        assert res.exit_code == 2, res.output
        msg = res.output.strip()
        assert "\n" not in msg and "Traceback" not in msg
        assert (f"no summary file at {out / 'summary.nc'}: the sweep of spec 'toyrun' into {out} did not "
                f"finish (3 of its cases are stored in {out / 'cases'};") in msg, msg
        assert f"mmx sweep {toy_spec.resolve()} --out {out} finishes it" in msg, msg
    # an empty folder is no run at all: the message says what to give
    (tmp_path / "empty").mkdir()
    assert "give a run folder containing summary.nc" in mmx("table", tmp_path / "empty").output
