"""Scene ``derivatives`` (pipeline.scenes.derivatives): the k nearest neighbours, the compile time
recorded, errors compared within their rounding floor."""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.cases import run_case
from pipeline.registry import SCENES

from support.cases import defaults


def test_derivatives_scene_on_the_k_nearest():
    # k > 0: lsq and mado on the k nearest neighbours, the same operators as fit on those lists,
    # and exact on a polynomial of the order
    from mmsph_core import find_neighbors, fit, jitter, lattice
    scene = SCENES["derivatives"]
    base = {k: p.default for k, p in scene.params.items()}
    case = {**base, "n": 20, "order": 4, "k": 20, "targets": ["fxx", "lap"]}
    for method, sampling in (("lsq", "value"), ("mado", "value+gradient")):
        ds = run_case("derivatives", {**case, "method": method})
        assert float(ds.mean_neighbors) == pytest.approx(20, abs=0.5)
        pts = jitter(lattice(20, 2), 0.2, 1 / 20, np.random.default_rng(0))
        op = fit(pts, ["fxx"], 4, sampling, neighbors=find_neighbors(pts, k=20))
        assert float(ds.max_cond) == pytest.approx(op.diagnostics.max_cond, rel=1e-9)
        poly = run_case("derivatives", {**case, "method": method, "function": "poly:4"})
        assert float(poly.err_fxx) < 1e-9 and float(poly.err_lap) < 1e-9
    radius = run_case("derivatives", {**case, "method": "lsq", "k": 0})
    assert float(radius.mean_neighbors) != pytest.approx(20, abs=0.5)  # k = 0 is the radius search


def test_derivatives_case_records_time_compile():
    ds = run_case("derivatives", {**defaults("derivatives"), "method": "mado", "n": 10, "order": 4})
    assert isinstance(ds.attrs["time_compile"], float) and ds.attrs["time_compile"] >= 0.0
    again = run_case("derivatives", {**defaults("derivatives"), "method": "lsq", "n": 11, "order": 4})
    assert again.attrs["time_compile"] == 0.0  # this process compiled before


def test_derivatives_errors_are_compared_within_their_recorded_rounding_floor():
    scene = SCENES["derivatives"]
    row = {"round_fxx": "2e-13", "err_fxx": "1.3e-08", "max_cond": "1e7", "round_lap": "nan"}
    assert scene.tolerance(row, "err_fxx") == (scene.rtol, scene.ROUNDING_FACTOR * 2e-13)
    assert scene.tolerance(row, "err_fxx_interior") == (scene.rtol, scene.ROUNDING_FACTOR * 2e-13)
    assert scene.tolerance(row, "err_lap") == (scene.rtol, scene.atol)  # no floor recorded
    assert scene.tolerance(row, "max_cond") == (scene.rtol, scene.atol)
    assert scene.tolerance({}, "err_fxx") == (scene.rtol, scene.atol)
    assert scene.ROUNDING_FACTOR == 1.0  # measured: the spread across code paths used <= 8.5 % of it
