"""Tests of the regular-grid operators (FD eqs 4-6, IDO eqs 17-20) in mmsph_core.grid."""
from __future__ import annotations

import itertools
from fractions import Fraction
from math import factorial

import numpy as np
import pytest
import scipy.sparse as sp

from mmsph_core.grid import WALLS, fd_operators, fd_weights, ido_operators
from mmsph_core.points import lattice

AX = "xyz"


# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------
def multi_indices(dim, max_degree):
    """All exponent tuples of total degree <= max_degree."""
    return [e for e in itertools.product(range(max_degree + 1), repeat=dim)
            if sum(e) <= max_degree]


def monomial_derivative(expo, deriv, pts, centre):
    """d^deriv of prod (x_k - centre)^expo_k evaluated at pts."""
    out = np.ones(len(pts))
    for k, (e, d) in enumerate(zip(expo, deriv)):
        if d > e:
            return np.zeros(len(pts))
        out = out * (factorial(e) // factorial(e - d)) * (pts[:, k] - centre) ** (e - d)
    return out


def target_index(t, dim):
    return tuple(t[1:].count(AX[k]) for k in range(dim))


def rel_l2(err, exact):
    return np.sqrt(np.sum(err ** 2) / np.sum(exact ** 2))


def interior_mask(n, dim, width):
    """Nodes at least `width` nodes away from every wall."""
    i = np.arange(n)
    ok1 = (i >= width) & (i <= n - 1 - width)
    grids = np.meshgrid(*([ok1] * dim), indexing="ij")
    return np.logical_and.reduce([g.ravel() for g in grids])


def wall_adjacent_mask(n, dim):
    return ~interior_mask(n, dim, 1)


ALL_ODD0 = {w: ("odd", 0.0) for w in WALLS[:4]}
ALL_EVEN = {w: "even" for w in WALLS[:4]}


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
        errs.append(rel_l2(A @ f + c - ex, ex))
    return np.log2(errs[0] / errs[1])


@pytest.mark.parametrize("closure", ["one-sided", "mirror"])
def test_fd_convergence_order4(closure):
    assert fd_observed_order(4, closure) >= 3.8
    assert fd_observed_order(4, closure, "lap") >= 3.8


@pytest.mark.parametrize("closure", ["one-sided", "mirror"])
def test_fd_convergence_order2(closure):
    assert 1.8 <= fd_observed_order(2, closure) <= 2.3


# --------------------------------------------------------------------------------------
# Mirror closure with a symmetric test function, including the wall nodes
# --------------------------------------------------------------------------------------
PARITY_MIX = {"x-": "even", "x+": "even", "y-": ("odd", 1.0), "y+": ("odd", 0.0)}


def mix_field(p):
    """f = 1 - y + cos(pi x) sin(pi y) and its derivatives."""
    x, y = p.T
    pi = np.pi
    C, S, Cy, Sy = np.cos(pi * x), np.sin(pi * x), np.cos(pi * y), np.sin(pi * y)
    d = {
        "f": 1 - y + C * Sy, "fx": -pi * S * Sy, "fy": -1 + pi * C * Cy,
        "fxy": -pi ** 2 * S * Cy,
        "fxx": -pi ** 2 * C * Sy, "fyy": -pi ** 2 * C * Sy,
        "fxxx": pi ** 3 * S * Sy, "fyyy": -pi ** 3 * C * Cy,
        "fxyy": pi ** 3 * S * Sy, "fxxy": -pi ** 3 * C * Cy,
        "fxxxy": pi ** 4 * S * Cy, "fxyyy": pi ** 4 * S * Cy,
    }
    d["lap"] = d["fxx"] + d["fyy"]
    d["lap_x"] = d["fxxx"] + d["fxyy"]
    d["lap_y"] = d["fxxy"] + d["fyyy"]
    d["lap_xy"] = d["fxxxy"] + d["fxyyy"]
    return d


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


# --------------------------------------------------------------------------------------
# IDO: the printed formulas, eqs 19-20
# --------------------------------------------------------------------------------------
def _solve_exact(A, b):
    """Gauss-Jordan elimination in exact rational arithmetic (A square, nonsingular)."""
    n = len(A)
    M = [[Fraction(v) for v in row] + [Fraction(bi)] for row, bi in zip(A, b)]
    for c in range(n):
        p = next(r for r in range(c, n) if M[r][c] != 0)
        M[c], M[p] = M[p], M[c]
        M[c] = [v / M[c][c] for v in M[c]]
        for r in range(n):
            if r != c and M[r][c] != 0:
                M[r] = [a - M[r][c] * b for a, b in zip(M[r], M[c])]
    return [M[r][n] for r in range(n)]


def ido_weights_from_taylor(m):
    """Weights of f^(m)_i, m = 2 or 3, over (f_{i-1}, f_i, f_{i+1}) and (fx_{i-1}, fx_i,
    fx_{i+1}), Δx = 1, derived from the paper's Taylor series (eqs 17-18) truncated after
    the 5th derivative: the four equations

        f_{i±1} − f_i ∓ fx_i = Σ_{k=2..5} (±1)^k a_k / k!        (17)
        fx_{i±1} − fx_i      = Σ_{k=2..5} (±1)^(k−1) a_k / (k−1)! (18)

    for the unknowns a_2..a_5 are solved exactly, for each unit datum in turn."""
    rows = []
    for sgn in (1, -1):  # eq 17 at i+1, i-1
        rows.append([Fraction(sgn**k, factorial(k)) for k in range(2, 6)])
    for sgn in (1, -1):  # eq 18 at i+1, i-1
        rows.append([Fraction(sgn ** (k - 1), factorial(k - 1)) for k in range(2, 6)])
    wf, wg = [], []
    # data: f_{i-1}, f_i, f_{i+1}, fx_{i-1}, fx_i, fx_{i+1} -> right-hand sides of the four equations
    unit_rhs = {
        ("f", -1): [0, 1, 0, 0], ("f", 0): [-1, -1, 0, 0], ("f", 1): [1, 0, 0, 0],
        ("g", -1): [0, 0, 0, 1], ("g", 0): [-1, 1, -1, -1], ("g", 1): [0, 0, 1, 0],
    }
    for (kind, j), rhs in unit_rhs.items():
        a = _solve_exact(rows, rhs)[m - 2]
        (wf if kind == "f" else wg).append(a)
    return wf, wg


def test_ido_operator_rows_are_eq19_and_eq20_derived_from_the_taylor_series():
    """The interior rows of the operators ido_operators really builds, against the
    coefficients derived here from eqs 17-18 (not from the library's Hermite solver):

        f_xx,i  = 2 (f_{i+1} − 2 f_i + f_{i−1})/Δx² − (fx_{i+1} − fx_{i−1})/(2 Δx)   (19, corrected)
        f_xxx,i = (15/2)(f_{i+1} − f_{i−1})/Δx³ − (3/2)(fx_{i+1} + 8 fx_i + fx_{i−1})/Δx²   (20)
    """
    wf2, wg2 = ido_weights_from_taylor(2)
    assert wf2 == [2, -4, 2] and wg2 == [Fraction(1, 2), 0, Fraction(-1, 2)]  # 1/(2Δx), not 1/Δx
    wf3, wg3 = ido_weights_from_taylor(3)
    assert wf3 == [Fraction(-15, 2), 0, Fraction(15, 2)] and wg3 == [Fraction(-3, 2), -12, Fraction(-3, 2)]

    n, lo, hi = 11, -0.5, 1.7
    dx = (hi - lo) / n
    for closure in ("mirror", "one-sided"):
        ops = ido_operators(n, 1, ["fxx", "fxxx"], closure=closure,
                            parity={"x-": "even", "x+": ("odd", 0.4)}, lo=lo, hi=hi)
        for t, (wf, wg), m in (("fxx", (wf2, wg2), 2), ("fxxx", (wf3, wg3), 3)):
            A, c = ops[t]
            A = A.toarray()
            for i in (1, n // 2, n - 2):
                want = np.zeros(2 * n)
                want[i - 1:i + 2] = np.array(wf, float) / dx**m
                want[n + i - 1:n + i + 2] = np.array(wg, float) / dx ** (m - 1)
                np.testing.assert_allclose(A[i], want, rtol=1e-13, atol=1e-10 / dx**m, err_msg=(t, closure, i))
                assert c[i] == 0.0

    # what the misprinted slope term 1/Δx would give: on f = x² (f_xx = 2) the operator
    # gives 2, the printed formula 0
    x = lattice(n, 1, lo, hi)[:, 0]
    A, c = ido_operators(n, 1, ["fxx"], closure="one-sided", lo=lo, hi=hi)["fxx"]
    got = A @ np.concatenate([x**2, 2 * x]) + c
    np.testing.assert_allclose(got, 2.0, rtol=1e-12)
    i = n // 2
    printed = 2 * (x[i + 1] ** 2 - 2 * x[i] ** 2 + x[i - 1] ** 2) / dx**2 - (2 * x[i + 1] - 2 * x[i - 1]) / dx
    assert abs(printed) < 1e-10


@pytest.mark.parametrize("closure", ["mirror", "one-sided"])
def test_ido_1d_interior_rows_term_by_term(closure):
    n, lo, hi = 9, -1.0, 2.0
    dx = (hi - lo) / n
    ops = ido_operators(n, 1, ["fxx", "fxxx", "lap", "lap_x"], closure=closure,
                        parity={"x-": "even", "x+": ("odd", 1.0)}, lo=lo, hi=hi)
    for t in ("fxx", "lap"):
        A = ops[t][0].toarray()
        assert A.shape == (n, 2 * n)
        for i in range(1, n - 1):
            row = np.zeros(2 * n)
            # eq 19: 2(f_{i+1} - 2 f_i + f_{i-1})/dx^2 - (fx_{i+1} - fx_{i-1})/(2 dx)
            row[[i - 1, i, i + 1]] = np.array([2, -4, 2]) / dx ** 2
            row[n + i + 1] -= 1 / (2 * dx)
            row[n + i - 1] += 1 / (2 * dx)
            np.testing.assert_allclose(A[i], row, rtol=1e-12, atol=1e-12)
    for t in ("fxxx", "lap_x"):
        A = ops[t][0].toarray()
        for i in range(1, n - 1):
            row = np.zeros(2 * n)
            # eq 20: (15/2)(f_{i+1} - f_{i-1})/dx^3 - (3/2)(fx_{i+1} + 8 fx_i + fx_{i-1})/dx^2
            row[i + 1] += 7.5 / dx ** 3
            row[i - 1] -= 7.5 / dx ** 3
            row[[n + i - 1, n + i, n + i + 1]] = -1.5 * np.array([1, 8, 1]) / dx ** 2
            np.testing.assert_allclose(A[i], row, rtol=1e-12, atol=1e-12)


def test_ido_1d_mirror_wall_rows():
    n, dx = 6, 1 / 6
    A, c = ido_operators(n, 1, ["fxx"], parity={"x-": ("odd", 3.0), "x+": "even"})["fxx"]
    A = A.toarray()
    # node 0: ghost f_{-1} = 2*3 - f_0, ghost fx_{-1} = +fx_0 (f odd -> f_x even)
    np.testing.assert_allclose(A[0, :2], np.array([-4 - 2, 2]) / dx ** 2)
    np.testing.assert_allclose(A[0, n:n + 2], np.array([0.5, -0.5]) / dx)
    assert c[0] == pytest.approx(2 * 3.0 * 2 / dx ** 2)
    # node n-1: ghost f_n = f_{n-1}, ghost fx_n = -fx_{n-1} (f even -> f_x odd)
    np.testing.assert_allclose(A[-1, n - 2:n], np.array([2, -4 + 2]) / dx ** 2)
    np.testing.assert_allclose(A[-1, 2 * n - 2:], np.array([0.5, 0.5]) / dx)
    assert c[-1] == 0.0


# --------------------------------------------------------------------------------------
# IDO: exactness on polynomials
# --------------------------------------------------------------------------------------
IDO_DERIVS = {
    1: {"fxx": [(2,)], "fxxx": [(3,)], "lap": [(2,)], "lap_x": [(3,)]},
    2: {"fxx": [(2, 0)], "fyy": [(0, 2)], "fxxx": [(3, 0)], "fyyy": [(0, 3)],
        "fxyy": [(1, 2)], "fxxy": [(2, 1)], "fxxxy": [(3, 1)], "fxyyy": [(1, 3)],
        "lap": [(2, 0), (0, 2)], "lap_x": [(3, 0), (1, 2)], "lap_y": [(2, 1), (0, 3)],
        "lap_xy": [(3, 1), (1, 3)]},
}
MOMENTS = {1: [(0,), (1,)], 2: [(0, 0), (1, 0), (0, 1), (1, 1)]}


def ido_errors(n, dim, closure, parity, max_degree, degrees, lo=0.0, hi=1.0):
    """{(target, expo): max error over the tested nodes} for monomials of given degrees."""
    pts = lattice(n, dim, lo, hi)
    centre = 0.5 * (lo + hi) - 0.15
    targets = list(IDO_DERIVS[dim])
    ops = ido_operators(n, dim, targets, closure=closure, parity=parity, lo=lo, hi=hi)
    mask = np.ones(len(pts), bool) if closure == "one-sided" else interior_mask(n, dim, 1)
    out = {}
    for expo in multi_indices(dim, max_degree):
        if sum(expo) not in degrees:
            continue
        u = np.concatenate([monomial_derivative(expo, mo, pts, centre)
                            for mo in MOMENTS[dim]])
        for t in targets:
            A, c = ops[t]
            ex = sum(monomial_derivative(expo, d, pts, centre) for d in IDO_DERIVS[dim][t])
            err = np.abs((A @ u + c - ex)[mask]).max()
            out[t, expo] = err / (1 + np.abs(ex).max())
    return out


@pytest.mark.parametrize("dim, n", [(1, 9), (2, 8)])
@pytest.mark.parametrize("closure", ["mirror", "one-sided"])
def test_ido_exact_degree_5(dim, n, closure):
    parity = {w: "even" for w in WALLS[:2 * dim]}
    errs = ido_errors(n, dim, closure, parity, 5, range(6), lo=-0.5, hi=1.5)
    bad = {k: v for k, v in errs.items() if v > 1e-9}
    assert not bad


# First total degree at which a target is no longer exact at the tested nodes. fxx, fyy,
# lap (eq 19 on f) fail at degree 6. Eq 20 sees only odd powers about node i, so at
# interior nodes it first fails at degree 7; the mixed pieces act on f_x or f_y, which
# are one degree lower than f, so they fail one degree later still. The one-sided end
# stencils are not symmetric: eq-20 pieces on f fail at degree 6 there.
FIRST_FAIL = {
    (1, "mirror"): {"fxx": 6, "lap": 6, "fxxx": 7, "lap_x": 7},
    (1, "one-sided"): {"fxx": 6, "lap": 6, "fxxx": 6, "lap_x": 6},
    (2, "mirror"): {"fxx": 6, "fyy": 6, "lap": 6, "fxxx": 7, "fyyy": 7, "fxyy": 7,
                    "fxxy": 7, "lap_x": 7, "lap_y": 7, "fxxxy": 8, "fxyyy": 8,
                    "lap_xy": 8},
    (2, "one-sided"): {"fxx": 6, "fyy": 6, "lap": 6, "fxxx": 6, "fyyy": 6, "fxyy": 7,
                       "fxxy": 7, "lap_x": 6, "lap_y": 6, "fxxxy": 7, "fxyyy": 7,
                       "lap_xy": 7},
}


@pytest.mark.parametrize("dim, n", [(1, 9), (2, 8)])
@pytest.mark.parametrize("closure", ["mirror", "one-sided"])
def test_ido_exactness_boundary_beyond_degree_5(dim, n, closure):
    parity = {w: "even" for w in WALLS[:2 * dim]}
    errs = ido_errors(n, dim, closure, parity, 8, range(6, 9))
    first = FIRST_FAIL[dim, closure]
    assert set(first) == set(IDO_DERIVS[dim])
    for t, k in first.items():
        for deg in range(6, k):
            assert max(v for (tt, e), v in errs.items() if tt == t and sum(e) == deg) < 1e-9
        assert max(v for (tt, e), v in errs.items() if tt == t and sum(e) == k) > 1e-6, t


# --------------------------------------------------------------------------------------
# IDO: convergence with mirror closure (including wall nodes) and one-sided closure
# --------------------------------------------------------------------------------------
IDO_TARGETS_2D = ["fxx", "fyy", "lap", "fxxx", "fyyy", "fxyy", "fxxy",
                  "lap_x", "lap_y", "lap_xy"]


@pytest.mark.parametrize("closure", ["mirror", "one-sided"])
def test_ido_2d_convergence_full_order(closure):
    errs = {t: [] for t in IDO_TARGETS_2D}
    walls = {t: [] for t in IDO_TARGETS_2D}
    for n in (40, 80):
        p = lattice(n, 2)
        d = mix_field(p)
        u = np.concatenate([d["f"], d["fx"], d["fy"], d["fxy"]])
        ops = ido_operators(n, 2, IDO_TARGETS_2D, closure=closure, parity=PARITY_MIX)
        wall = wall_adjacent_mask(n, 2)
        for t in IDO_TARGETS_2D:
            A, c = ops[t]
            assert A.shape == (n * n, 4 * n * n)
            e = A @ u + c - d[t]
            errs[t].append(rel_l2(e, d[t]))
            walls[t].append(np.abs(e[wall]).max())
    # With the one-sided closure the third-derivative end stencils (eq 20 pieces) are
    # only O(dx^3) (degree-5 Hermite, 3rd derivative, off-centre); on a fraction ~dx of
    # the nodes that gives a relative L2 order of 3.5 and a max-norm order of 3.
    third = {"fxxx", "fyyy", "lap_x", "lap_y", "lap_xy"}
    for t in IDO_TARGETS_2D:
        p_l2 = np.log2(errs[t][0] / errs[t][1])
        p_wall = np.log2(walls[t][0] / walls[t][1])
        if closure == "mirror" or t not in third:
            assert p_l2 >= 3.8, (t, errs[t])
            assert p_wall >= 3.8, (t, walls[t])
        else:
            assert p_l2 >= 3.3, (t, errs[t])
            assert p_wall >= 2.8, (t, walls[t])


def test_ido_mirror_parity_of_moments_matters():
    n = 40
    p = lattice(n, 2)
    d = mix_field(p)
    u = np.concatenate([d["f"], d["fx"], d["fy"], d["fxy"]])
    good = ido_operators(n, 2, ["lap_xy"], parity=PARITY_MIX)["lap_xy"]
    wrong = ido_operators(n, 2, ["lap_xy"], parity=dict(PARITY_MIX, **{"x-": ("odd", 0.0)}))
    e_good = np.abs(good[0] @ u + good[1] - d["lap_xy"]).max()
    e_wrong = np.abs(wrong["lap_xy"][0] @ u + wrong["lap_xy"][1] - d["lap_xy"]).max()
    assert e_wrong > 100 * e_good


def test_ido_1d_mirror_convergence_with_wall_value():
    # f = 2 + sin(pi x / 2)... odd about 2 at x = 0 would need f(-x) = 4 - f(x):
    # f = 2 + sin(3 pi x / 2): odd about 2 at x=0, even at x=1 (cos(3pi/2)=0).
    k = 1.5 * np.pi
    errs = []
    for n in (20, 40):
        x = lattice(n, 1)[:, 0]
        u = np.concatenate([2 + np.sin(k * x), k * np.cos(k * x)])
        ops = ido_operators(n, 1, ["fxx", "fxxx"], parity={"x-": ("odd", 2.0), "x+": "even"})
        e2 = ops["fxx"][0] @ u + ops["fxx"][1] + k ** 2 * np.sin(k * x)
        e3 = ops["fxxx"][0] @ u + ops["fxxx"][1] + k ** 3 * np.cos(k * x)
        errs.append((np.abs(e2).max(), np.abs(e3).max()))
    assert np.log2(errs[0][0] / errs[1][0]) >= 3.8
    assert np.log2(errs[0][1] / errs[1][1]) >= 3.8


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


def test_ido_validation_messages():
    with pytest.raises(ValueError, match="lap_z"):
        ido_operators(8, 2, ["lap_z"], parity=ALL_EVEN)
    with pytest.raises(ValueError, match="fyy"):
        ido_operators(8, 1, ["fyy"], parity={"x-": "even", "x+": "even"})
    with pytest.raises(ValueError, match="dim"):
        ido_operators(8, 3, ["lap"], parity=ALL_EVEN)
    with pytest.raises(ValueError, match="upwind"):
        ido_operators(8, 1, ["fxx"], closure="upwind")
    with pytest.raises(ValueError, match="'x-'"):
        ido_operators(8, 1, ["fxx"], closure="mirror")
    with pytest.raises(ValueError, match="n must be"):
        ido_operators(2, 1, ["fxx"], closure="one-sided")


def test_grid_builders_return_operators_like_every_builder():
    """fd_operators and ido_operators give an Operator (shape-checked apply, the algebra),
    whose terms still unpack as (A, c)."""
    from mmsph_core.operator import Affine, Operator
    n = 8
    x = (np.arange(n) + 0.5) / n
    X, Y = np.meshgrid(x, x, indexing="ij")
    f = (X ** 2 + X * Y).ravel()
    fd = fd_operators(n, 2, ["fxx", "lap"], order=4)
    assert isinstance(fd, Operator) and fd.method == "fd" and fd.n_moments == 1 and list(fd) == ["fxx", "lap"]
    A, c = fd["lap"]
    assert isinstance(fd["lap"], Affine)
    np.testing.assert_allclose(fd.apply("lap", f), A @ f + c)
    np.testing.assert_allclose(fd.apply("lap", f), 2.0, atol=1e-9)
    ido = ido_operators(n, 2, ["lap"], parity=ALL_EVEN)
    assert ido.method == "ido" and ido.n_moments == 4
    u = np.array([f, (2 * X + Y).ravel(), X.ravel(), np.ones(n * n)])
    with pytest.raises(ValueError, match="transposed"):
        ido.apply("lap", u.T)
    interior = ((X > 0.2) & (X < 0.8) & (Y > 0.2) & (Y < 0.8)).ravel()
    np.testing.assert_allclose(ido.apply("lap", u)[interior], 2.0, atol=1e-9)


def _transposed_mix(p):
    """mix_field with x and y swapped: f = 1 − x + sin(πx) cos(πy), valued walls at x = 0, 1."""
    d = mix_field(p[:, ::-1])
    swap = str.maketrans("xy", "yx")
    def renamed(k):
        head, tail = ("lap", k[3:]) if k.startswith("lap") else ("f", k[1:])
        return head + "".join(sorted(tail.translate(swap)))
    return {renamed(k): v for k, v in d.items()}


PARITY_X_VALUED = {"x-": ("odd", 1.0), "x+": ("odd", 0.0), "y-": "even", "y+": "even"}


@pytest.mark.parametrize("builder", ["fd", "ido"])
def test_the_walls_of_x_carry_their_values_into_summed_targets_as_those_of_y_do(builder):
    """The Laplacian is a sum of pieces (f_xx + f_yy), each with its own offset; the field
    of test_fd_mirror_full_order_at_walls with x and y swapped puts the wall values on the
    x walls, whose piece is not the last: the offsets must add up, and the operator is of
    full order at the walls."""
    errs = []
    for n in (20, 40):
        p = lattice(n, 2)
        d = _transposed_mix(p)
        if builder == "fd":
            A, c = fd_operators(n, 2, ["lap"], order=4, closure="mirror", parity=PARITY_X_VALUED)["lap"]
            got = A @ d["f"] + c
        else:
            A, c = ido_operators(n, 2, ["lap"], parity=PARITY_X_VALUED)["lap"]
            got = A @ np.concatenate([d["f"], d["fx"], d["fy"], d["fxy"]]) + c
        assert np.abs(c).max() > 0
        errs.append(np.abs(got - d["lap"])[wall_adjacent_mask(n, 2)].max())
    assert errs[1] < 1e-3 and np.log2(errs[0] / errs[1]) >= 3.8, errs
