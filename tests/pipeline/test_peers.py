"""The pycompadre peer (pipeline.peers), registered as a method: exact on polynomials, as
accurate as lsq on the same lists, in 2-D and 3-D (skipped when it is not installed)."""
from __future__ import annotations

import pytest

from pipeline import peers
from pipeline.cases import run_case
from pipeline.registry import SCENES


@pytest.mark.skipif(not peers.have_pycompadre(), reason="pycompadre (the optional peer) is not installed")
def test_pycompadre_peer_is_exact_on_polynomials_and_matches_lsq():
    scene = SCENES["derivatives"]
    base = {k: p.default for k, p in scene.params.items()}
    case = {**base, "n": 16, "order": 4, "function": "poly:4", "targets": ["fxx", "lap"]}
    pc = run_case("derivatives", {**case, "method": "pycompadre"})
    assert float(pc.err_fxx) < 1e-8 and float(pc.err_lap) < 1e-8
    # same points, order, weight and neighbour lists: errors on a smooth field agree closely
    s = {**case, "function": "sinsin", "order": 5}
    a = run_case("derivatives", {**s, "method": "pycompadre"})
    b = run_case("derivatives", {**s, "method": "lsq"})
    assert 0.5 < float(a.err_lap_interior) / float(b.err_lap_interior) < 2.0


@pytest.mark.skipif(not peers.have_pycompadre(), reason="pycompadre (the optional peer) is not installed")
def test_pycompadre_peer_on_the_k_nearest_matches_lsq():
    scene = SCENES["derivatives"]
    base = {k: p.default for k, p in scene.params.items()}
    s = {**base, "n": 24, "k": 27, "targets": ["fxx", "lap"]}
    a = run_case("derivatives", {**s, "method": "pycompadre"})
    b = run_case("derivatives", {**s, "method": "lsq"})
    assert 0.5 < float(a.err_lap_interior) / float(b.err_lap_interior) < 2.0


@pytest.mark.skipif(not peers.have_pycompadre(), reason="pycompadre (the optional peer) is not installed")
def test_pycompadre_peer_in_3d_is_exact_on_polynomials():
    # the layout check (f_xx column, Laplacian) and the operator work in 3-D too
    scene = SCENES["derivatives"]
    base = {k: p.default for k, p in scene.params.items()}
    case = {**base, "dim": 3, "n": 8, "order": 4, "function": "poly:4", "targets": ["fxx", "lap"]}
    pc = run_case("derivatives", {**case, "method": "pycompadre"})
    assert float(pc.err_fxx) < 1e-8 and float(pc.err_lap) < 1e-8
    assert peers.fxx_column(3) == 4 and peers.fxx_column(2) == 3
    assert "time_compile" in pc.attrs
