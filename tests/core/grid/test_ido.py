"""IDO on the regular grid (mmsph_core.grid.ido, eqs 17-20): the printed formulas derived from
the Taylor series, exactness on polynomials, convergence with mirror and one-sided closures,
argument checks."""
from __future__ import annotations

from fractions import Fraction
from math import factorial

import numpy as np
import pytest

from mmsph_core.grid import WALLS, ido_operators
from mmsph_core.points import lattice

from support.grid import (ALL_EVEN, PARITY_MIX, interior_mask, mix_field, monomial_derivative, multi_indices,
                          rel_l2_of_error, wall_adjacent_mask)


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
            errs[t].append(rel_l2_of_error(e, d[t]))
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
