"""Case files, atomic writes, run_case, and resuming a sweep killed midway."""
from __future__ import annotations

import os
import pickle
import subprocess
import time

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from conftest import MMX_CMD, TOY_SPEC, logged_cases, mmx_env
from pipeline.cli import app
from pipeline.cases import SceneError, run_case, summary_part
from pipeline.runner import run_sweep
from pipeline.scene import SCENES, Param, Scene, param_table
from pipeline.spec import load_spec, parse_spec
from pipeline.store import TMP_SUFFIX, case_path, read_case, write_atomic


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


def test_run_case_is_picklable_and_adds_metadata():
    fn = pickle.loads(pickle.dumps(run_case))
    ds = fn("toy", {"method": "plus", "a": 2, "b": 1.0, "tags": ["u"]})
    assert ds["err_u"].item() == 0.25
    assert ds["err_u"].attrs == {"units": "1", "long_name": "toy error of u"}
    assert ds["time_total"].attrs["units"] == "s"  # from the central table
    assert ds.attrs["mmx_scene"] == "toy" and len(ds.attrs["mmx_case_id"]) == 16
    part = summary_part(ds, SCENES["toy"])
    assert set(part.data_vars) == {"err_u", "n_fallback", "time_total", "series"}
    assert "particle" not in part.dims and part.attrs == {}


def test_variable_without_metadata_is_a_scene_error(monkeypatch):
    class Bad(Scene):
        name = "bad"
        params = param_table(Param("a", int, default=1))

        def run(self, case, cache):
            return xr.Dataset({"mystery": 1.0})

    monkeypatch.setitem(SCENES, "bad", Bad())
    with pytest.raises(SceneError, match="mystery"):
        run_case("bad", {"a": 1})


def test_stale_temp_files_are_removed(toy_spec, tmp_path):
    out = tmp_path / "run"
    (out / "cases").mkdir(parents=True)
    stale = out / "cases" / (".abc-123" + TMP_SUFFIX)
    stale.write_text("half a file")
    result = run_sweep(load_spec(toy_spec), out)
    assert not stale.exists() and any("temporary" in m for m in result.messages)


def test_killed_sweep_resumes_to_identical_summary(toy_spec, tmp_path, monkeypatch):
    """Kill a real `mmx sweep` subprocess midway, resume, compare with an uninterrupted run."""
    spec = load_spec(toy_spec)
    ref_dir, run_dir = tmp_path / "ref", tmp_path / "run"
    assert run_sweep(spec, ref_dir).computed  # uninterrupted reference

    log1 = tmp_path / "log1"
    proc = subprocess.Popen(MMX_CMD + ["sweep", str(toy_spec), "--out", str(run_dir)],
                            env=mmx_env(MMX_TOY_SLEEP="0.4", MMX_TOY_LOG=str(log1)),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 60
    try:
        while len(list((run_dir / "cases").glob("*.nc"))) < 3:
            if proc.poll() is not None:
                pytest.fail(f"sweep ended early: {proc.stderr.read().decode()}")
            assert time.time() < deadline, "sweep did not progress"
            time.sleep(0.05)
    finally:
        proc.kill()
        proc.wait()
    done = {p.stem for p in (run_dir / "cases").glob("*.nc")}
    assert 3 <= len(done) < spec.n_cases
    assert not (run_dir / "summary.nc").exists()

    log2 = tmp_path / "log2"
    monkeypatch.setenv("MMX_TOY_LOG", str(log2))
    res = CliRunner().invoke(app, ["sweep", str(toy_spec), "--out", str(run_dir)])
    assert res.exit_code == 0, res.output
    recomputed = {c.id for c in spec.cases()
                  if any(c.params == logged for logged in logged_cases(log2))}
    assert recomputed == {c.id for c in spec.cases()} - done  # only the missing cases
    assert len(logged_cases(log2)) == spec.n_cases - len(done)

    ref = xr.load_dataset(ref_dir / "summary.nc")
    new = xr.load_dataset(run_dir / "summary.nc")
    assert ref.attrs.pop("date") and new.attrs.pop("date")
    xr.testing.assert_identical(ref, new)
    for c in spec.cases():  # the case files agree too
        a = xr.load_dataset(case_path(ref_dir, c))
        b = xr.load_dataset(case_path(run_dir, c))
        xr.testing.assert_identical(a, b)


def test_summary_assembly_matches_direct_computation(toy_spec, tmp_path):
    spec = load_spec(toy_spec)
    ds = run_sweep(spec, tmp_path / "run").summary
    for c in spec.cases():
        direct = run_case("toy", c.params)
        np.testing.assert_array_equal(ds["series"].sel(c.coords).values, direct["series"].values)
        assert ds["err_u"].sel(c.coords).item() == direct["err_u"].item()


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
