"""The grouped arguments of fit (mmsph_core.lsq.options): validated on construction, frozen,
the meaning of a number, an array and precomputed lists, and every setting taken from them."""
from __future__ import annotations

import importlib
from pathlib import Path

import numpy as np
import pytest

from mmsph_core import Box, Fallback, FitOptions, Mirror, Nearest, Parity, Radius, find_neighbors, fit
from mmsph_core.lsq.compiled import kernels

from support.clouds import PTS, RE


@pytest.mark.parametrize("make, match", [
    (lambda: Radius(0.0), r"Radius\(value=0.0\): the support radius must be a finite number > 0"),
    (lambda: Radius(-1), r"Radius\(value=-1\)"),
    (lambda: Radius(float("nan")), r"Radius\(value=nan\)"),
    (lambda: Radius("wide"), r"Radius\(value='wide'\): allowed are a number > 0 or a 1-D array"),
    (lambda: Radius(np.ones((2, 2))), r"one value per target, got shape \(2, 2\)"),
    (lambda: Radius(np.array([0.1, 0.0, 0.2])), r"entry 1 is 0.0"),
    (lambda: Nearest(0), r"Nearest\(k=0\): k must be a whole number >= 1"),
    (lambda: Nearest(2.5), r"Nearest\(k=2.5\)"),
    (lambda: Nearest(True), r"Nearest\(k=True\)"),
    (lambda: Fallback("ignore"), r"Fallback\(policy='ignore'\): unknown policy; allowed: \('enlarge', 'error'\)"),
    (lambda: Fallback(cond_max=0.5), r"Fallback\(cond_max=0.5\): must be a number > 1"),
    (lambda: Fallback(grow=1.0), r"Fallback\(grow=1.0\): the growth factor must be a finite number > 1"),
    (lambda: Fallback(max_grow=-1), r"Fallback\(max_grow=-1\): must be a whole number >= 0"),
    (lambda: FitOptions(solver="lu"), r"FitOptions\(solver='lu'\): unknown solver; allowed: \('qr', 'cholesky'\)"),
    (lambda: FitOptions(workers=0), r"FitOptions\(workers=0\): must be None or a whole number >= 1"),
    (lambda: FitOptions(compiled="yes"), r"FitOptions\(compiled='yes'\): allowed: None \(automatic\), True or False"),
    (lambda: FitOptions(lanes_max_rows=-1), r"FitOptions\(lanes_max_rows=-1\)"),
    (lambda: FitOptions(chunk=0), r"FitOptions\(chunk=0\): must be None or a whole number >= 1"),
    (lambda: FitOptions(chunk_rows=0), r"FitOptions\(chunk_rows=0\)"),
    (lambda: FitOptions(sort_by_count=None), r"FitOptions\(sort_by_count=None\): must be True or False"),
    (lambda: FitOptions(exact_cond=1), r"FitOptions\(exact_cond=1\): must be True or False"),
])
def test_bad_options_name_the_value_and_what_is_allowed(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_good_options_are_frozen_values():
    assert Radius(0.25).value == 0.25
    np.testing.assert_array_equal(Radius([0.1, 0.2]).value, [0.1, 0.2])
    assert Nearest(np.int64(12)).k == 12 and type(Nearest(np.int64(12)).k) is int
    o = FitOptions(workers=2, compiled=False, chunk=10)
    with pytest.raises(AttributeError):
        o.workers = 3
    assert Fallback() == Fallback("enlarge", 1e10, 1.25, 10)


@pytest.mark.parametrize("k", [30, np.int64(30)])
def test_a_whole_number_of_neighbours_is_refused_not_read_as_a_radius(k):
    """``neighbors=30`` reads as 30 neighbours, but a plain number is a radius: every stencil
    then held every point (err 5.4e-2 against 1.1e-4 with Nearest(30)). A whole number is
    refused, naming both meanings; a float stays an absolute radius."""
    from mmsph_core.methods import LeastSquaresSettings

    with pytest.raises(TypeError, match=r"neighbors=30 is a whole number.*Nearest\(30\).*Radius\(30\.0\)"):
        fit(PTS, ["fxx"], 3, "lsq", neighbors=k)
    with pytest.raises(ValueError, match=r"neighbors=30 is a whole number.*Nearest\(30\).*Radius\(30\.0\)"):
        LeastSquaresSettings(neighbors=k)
    assert LeastSquaresSettings(neighbors=RE).neighbors.value == RE
    counted = fit(PTS, ["fxx"], 3, "lsq", neighbors=Nearest(30))
    assert np.median(counted.diagnostics.n_neighbors) == 30  # (a tie at the 30th distance counts too)


def test_a_plain_number_an_array_and_lists_are_the_same_neighbours():
    a = fit(PTS, ["lap"], 4, neighbors=RE)
    b = fit(PTS, ["lap"], 4, neighbors=Radius(RE))
    c = fit(PTS, ["lap"], 4, neighbors=Radius(np.full(len(PTS), RE)))
    d = fit(PTS, ["lap"], 4, neighbors=find_neighbors(PTS, radius=RE))
    for o in (b, c, d):
        assert np.array_equal(a.matrices["lap"].data, o.matrices["lap"].data)
        assert np.array_equal(a.matrices["lap"].indices, o.matrices["lap"].indices)


def test_no_module_level_configuration_remains():
    names = ("WORKERS", "ACCEL", "LANES_MAX_ROWS", "CHUNK_ROWS", "SORT_BY_COUNT", "SORT_WINDOW")
    for mod in ("", ".options", ".sampling", ".dense", ".compiled", ".assemble", ".driver"):
        m = importlib.import_module("mmsph_core.lsq" + mod)
        assert not [n for n in names if hasattr(m, n)], mod
    import mmsph_core
    from mmsph_core import lsq
    root = Path(mmsph_core.__file__).parent
    assert Path(lsq.__file__).parent == root / "lsq"
    assert not (root / "lsq.py").exists() and not (root / "_lsq_kernels.py").exists()


@pytest.mark.parametrize("method", ["lsq", "mado"])
def test_everything_comes_from_the_options(method):
    """workers 1 and 2 give identical matrices; chunk sizes and sorting change rounding only;
    compiled and numpy kernels agree to rounding; one fit's options leave the next fit alone."""
    odd = Mirror(Box.unit(2), Parity({w: ("odd", 0.5) for w in ("x-", "x+", "y-", "y+")}))

    def build(**kw):
        return fit(PTS, ["lap", "fxx"], 4, method, neighbors=RE, boundary=odd, options=FitOptions(**kw))

    base = build()
    one, two = build(workers=1, chunk=17), build(workers=2, chunk=17)
    for t in base.matrices:
        assert np.array_equal(one.matrices[t].data, two.matrices[t].data)
        assert np.array_equal(one.offsets[t], two.offsets[t])
    variants = [build(chunk=17, sort_by_count=False), build(chunk_rows=500), build(lanes_max_rows=0)]
    if kernels() is not None:
        variants += [build(compiled=False), build(compiled=True)]
    for op in variants:
        for t in base.matrices:
            A, B = base.matrices[t], op.matrices[t]
            assert np.array_equal(A.indices, B.indices)
            np.testing.assert_allclose(B.data, A.data, rtol=0, atol=1e-11 * np.abs(A.data).max())
    again = build()
    for t in base.matrices:
        assert np.array_equal(base.matrices[t].data, again.matrices[t].data)
