"""The `mmx` commands through typer's CliRunner, on the toy scene of conftest.py."""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from conftest import TOY_SPEC, logged_cases
from pipeline.cli import app
from pipeline.plots.common import observed_order
from pipeline.spec import load_spec
from test_spec import BAD_SPECS

runner = CliRunner()


def mmx(*args: str | Path):
    return runner.invoke(app, [str(a) for a in args])


def sweep(spec: Path, out: Path, *extra):
    res = mmx("sweep", spec, "--out", out, *extra)
    assert res.exit_code == 0, res.output
    return res


# ------------------------------------------------------------------ help and validate
@pytest.mark.parametrize("cmd", ["sweep", "validate", "plot", "check", "table", "scenes"])
def test_each_command_has_help(cmd):
    res = mmx(cmd, "--help")
    assert res.exit_code == 0 and "Usage" in res.output


def test_validate_prints_case_count_and_warnings(tmp_path):
    spec = tmp_path / "w.toml"
    spec.write_text(TOY_SPEC + 'tags = ["u", "v"]\n')
    res = mmx("validate", spec)
    assert res.exit_code == 0, res.output
    assert "8 cases" in res.output
    assert "warning: times cannot give v: err_v will be NaN" in res.output
    assert list(tmp_path.iterdir()) == [spec]  # nothing written


def test_sweep_prints_the_warnings_too_and_still_runs(tmp_path):
    spec = tmp_path / "w.toml"
    spec.write_text(TOY_SPEC + 'tags = ["u", "v"]\n')
    res = sweep(spec, tmp_path / "out")
    assert "warning: times cannot give v: err_v will be NaN" in res.output
    assert (tmp_path / "out" / "summary.nc").exists()


@pytest.mark.parametrize("case", sorted(BAD_SPECS), ids=sorted(BAD_SPECS))
@pytest.mark.parametrize("cmd", ["validate", "sweep"])
def test_bad_spec_exits_2_names_key_writes_nothing(cmd, case, tmp_path):
    text, key, _ = BAD_SPECS[case]
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    out = tmp_path / "out"
    res = mmx(cmd, spec, *(["--out", out] if cmd == "sweep" else []))
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output
    assert str(spec) in res.output
    if key is not None:
        assert f"'{key}'" in res.output
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_missing_spec_file_exits_2(tmp_path):
    res = mmx("validate", tmp_path / "nope.toml")
    assert res.exit_code == 2 and "file not found" in res.output and "Traceback" not in res.output


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(v)


CELL = st.one_of(st.integers(-2**63, 2**63 - 1), st.floats(), st.booleans(), st.text(max_size=5),
                 st.sampled_from(["plus", "times", "u", "toy"]))
TABLE = st.dictionaries(st.sampled_from(["method", "a", "b", "tags", "q"]),
                        st.one_of(CELL, st.lists(CELL, max_size=3)), max_size=4)


@settings(max_examples=40, deadline=None)
@given(name=st.one_of(st.just("ok"), CELL), scene=st.one_of(st.just("toy"), CELL),
       sweep_t=TABLE, params_t=TABLE)
def test_random_specs_via_cli_exit_0_or_2_without_traceback(name, scene, sweep_t, params_t):
    import tempfile

    lines = [f"name = {_toml_value(name)}", f"scene = {_toml_value(scene)}", "[sweep]"]
    lines += [f"{k} = {_toml_value(v)}" for k, v in sweep_t.items()]
    lines += ["[params]"] + [f"{k} = {_toml_value(v)}" for k, v in params_t.items()]
    with tempfile.TemporaryDirectory() as d:
        spec = Path(d) / "r.toml"
        spec.write_text("\n".join(lines) + "\n")
        res = mmx("validate", spec)
    assert res.exit_code in (0, 2), res.output
    assert "Traceback" not in res.output
    if res.exit_code == 2:
        assert "invalid spec" in res.output


# ------------------------------------------------------------------ version and scenes
def test_version_prints_mmx_and_the_package_version():
    from pipeline.provenance import mmx_version

    res = mmx("--version")
    assert res.exit_code == 0, res.output
    assert res.output == f"mmx {mmx_version()}\n"


HEAVY = ("xarray", "netCDF4", "dask", "distributed", "matplotlib", "pandas", "scipy", "numba",
         "pipeline.registry", "pipeline.store")


def test_help_and_version_import_neither_xarray_nor_the_scenes():
    """`mmx --help` and `mmx --version` take a fraction of a second: importing the CLI, and
    running either, loads none of the heavy modules; `import pipeline` before xarray still
    gives ds.mmx once xarray is imported."""
    import subprocess
    import sys

    program = f"""
import sys
import pipeline.cli
from typer.testing import CliRunner
after_import = sorted(m for m in {HEAVY!r} if m in sys.modules)
for args in (["--version"], ["--help"], ["sweep", "--help"], ["table", "--help"]):
    assert CliRunner().invoke(pipeline.cli.app, args).exit_code == 0, args
after_help = sorted(m for m in {HEAVY!r} if m in sys.modules)
import xarray as xr
print(after_import, after_help, hasattr(xr.Dataset, "mmx"))
"""
    root = Path(__file__).resolve().parent.parent
    res = subprocess.run([sys.executable, "-c", program], cwd=root, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["[]", "[]", "True"], res.stdout


def test_plain_text_strips_rst_markup():
    from pipeline.cli import plain_text

    assert plain_text("Scene ``x``: see :func:`~pipeline.spec.load_spec`, "
                      ":class:`the spec <pipeline.spec.Spec>` and `y`") == \
        "Scene x: see load_spec, the spec and y"


def test_scenes_list_is_plain_text():
    from pipeline.registry import SCENES

    res = mmx("scenes")
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert [line.split(":")[0] for line in lines] == sorted(SCENES)
    assert "derivatives: accuracy of derivative operators on (jittered) points" in res.output
    assert "`" not in res.output and "Scene " not in res.output


@pytest.mark.parametrize("name", ["derivatives", "convection", "stability", "toy"])
def test_scene_help_gives_defaults_as_toml_values(name):
    import tomllib

    from pipeline.registry import SCENES

    res = mmx("scenes", name)
    assert res.exit_code == 0, res.output
    assert "`" not in res.output
    assert not re.search(r"\b(True|False)\b", res.output)
    params_text = res.output.split("\n", 1)[1]  # below the scene's own description
    assert not re.search(r"'[^'\s]+'", params_text)  # strings in TOML's double quotes
    for p in SCENES[name].params.values():
        if p.required:
            assert f"\n  {p.name} (required)" in res.output
            continue
        m = re.search(rf"^  {re.escape(p.name)} = (.*?)(   \(not sweepable.*)?$", res.output, re.M)
        assert m, (p.name, res.output)
        value = tomllib.loads(f"x = {m.group(1)}")["x"]  # TOML reads back the default
        assert value == p.default and type(value) is type(p.default), (p.name, m.group(1))
        if isinstance(value, list):
            assert [type(v) for v in value] == [type(v) for v in p.default]


def test_scene_help_shows_toml_spelling_of_examples():
    res = mmx("scenes", "derivatives")
    assert '  targets = ["fxx", "lap"]' in res.output
    assert '  method = "lsq"' in res.output and '"fd", "ido", "lsq"' in res.output
    assert "  noise = 0.2\n" in res.output
    res = mmx("scenes", "convection")
    assert "  moving = true\n" in res.output and "  dt = 0.0\n" in res.output and "  dt_tol = 1.5e-05\n" in res.output


def test_scene_help_explains_poly_d():
    from mmsph_core.fields import Polynomial, make_field

    res = mmx("scenes", "derivatives")
    line = next(x for x in res.output.splitlines() if '"poly:D"' in x and "test field" in x)
    assert "total degree D" in line and "exactness" in line and "seed" in line
    f = make_field("poly:3", 2, seed=1)  # what the doc says it is
    assert isinstance(f, Polynomial) and f.alphas.sum(axis=1).max() == 3
    assert f.center == 0.5 and np.all(np.abs(f.coef[f.alphas.sum(axis=1) == 3]) >= 0.5)


def test_unknown_scene_suggests_the_close_name():
    from pipeline.registry import SCENES

    res = mmx("scenes", "derivative")
    assert res.exit_code == 2
    assert (f"unknown scene 'derivative'; did you mean 'derivatives'? registered: "
            f"{', '.join(sorted(SCENES))}") in res.output
    assert "invalid spec" not in res.output and "Traceback" not in res.output
    res = mmx("scenes", "qqqq")
    assert res.exit_code == 2 and "unknown scene 'qqqq'; registered:" in res.output


# ------------------------------------------------------------------ sweep
def test_sweep_writes_summary_with_swept_dims_metadata_and_provenance(toy_spec, toy_log, tmp_path):
    out = tmp_path / "run"
    sweep(toy_spec, out)
    ds = xr.load_dataset(out / "summary.nc")
    assert dict(ds.sizes) == {"method": 2, "a": 4, "time": 3}
    assert list(ds["method"].values) == ["plus", "times"] and list(ds["a"].values) == [1, 2, 4, 8]
    assert ds["err_u"].dims == ("method", "a") and ds["series"].dims == ("method", "a", "time")
    assert "field" not in ds  # per-particle arrays stay in the case files
    assert ds.sel({"method": "times", "a": 4})["err_u"].item() == pytest.approx(0.5 * 4.0**-3)
    assert ds.mmx.sel(method="plus", a=2)["err_u"].item() == pytest.approx(0.5 / 4)
    for v in ds.data_vars:
        assert ds[v].attrs["units"] and ds[v].attrs["long_name"]
    assert ds["a"].attrs["long_name"] == "resolution a (>= 1)"
    assert ds.attrs["spec"] == TOY_SPEC and ds.attrs["scene"] == "toy"
    assert ds.attrs["conventions"] == "toy conventions: err = b * a^-p"
    for k in ("mmx_version", "git_commit", "date"):
        assert isinstance(ds.attrs[k], str) and ds.attrs[k]
    assert len(list((out / "cases").glob("*.nc"))) == 8
    assert len(logged_cases(toy_log)) == 8
    case = xr.load_dataset(next((out / "cases").glob("*.nc")))
    assert "field" in case and "mmx_case_params" in case.attrs


def test_summary_keeps_spec_order_of_coordinates(tmp_path, toy_log):
    spec = tmp_path / "o.toml"
    spec.write_text(TOY_SPEC.replace('["plus", "times"]', '["times", "plus"]')
                    .replace("[1, 2, 4, 8]", "[8, 2, 4]"))
    sweep(spec, tmp_path / "run")
    ds = xr.load_dataset(tmp_path / "run" / "summary.nc")
    assert list(ds["method"].values) == ["times", "plus"] and list(ds["a"].values) == [8, 2, 4]
    assert ds["err_u"].sel({"method": "plus", "a": 8}).item() == pytest.approx(0.5 / 64)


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
    from conftest import ToyScene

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


def test_unwritable_out_dir_exits_2_with_clear_message(toy_spec, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("I am a regular file")
    res = mmx("sweep", toy_spec, "--out", blocker / "run")
    assert res.exit_code == 2, res.output
    assert "cannot write to output folder" in res.output and "Traceback" not in res.output


# ------------------------------------------------------------------ plot
def test_plot_toy_writes_png_and_pdf(toy_spec, tmp_path):
    sweep(toy_spec, tmp_path / "run")
    res = mmx("plot", tmp_path / "run", "--out", tmp_path / "figs")
    assert res.exit_code == 0, res.output
    names = sorted(p.name for p in (tmp_path / "figs").iterdir())
    assert names == ["toyrun_err_vs_a.pdf", "toyrun_err_vs_a.png"]
    assert (tmp_path / "figs" / "toyrun_err_vs_a.png").read_bytes()[:4] == b"\x89PNG"


def test_plot_default_is_next_to_the_run_not_the_committed_figures(toy_spec, tmp_path,
                                                                   monkeypatch):
    monkeypatch.chdir(tmp_path)  # the checkout, as far as `results/figures` goes
    sweep(toy_spec, tmp_path / "run")
    res = mmx("plot", tmp_path / "run")
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in (tmp_path / "run" / "figures").iterdir()) == [
        "toyrun_err_vs_a.pdf", "toyrun_err_vs_a.png"]
    assert not (tmp_path / "results").exists()
    # a summary file: figures/ in the file's folder
    (tmp_path / "copy").mkdir()
    (tmp_path / "copy" / "s.nc").write_bytes((tmp_path / "run" / "summary.nc").read_bytes())
    res = mmx("plot", tmp_path / "copy" / "s.nc")
    assert res.exit_code == 0, res.output
    assert (tmp_path / "copy" / "figures" / "toyrun_err_vs_a.png").is_file()
    assert not (tmp_path / "results").exists()
    # only an explicit --out writes the committed figures
    res = mmx("plot", tmp_path / "run", "--out", Path("results") / "figures")
    assert res.exit_code == 0, res.output
    assert (tmp_path / "results" / "figures" / "toyrun_err_vs_a.png").is_file()
    assert "results/figures" in mmx("plot", "--help").output.replace("\n", " ")


def _fake_derivatives_summary(path: Path) -> Path:
    n = np.array([10, 20, 40, 80])
    h = np.array([1.1, 1.3, 1.6])
    methods = ["lsq", "mado"]
    p = np.array([4.0, 5.0])
    err = 0.3 * h[None, None, :] * n[None, :, None] ** -p[:, None, None]
    ds = xr.Dataset({"err_fxx": (("method", "n", "h"), err, {"units": "1", "long_name": "err"}),
                     "err_lap": (("method", "n", "h"), 2 * err, {"units": "1", "long_name": "err"})},
                    coords={"method": methods, "n": n, "h": h})
    ds.attrs = {"scene": "derivatives", "title": "fake", "spec": "", "description": "fake",
                "swept_keys": json.dumps(["method", "n", "h"]), "fixed_params": json.dumps({"dim": 2})}
    ds.to_netcdf(path)
    return path


def test_plot_derivatives_figures_from_netcdf_alone(tmp_path):
    nc = _fake_derivatives_summary(tmp_path / "fake.nc")
    res = mmx("plot", nc, "--out", tmp_path / "figs")
    assert res.exit_code == 0, res.output
    names = sorted(p.name for p in (tmp_path / "figs").iterdir())
    assert names == ["fake_err_vs_N.pdf", "fake_err_vs_N.png", "fake_err_vs_h.pdf",
                     "fake_err_vs_h.png"]


def test_observed_order_is_least_squares_slope_of_last_points():
    n = np.array([5, 10, 20, 40, 80])
    err = n ** -3.0
    err[0] = 1.0  # pre-asymptotic point outside the last 3
    assert observed_order(n, err, last=3) == pytest.approx(3.0)
    assert math.isnan(observed_order([1, 2], [np.nan, 1.0]))


def test_plot_missing_summary_exits_2(tmp_path):
    res = mmx("plot", tmp_path)
    assert res.exit_code == 2 and "no summary" in res.output


# ------------------------------------------------------------------ tables and check
def _table_setup(toy_spec, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    tables = tmp_path / "tables"
    res = sweep(toy_spec, tmp_path / "run", "--table", "--tables", tables)
    assert "toyrun.csv" in res.output
    return tables / "toyrun.csv"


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


def test_check_passes_on_fresh_table_fast_subset_only(toy_spec, tmp_path, monkeypatch, toy_log):
    table = _table_setup(toy_spec, tmp_path, monkeypatch)
    toy_log.unlink()
    res = mmx("check", "--tables", table.parent)
    assert res.exit_code == 0, res.output
    assert "  tolerance: rtol 1e-6, atol 0\n" in res.output and "recomputed 6 of 8 rows" in res.output
    assert sorted({c["a"] for c in logged_cases(toy_log)}) == [1, 2, 4]  # is_fast: a <= 4
    toy_log.unlink()
    res = mmx("check", "--tables", table.parent, "--all")
    assert res.exit_code == 0 and "recomputed 8 of 8" in res.output
    assert len(logged_cases(toy_log)) == 8


def test_check_fails_with_diff_when_a_stored_value_changes(toy_spec, tmp_path, monkeypatch):
    table = _table_setup(toy_spec, tmp_path, monkeypatch)
    text = table.read_text()
    table.write_text(text.replace("plus,2,0.125,", "plus,2,0.1250002,"))
    res = mmx("check", "--tables", table.parent)
    assert res.exit_code == 1, res.output
    assert "method=plus, a=2: err_u: stored 0.1250002, recomputed 0.125" in res.output
    assert "rtol" in res.output and "Traceback" not in res.output
    # within tolerance passes
    table.write_text(text.replace("plus,2,0.125,", "plus,2,0.12500000001,"))
    assert mmx("check", "--tables", table.parent).exit_code == 0
    # an integer column is compared exactly
    table.write_text(text.replace("plus,1,0.5,1,", "plus,1,0.5,2,"))
    res = mmx("check", "--tables", table.parent)
    assert res.exit_code == 1 and "n_fallback" in res.output


def test_check_never_compares_timing_columns(toy_spec, tmp_path, monkeypatch):
    table = _table_setup(toy_spec, tmp_path, monkeypatch)
    table.write_text(table.read_text().replace("plus,1,0.5,1,0.001", "plus,1,0.5,1,7.5"))
    res = mmx("check", "--tables", table.parent)
    assert res.exit_code == 0, res.output
    assert "timing columns not compared: time_total" in res.output


def test_check_fails_when_spec_changed_since_table(toy_spec, tmp_path, monkeypatch):
    table = _table_setup(toy_spec, tmp_path, monkeypatch)
    toy_spec.write_text(TOY_SPEC.replace("b = 0.5", "b = 0.75"))
    res = mmx("check", "--tables", table.parent)
    assert res.exit_code == 1 and "changed since the table was written" in res.output


def test_check_missing_tables_dir_exits_2(tmp_path):
    res = mmx("check", "--tables", tmp_path / "none")
    assert res.exit_code == 2 and "does not exist" in res.output
