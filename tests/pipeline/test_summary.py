"""The summary of a sweep (pipeline.summary): swept dimensions in spec order, metadata and
provenance, the same values as the cases, cases with and without some outputs combined."""
from __future__ import annotations

import numpy as np
import pytest
import xarray as xr

from pipeline.cases import run_case
from pipeline.runner import run_sweep
from pipeline.spec import load_spec

from support.cli import sweep
from support.toy import TOY_SPEC, logged_cases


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


def test_summary_assembly_matches_direct_computation(toy_spec, tmp_path):
    spec = load_spec(toy_spec)
    ds = run_sweep(spec, tmp_path / "run").summary
    for c in spec.cases():
        direct = run_case("toy", c.params)
        np.testing.assert_array_equal(ds["series"].sel(c.coords).values, direct["series"].values)
        assert ds["err_u"].sel(c.coords).item() == direct["err_u"].item()


def test_a_sweep_mixing_label_on_and_off_has_one_summary(tmp_path):
    """Cases without the label have no label outputs; the summary still combines them (NaN there)."""
    from pipeline.runner import run_sweep
    from pipeline.spec import parse_spec

    spec = parse_spec('name = "mix"\nscene = "convection"\n[sweep]\nlabel = [false, true]\n'
                      '[params]\nmethod = "lsq"\nn = 8\noutput_times = [0.002]\ndt = 5e-4\n')
    run_sweep(spec, tmp_path / "mix")
    import xarray as xr
    ds = xr.open_dataset(tmp_path / "mix" / "summary.nc")
    lab = ds["label_error"]
    assert np.isnan(lab.sel(label=False).values).all() and np.isfinite(lab.sel(label=True).values).all()
