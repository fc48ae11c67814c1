"""One case computed, checked and labelled (pipeline.cases.run_case): picklable, with metadata;
a variable without metadata or a parameter the scene lacks is refused."""
from __future__ import annotations

import pickle

import pytest
import xarray as xr

from pipeline.cases import SceneError, run_case, summary_part
from pipeline.scene import Param, SCENES, Scene, param_table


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


def test_run_case_refuses_a_parameter_the_scene_does_not_have():
    from pipeline.cases import SceneError, run_case
    with pytest.raises(SceneError, match="no parameter"):
        run_case("derivatives", {"method": "mado", "n": 8, "typo": 1})
