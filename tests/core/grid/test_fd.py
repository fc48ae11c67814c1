"""Finite differences on the regular grid (mmsph_core.grid.fd, eqs 4-6): Fornberg weights, the
exactness boundary, convergence, mirror closures with valued walls, argument checks."""
from __future__ import annotations

from math import factorial

import numpy as np
import pytest
import scipy.sparse as sp

from mmsph_core.grid import WALLS, fd_operators, fd_weights
from mmsph_core.points import lattice

from support.grid import (ALL_EVEN, PARITY_MIX, interior_mask, mix_field, monomial_derivative, multi_indices,
                          rel_l2_of_error, target_index, wall_adjacent_mask)
from support.polys import rel_l2


ALL_ODD0 = {w: ("odd", 0.0) for w in WALLS[:4]}


# --------------------------------------------------------------------------------------
# Fornberg
# --------------------------------------------------------------------------------------
def test_fornberg_classic_central_stencils():
    np.testing.assert_allclose(fd_weights(0, [-1, 0, 1], 1), [-0.5, 0, 0.5], atol=1e-14)
    np.testing.assert_allclose(fd_weights(0, [-1, 0, 1], 2), [1, -2, 1], atol=1e-14)
    np.testing.assert_allclose(fd_weights(0, [-2, -1, 0, 1, 2], 1) * 12,
                               [1, -8, 0, 8, -1], atol=1e-13)
    np.testing.assert_allclose(fd_weights(0, [-2, -1, 0, 1, 2], 2) * 12,
                               [-1, 16, -30, 16, -1], atol=1e-13)
    np.testing.assert_allclose(fd_weights(0, [-2, -1, 0, 1, 2], 0), [0, 0, 1, 0, 0],
                               atol=1e-14)
    # one-sided second-order first derivative
    np.testing.assert_allclose(fd_weights(0, [0, 1, 2], 1), [-1.5, 2, -0.5], atol=1e-14)
    # scaling with the spacing: weights ~ h^-m
    np.testing.assert_allclose(fd_weights(1.0, [0.9, 1.0, 1.1], 2), [100, -200, 100],
                               rtol=1e-10)


def test_fornberg_exact_on_polynomials_random_nodes():
    rng = np.random.default_rng(3)
    xs = np.sort(rng.uniform(-1, 1, 6))
    x0 = 0.17
    for m in range(4):
        w = fd_weights(x0, xs, m)
        for k in range(8):
            exact = factorial(k) / factorial(k - m) * x0 ** (k - m) if k >= m else 0.0
            got = w @ xs ** k
            if k < len(xs):
                assert got == pytest.approx(exact, abs=1e-9)
            elif k == len(xs):
                assert abs(got - exact) > 1e-6


@pytest.mark.parametrize("xs, m", [([0, 1], 2), ([0, 0, 1], 1), ([0, 1, 2], -1)])
def test_fornberg_rejects_bad_input(xs, m):
    with pytest.raises(ValueError):
        fd_weights(0.0, xs, m)


# --------------------------------------------------------------------------------------
# FD: exactness boundary
# --------------------------------------------------------------------------------------
def fd_should_be_exact(expo, deriv, order):
    """Product stencils are exact iff every differentiated factor is exact (degree <=
    order + m - 1), or some factor is differentiated away exactly (degree < m)."""
    if any(e < d for e, d in zip(expo, deriv)):
        return True
    return all(e <= order + d - 1 for e, d in zip(expo, deriv) if d > 0)


def check_fd_exactness(n, dim, targets, order, closure, lo, hi, parity=None):
    pts = lattice(n, dim, lo, hi)
    centre = 0.5 * (lo + hi) + 0.1
    ops = fd_operators(n, dim, targets, order=order, closure=closure, parity=parity,
                       lo=lo, hi=hi)
    mask = (np.ones(len(pts), bool) if closure == "one-sided"
            else interior_mask(n, dim, order // 2 + 1))
    checked_fail = 0
    for t in targets:
        A, c = ops[t]
        deriv = target_index(t, dim)
        for expo in multi_indices(dim, order + max(deriv) + 2):
            f = monomial_derivative(expo, (0,) * dim, pts, centre)
            ex = monomial_derivative(expo, deriv, pts, centre)
            err = np.abs((A @ f + c - ex)[mask]).max()
            if fd_should_be_exact(expo, deriv, order):
                assert err < 1e-8 * (1 + np.abs(ex).max()), (t, expo, err)
            else:
                checked_fail += 1
                assert err > 1e-6, (t, expo, err)
    assert checked_fail > 0


@pytest.mark.parametrize("order", [2, 4])
@pytest.mark.parametrize("closure", ["one-sided", "mirror"])
def test_fd_exactness_1d(order, closure):
    check_fd_exactness(12, 1, ["fx", "fxx", "fxxx"], order, closure, -0.3, 0.7,
                       parity={"x-": "even", "x+": ("odd", 2.0)})


@pytest.mark.parametrize("order", [2, 4])
@pytest.mark.parametrize("closure", ["one-sided", "mirror"])
def test_fd_exactness_2d(order, closure):
    check_fd_exactness(11, 2, ["fx", "fy", "fxx", "fyy", "fxy", "fxyy"], order, closure,
                       0.0, 2.0, parity=ALL_EVEN)


@pytest.mark.parametrize("order", [2, 4])
def test_fd_lap_exactness_one_sided(order):
    for dim, n in [(1, 10), (2, 10), (3, 7)]:
        pts = lattice(n, dim)
        A, c = fd_operators(n, dim, ["lap"], order=order)["lap"]
        assert np.all(c == 0)
        for expo in multi_indices(dim, order + 2):
            f = monomial_derivative(expo, (0,) * dim, pts, 0.3)
            ex = sum(monomial_derivative(expo, tuple(2 * (a == k) for a in range(dim)),
                                         pts, 0.3) for k in range(dim))
            err = np.abs(A @ f - ex).max()
            if sum(expo) <= order + 1:
                assert err < 1e-8 * (1 + np.abs(ex).max())
            elif max(expo) == order + 2:
                assert err > 1e-6


def test_fd_one_sided_uses_order_plus_m_points_near_walls():
    n = 10
    ops = fd_operators(n, 1, ["fx", "fxx"], order=4)
    assert ops["fx"][0][0].nnz == 5 and ops["fx"][0][5].nnz == 4  # central: centre weight 0
    assert ops["fxx"][0][0].nnz == 6 and ops["fxx"][0][1].nnz == 6
    assert ops["fxx"][0][5].nnz == 5


def test_fd_mixed_is_kronecker_product():
    n = 7
    ops1 = fd_operators(n, 1, ["fx", "fxx"], order=4)
    ops2 = fd_operators(n, 2, ["fxy", "fxyy"], order=4)
    np.testing.assert_allclose(ops2["fxy"][0].toarray(),
                               np.kron(ops1["fx"][0].toarray(), ops1["fx"][0].toarray()))
    np.testing.assert_allclose(ops2["fxyy"][0].toarray(),
                               np.kron(ops1["fx"][0].toarray(), ops1["fxx"][0].toarray()))


def test_fd_returns_only_requested_csr():
    ops = fd_operators(8, 2, ["fy"], order=2)
    assert set(ops) == {"fy"}
    A, c = ops["fy"]
    assert sp.isspmatrix_csr(A) and A.shape == (64, 64) and c.shape == (64,)


# --------------------------------------------------------------------------------------
# FD: convergence
# --------------------------------------------------------------------------------------
def fd_observed_order(order, closure, target="fxx"):
    errs = []
    for n in (40, 80):
        p = lattice(n, 2)
        x, y = p.T
        f = np.sin(np.pi * x) * np.sin(np.pi * y)
        ex = {"fxx": -np.pi ** 2 * f, "lap": -2 * np.pi ** 2 * f}[target]
        A, c = fd_operators(n, 2, [target], order=order, closure=closure,
                            parity=ALL_ODD0)[target]
        errs.append(rel_l2_of_error(A @ f + c - ex, ex))
    return np.log2(errs[0] / errs[1])


@pytest.mark.parametrize("closure", ["one-sided", "mirror"])
def test_fd_convergence_order4(closure):
    assert fd_observed_order(4, closure) >= 3.8
    assert fd_observed_order(4, closure, "lap") >= 3.8


@pytest.mark.parametrize("closure", ["one-sided", "mirror"])
def test_fd_convergence_order2(closure):
    assert 1.8 <= fd_observed_order(2, closure) <= 2.3


def test_fd_mirror_full_order_at_walls():
    targets = ["fx", "fy", "fxx", "fyy", "fxy", "lap"]
    errs = {t: [] for t in targets}
    for n in (40, 80):
        p = lattice(n, 2)
        d = mix_field(p)
        ops = fd_operators(n, 2, targets, order=4, closure="mirror", parity=PARITY_MIX)
        wall = wall_adjacent_mask(n, 2)
        for t in targets:
            A, c = ops[t]
            errs[t].append(np.abs(A @ d["f"] + c - d[t])[wall].max())
    for t in targets:
        assert np.log2(errs[t][0] / errs[t][1]) >= 3.8, (t, errs[t])


def test_fd_mirror_wrong_wall_value_fails():
    n = 40
    p = lattice(n, 2)
    d = mix_field(p)
    wrong = dict(PARITY_MIX, **{"y-": ("odd", 0.0)})
    A, c = fd_operators(n, 2, ["fyy"], order=4, closure="mirror", parity=wrong)["fyy"]
    assert np.abs(A @ d["f"] + c - d["fyy"]).max() > 1.0


PI = np.pi


def test_fd4_convergence_on_grid():
    errs = []
    for n in (40, 80):
        pts = lattice(n, 2)
        x, y = pts.T
        A, c = fd_operators(n, 2, ["fxx"], order=4, closure="one-sided")["fxx"]
        f = np.sin(PI * x) * np.sin(PI * y)
        errs.append(rel_l2(A @ f + c, -PI**2 * f))
    assert np.log2(errs[0] / errs[1]) >= 3.8


# --------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------
def test_fd_validation_messages():
    with pytest.raises(ValueError, match="fq"):
        fd_operators(8, 2, ["fq"])
    with pytest.raises(ValueError, match="fz"):
        fd_operators(8, 2, ["fz"])
    with pytest.raises(ValueError, match="periodic"):
        fd_operators(8, 2, ["fx"], closure="periodic")
    with pytest.raises(ValueError, match="order"):
        fd_operators(8, 2, ["fx"], order=3)
    with pytest.raises(ValueError, match="n=5"):
        fd_operators(5, 1, ["fxx"], order=4)          # one-sided fxx needs 6 nodes
    with pytest.raises(ValueError, match="'y\\+'"):
        fd_operators(8, 2, ["fx"], closure="mirror",
                     parity={"x-": "even", "x+": "even", "y-": "even"})
    with pytest.raises(ValueError, match="'y-'"):
        fd_operators(8, 1, ["fx"], closure="mirror",
                     parity={"x-": "even", "x+": "even", "y-": "even"})
    with pytest.raises(ValueError, match="rule"):
        fd_operators(8, 1, ["fx"], closure="mirror", parity={"x-": "even", "x+": "cold"})
    with pytest.raises(ValueError, match="lo"):
        fd_operators(8, 1, ["fx"], lo=1.0, hi=0.0)
