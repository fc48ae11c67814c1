"""Run folders (pipeline.folders): where results go by default, which stored cases are reused
(same parameters, same scene version, readable), stale temporary files, and a folder that
belongs to one spec."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import xarray as xr

from pipeline.registry import SCENES
from pipeline.runner import FolderInUse, RunFolder, run_sweep
from pipeline.spec import load_spec, parse_spec
from pipeline.store import SPEC_ATTR, TMP_SUFFIX

from support.cli import cli, mmx, sweep
from support.toy import OTHER, TOY_SPEC, logged_cases


ToyScene = type(SCENES["toy"])  # the toy scene, as tests/conftest.py registered it


def test_default_out_dir_is_results_runs_name(toy_spec, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = mmx("sweep", toy_spec)
    assert res.exit_code == 0, res.output
    assert (tmp_path / "results" / "runs" / "toyrun" / "summary.nc").is_file()


def test_rerun_reuses_every_case(toy_spec, toy_log, tmp_path):
    out = tmp_path / "run"
    sweep(toy_spec, out)
    first = xr.load_dataset(out / "summary.nc")
    toy_log.unlink()
    res = sweep(toy_spec, out)
    assert "0 computed, 8 reused" in res.output
    assert logged_cases(toy_log) == []
    second = xr.load_dataset(out / "summary.nc")
    first.attrs.pop("date"), second.attrs.pop("date")
    xr.testing.assert_identical(first, second)


def test_changed_spec_recomputes_only_changed_cases(toy_spec, toy_log, tmp_path):
    out = tmp_path / "run"
    sweep(toy_spec, out)
    toy_log.unlink()
    toy_spec.write_text(TOY_SPEC.replace("[1, 2, 4, 8]", "[1, 2, 4, 8, 16]"))
    sweep(toy_spec, out)
    assert [(c["method"], c["a"]) for c in logged_cases(toy_log)] == [("plus", 16), ("times", 16)]
    toy_log.unlink()
    toy_spec.write_text(TOY_SPEC.replace("b = 0.5", "b = 0.25"))
    res = sweep(toy_spec, out)
    assert len(logged_cases(toy_log)) == 8 and "8 computed" in res.output
    ds = xr.load_dataset(out / "summary.nc")
    assert ds.sel({"method": "plus", "a": 1})["err_u"].item() == 0.25


def test_case_file_with_other_parameters_is_recomputed(toy_spec, toy_log, tmp_path):
    """Same file name, different recorded parameters (e.g. a stale file): not reused."""
    import netCDF4

    out = tmp_path / "run"
    sweep(toy_spec, out)
    case = load_spec(toy_spec).cases()[2]
    path = out / "cases" / f"{case.id}.nc"
    with netCDF4.Dataset(path, "a") as nc:
        params = json.loads(nc.getncattr("mmx_case_params"))
        params["b"] = 99.0
        nc.setncattr("mmx_case_params", json.dumps(params))
        nc.variables["err_u"][...] = 12345.0
    toy_log.unlink()
    res = sweep(toy_spec, out)
    assert "computed for other parameters" in res.output and str(path) in res.output
    assert [c["a"] for c in logged_cases(toy_log)] == [case.params["a"]]
    ds = xr.load_dataset(out / "summary.nc")
    assert ds.sel({"method": case.params["method"], "a": case.params["a"]})["err_u"].item() != 12345.0


def test_scene_version_change_recomputes(toy_spec, toy_log, tmp_path, monkeypatch):
    out = tmp_path / "run"
    sweep(toy_spec, out)
    toy_log.unlink()
    monkeypatch.setattr(ToyScene, "version", "2")
    res = sweep(toy_spec, out)
    assert len(logged_cases(toy_log)) == 8 and "scene version" in res.output


def test_truncated_case_file_is_detected_and_recomputed(toy_spec, toy_log, tmp_path):
    out = tmp_path / "run"
    sweep(toy_spec, out)
    ref = xr.load_dataset(out / "summary.nc")
    case = load_spec(toy_spec).cases()[5]
    path = out / "cases" / f"{case.id}.nc"
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    toy_log.unlink()
    res = sweep(toy_spec, out)
    assert "corrupted" in res.output and str(path) in res.output and "recomputing" in res.output
    assert [c["a"] for c in logged_cases(toy_log)] == [case.params["a"]]
    new = xr.load_dataset(out / "summary.nc")
    ref.attrs.pop("date"), new.attrs.pop("date")
    xr.testing.assert_identical(ref, new)


def test_stale_temp_files_are_removed(toy_spec, tmp_path):
    out = tmp_path / "run"
    (out / "cases").mkdir(parents=True)
    stale = out / "cases" / (".abc-123" + TMP_SUFFIX)
    stale.write_text("half a file")
    result = run_sweep(load_spec(toy_spec), out)
    assert not stale.exists() and any("temporary" in m for m in result.messages)


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def test_sweep_into_another_specs_folder_is_refused(toy_spec, tmp_path, toy_log):
    out = tmp_path / "run"
    assert cli("sweep", toy_spec, "--out", out).exit_code == 0
    before = _files(out)
    other = tmp_path / "other.toml"
    other.write_text(OTHER)
    res = cli("sweep", other, "--out", out)
    assert res.exit_code == 2, res.output
    msg = res.output.strip()
    assert "\n" not in msg and "Traceback" not in msg  # one paragraph
    assert "spec 'toyrun'" in msg and "spec 'other'" in msg and str(other) in msg
    assert str(toy_spec.resolve()) in msg  # where the folder's spec came from
    assert "--force" in msg and str(out) in msg
    assert _files(out) == before  # nothing written
    assert len(logged_cases(toy_log)) == 8  # nothing computed either

    # the library refuses too
    with pytest.raises(FolderInUse) as err:
        run_sweep(load_spec(other), out)
    assert err.value.owner == "'toyrun'" and "--force" in str(err.value)
    assert _files(out) == before


@pytest.mark.parametrize("inside", ["cases", "figures", "figures/deeper"])
def test_sweep_into_a_folder_inside_another_run_is_refused(toy_spec, tmp_path, toy_log, inside):
    """``--out results/runs/disk16/cases`` (or ``.../figures``) wrote another spec's summary
    and cases into that run's folders; a folder inside a run folder is refused like the
    run folder itself (exit 2, nothing written), unless --force."""
    out = tmp_path / "run"
    assert cli("sweep", toy_spec, "--out", out).exit_code == 0
    before = _files(out)
    other = tmp_path / "other.toml"
    other.write_text(OTHER)
    res = cli("sweep", other, "--out", out / inside)
    assert res.exit_code == 2, res.output
    msg = res.output.strip()
    assert "\n" not in msg and "Traceback" not in msg
    assert f"{out / inside} is inside the run folder {out}" in msg and "spec 'toyrun'" in msg, msg
    assert "--force" in msg
    assert _files(out) == before and not (out / "figures").exists()
    assert len(logged_cases(toy_log)) == 8
    with pytest.raises(FolderInUse):
        run_sweep(load_spec(other), out / inside)
    assert _files(out) == before
    # the same spec inside its own folder: refused as well (its cases would nest)
    assert cli("sweep", toy_spec, "--out", out / inside).exit_code == 2
    forced = cli("sweep", other, "--out", out / inside, "--force")
    assert forced.exit_code == 0, forced.output


def test_folder_without_summary_is_judged_by_its_case_files(toy_spec, tmp_path):
    out = tmp_path / "run"
    assert cli("sweep", toy_spec, "--out", out).exit_code == 0
    (out / "summary.nc").unlink()  # e.g. an interrupted first run
    assert xr.load_dataset(next((out / "cases").glob("*.nc"))).attrs[SPEC_ATTR] == "toyrun"
    other = tmp_path / "other.toml"
    other.write_text(OTHER.replace("[1, 2, 4, 8]", "[3, 5]"))
    res = cli("sweep", other, "--out", out)
    assert res.exit_code == 2 and "spec 'toyrun' (8 case files" in res.output, res.output
    assert not (out / "summary.nc").exists()


def test_same_spec_resumes_and_changes_in_its_own_folder(toy_spec, tmp_path, toy_log):
    out = tmp_path / "run"
    assert cli("sweep", toy_spec, "--out", out).exit_code == 0
    (out / "summary.nc").unlink()
    res = cli("sweep", toy_spec, "--out", out)  # resume without a summary
    assert res.exit_code == 0 and "(0 computed, 8 reused)" in res.output, res.output
    toy_spec.write_text(TOY_SPEC.replace("[1, 2, 4, 8]", "[3, 5]"))  # same name, new values
    res = cli("sweep", toy_spec, "--out", out)
    assert res.exit_code == 0 and "(4 computed, 0 reused)" in res.output, res.output


def test_force_runs_into_another_specs_folder(toy_spec, tmp_path, toy_log):
    out = tmp_path / "run"
    assert cli("sweep", toy_spec, "--out", out).exit_code == 0
    other = tmp_path / "other.toml"
    other.write_text(OTHER.replace("[1, 2, 4, 8]", "[1, 2, 3]"))
    toy_log.unlink()
    res = cli("sweep", other, "--out", out, "--force")
    assert res.exit_code == 0, res.output
    assert "--force: running spec 'other'" in res.output and "spec 'toyrun'" in res.output
    ds = xr.load_dataset(out / "summary.nc")
    assert ds.attrs["title"] == "other" and list(ds["a"].values) == [1, 2, 3]
    # its cases are its own (the case id is the scene and the parameters, so the a = 1
    # and a = 2 files of 'toyrun' are the same cases and are reused)
    assert "(2 computed, 4 reused)" in res.output
    assert sorted(c["a"] for c in logged_cases(toy_log)) == [3, 3]
    # now the folder is 'other''s: it resumes without --force, 'toyrun' is refused
    assert cli("sweep", other, "--out", out).exit_code == 0
    res = cli("sweep", toy_spec, "--out", out)
    assert res.exit_code == 2 and "spec 'other'" in res.output
    # the library takes the folder's force as well
    result = run_sweep(load_spec(toy_spec), RunFolder(out, force=True))
    assert result.summary.attrs["title"] == "toyrun"
    assert any(m.startswith("--force:") for m in result.messages)


def test_other_scene_in_folder_is_refused(tmp_path):
    out = tmp_path / "run"
    run_sweep(parse_spec(TOY_SPEC), out)
    deriv = tmp_path / "d.toml"
    deriv.write_text('name = "toyrun"\nscene = "derivatives"\n[sweep]\nn = [4]\n')
    res = cli("sweep", deriv, "--out", out)
    assert res.exit_code == 2, res.output
    assert "scene 'toy'" in res.output and "scene 'derivatives'" in res.output
