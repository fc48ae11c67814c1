"""Executors (pipeline.executors): the serial executor takes each point only when the last is
done and stops at a failing case (the Dask executor: tests/test_dask.py)."""
from __future__ import annotations

import pytest
import xarray as xr

from pipeline.cases import run_case
from pipeline.executors import SerialExecutor
from pipeline.spec import parse_spec

from support.toy import FAILING_A, TOY_SPEC


def test_serial_executor_takes_each_point_only_when_the_last_is_done(tmp_path, monkeypatch):
    """What lets the runner name the running case: the serial executor asks for the next
    point only after yielding the last one's result; it writes nothing."""
    monkeypatch.chdir(tmp_path)
    spec = parse_spec(TOY_SPEC)
    handed: list[str] = []

    def points():
        for p in spec.cases():
            handed.append(p.id)
            yield p

    got = []
    for point, ds in SerialExecutor().run("toy", points()):
        assert handed[-1] == point.id  # nothing taken ahead
        assert isinstance(ds, xr.Dataset) and ds.attrs["mmx_case_id"] == point.id
        xr.testing.assert_identical(ds, run_case("toy", point.params))
        got.append(point.id)
    assert got == [p.id for p in spec.cases()] and list(tmp_path.iterdir()) == []


def test_serial_executor_stops_at_a_failing_case_with_its_own_error():
    spec = parse_spec(TOY_SPEC.replace("[1, 2, 4, 8]", f"[1, {FAILING_A}, 2]"))
    got = []
    with pytest.raises(ValueError, match=f"toy scene fails for a = {FAILING_A}"):
        for point, _ in SerialExecutor().run("toy", spec.cases()):
            got.append(point.params["a"])
    assert got == [1]
