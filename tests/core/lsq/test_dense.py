"""The batched dense least squares (mmsph_core.lsq.dense): lsq and mado stencils against an
independent dense weighted least-squares solve, QR against the normal equations, the
in-place QR, and the condition estimate.

The polynomial-exactness tests (tests/core/lsq/test_driver.py) cannot see the weights: any
positive weighting reproduces a polynomial of degree <= p exactly. So a wrong weight function,
or mado gradient rows weighted differently from eq 24 as documented, passes them all.
Here the least-squares problem of a few target points is built from the formulas alone,
on NON-polynomial data, and solved with ``numpy.linalg.lstsq``; the library's f_xx and
Laplacian at those points must agree to 1e-9 (relative), while the alternatives named
below differ by far more (``test_the_data_tell_the_weightings_apart``).

The problem (docs/method.md, "Least squares"; paper eqs 7-8 and 21-24), for target i
and its neighbours j ≠ i with |x_j − x_i| < re, offsets Δ = x_j − x_i, s = Δ / re,
w_j = (1 − |s|)², unknowns u_α = re^|α| D^α f:

* lsq (value sampling), 1 <= |α| <= p:
  minimise Σ_j w_j R_j², R_j = Σ_α u_α s^α/α! − (f_j − f_i)                      (7), (8)
* mado (value + gradient sampling), 2 <= |α| <= p, f_i and ∇f_i known:
  minimise Σ_j w_j (R_j² + re² Σ_k R_k,j²) with
  R_j   = Σ_α u_α s^α/α!       − (f_j − f_i − Σ_k f_k,i Δ_k)                   (21)
  R_k,j = Σ_α u_α re^(−1) ∂_{s_k}(s^α/α!) − (f_k,j − f_k,i)                     (22, 23)
  i.e. rows √w_j R_j and √w_j re R_k,j.

f_xx = u_(2,0) / re², ∇²f = (u_(2,0) + u_(0,2)) / re²."""
from __future__ import annotations

from math import factorial

import numpy as np
import pytest

from mmsph_core import Fallback, FitOptions, find_neighbors, fit, jitter, lattice, multi_indices
from mmsph_core.lsq.compiled import kernels
from mmsph_core.lsq.dense import householder
from mmsph_core.lsq.sampling import Problem, design
from mmsph_core.weights import weight

from support.clouds import cloud, jittered_cloud
from support.polys import RandomPolynomial


HAVE_NUMBA = kernels() is not None

N = 12
DX = 1.0 / N
ORDER = 4
RADIUS = {"lsq": 4.0 * DX, "mado": 3.0 * DX}
# target points: interior, next to a wall, in a corner (one-sided neighbourhoods)
TARGETS = (N * N // 2 + N // 2, 3 * N + 1, 0, N * N - 2)


def points():
    return jitter(lattice(N, 2), 0.3, DX, np.random.default_rng(7))


def field(p):
    """f = exp(x) sin 2y + cos 3xy and its gradient (not a polynomial)."""
    x, y = p[:, 0], p[:, 1]
    f = np.exp(x) * np.sin(2 * y) + np.cos(3 * x * y)
    fx = np.exp(x) * np.sin(2 * y) - 3 * y * np.sin(3 * x * y)
    fy = 2 * np.exp(x) * np.cos(2 * y) - 3 * x * np.sin(3 * x * y)
    return np.array([f, fx, fy])


def alphas(lo, hi):
    return [(a, d - a) for d in range(lo, hi + 1) for a in range(d, -1, -1)]


def mono(s, al):
    """s^α / α! for rows s (m, 2)."""
    return np.array([s[:, 0] ** a * s[:, 1] ** b / (factorial(a) * factorial(b)) for a, b in al]).T


def dmono(s, al, k):
    """∂/∂s_k (s^α/α!)."""
    out = []
    for a, b in al:
        e = [a, b]
        if e[k] == 0:
            out.append(np.zeros(len(s)))
            continue
        e[k] -= 1
        out.append(s[:, 0] ** e[0] * s[:, 1] ** e[1] / (factorial(e[0]) * factorial(e[1])))
    return np.array(out).T


def dense_solve(pts, mom, i, method, re, weight=lambda q: (1 - q) ** 2, grad_scale=None):
    """f_xx and ∇²f at point i from the weighted least-squares problem written out.

    ``weight`` and ``grad_scale`` (the factor on the gradient residuals; re by default,
    the documented choice) are parameters only so that the test can show that other
    choices give other answers.
    """
    d = pts - pts[i]
    r = np.hypot(d[:, 0], d[:, 1])
    nb = np.flatnonzero((r < re) & (np.arange(len(pts)) != i))
    s = d[nb] / re
    sw = np.sqrt(weight(r[nb] / re))
    f, fx, fy = mom
    if method == "lsq":
        al = alphas(1, ORDER)
        P = mono(s, al)
        rhs = f[nb] - f[i]
        A, b = sw[:, None] * P, sw * rhs
    else:
        g = re if grad_scale is None else grad_scale
        al = alphas(2, ORDER)
        rows = [sw[:, None] * mono(s, al)]
        rhs = [sw * (f[nb] - f[i] - fx[i] * d[nb, 0] - fy[i] * d[nb, 1])]
        for k, fk in enumerate((fx, fy)):
            rows.append(sw[:, None] * g * dmono(s, al, k) / re)
            rhs.append(sw * g * (fk[nb] - fk[i]))
        A, b = np.vstack(rows), np.concatenate(rhs)
    u, *_ = np.linalg.lstsq(A, b, rcond=None)
    fxx = u[al.index((2, 0))] / re**2
    fyy = u[al.index((0, 2))] / re**2
    return fxx, fxx + fyy, len(nb)


PATHS = ["numpy", "numpy-cholesky"]
if HAVE_NUMBA:
    PATHS += ["compiled", "lanes"]


def library(path, pts, method):
    # numpy: MMX_NUMBA=0 path; compiled: numba design + LAPACK QR + compiled post-QR;
    # lanes: the all-in-one numba kernel (forced for every system size)
    options = FitOptions(solver="cholesky" if path == "numpy-cholesky" else "qr",
                         compiled=path in ("compiled", "lanes"), lanes_max_rows=10**6 if path == "lanes" else 0)
    return fit(pts, ["fxx", "lap"], ORDER, method, neighbors=RADIUS[method], weight="quadratic",
               fallback=Fallback("error"), options=options)


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("method", ["lsq", "mado"])
def test_stencils_equal_the_dense_weighted_least_squares_solution(method, path):
    pts = points()
    mom = field(pts)
    op = library(path, pts, method)
    got_fxx = op.apply("fxx", mom[: op.n_moments])
    got_lap = op.apply("lap", mom[: op.n_moments])
    for i in TARGETS:
        fxx, lap, nnb = dense_solve(pts, mom, i, method, RADIUS[method])
        assert op.diagnostics.n_neighbors[i] == nnb
        assert op.diagnostics.radius_factor[i] == 1.0
        assert got_fxx[i] == pytest.approx(fxx, rel=1e-9, abs=1e-9), (i, path)
        assert got_lap[i] == pytest.approx(lap, rel=1e-9, abs=1e-9), (i, path)


@pytest.mark.parametrize("method", ["lsq", "mado"])
def test_the_data_tell_the_weightings_apart(method):
    """The comparison above can fail: at every target point, weight (1 − q) instead of
    (1 − q)², and for mado gradient residuals unscaled (weight w, not w re²), change f_xx
    and ∇²f by far more than its 1e-9. The fit is not exact on this field, so the answer
    depends on the weights."""
    pts = points()
    mom = field(pts)
    re = RADIUS[method]
    for i in TARGETS:
        ref = np.array(dense_solve(pts, mom, i, method, re)[:2])
        others = [dense_solve(pts, mom, i, method, re, weight=lambda q: 1 - q)]
        if method == "mado":
            others.append(dense_solve(pts, mom, i, method, re, grad_scale=1.0))
        for o in others:
            assert np.all(np.abs(np.array(o[:2]) - ref) > 1e-6 * np.maximum(np.abs(ref), 1.0)), (i, o, ref)


def test_dense_solve_is_exact_on_a_quartic():
    """The test's own solver reproduces the derivatives of a degree-4 polynomial."""
    pts = points()
    x, y = pts[:, 0], pts[:, 1]
    f = 1 + x - 2 * y + 3 * x * x * y - x**4 + 0.5 * x * y**3
    fx = 1 + 6 * x * y - 4 * x**3 + 0.5 * y**3
    fy = -2 + 3 * x * x + 1.5 * x * y * y
    fxx = 6 * y - 12 * x * x
    fyy = 3 * x * y
    for method in ("lsq", "mado"):
        for i in TARGETS:
            a, b, _ = dense_solve(pts, np.array([f, fx, fy]), i, method, RADIUS[method])
            assert a == pytest.approx(fxx[i], abs=1e-8) and b == pytest.approx(fxx[i] + fyy[i], abs=1e-8)


def test_qr_is_more_accurate_than_normal_equations_when_ill_conditioned():
    """Order 6 on a tight stencil: κ(B) ~ 1e5..1e7; Cholesky squares it."""
    pts, dx = cloud(20, 2, noise=0.3)
    P = RandomPolynomial(2, 6, np.random.default_rng(4))
    ref = P.target(pts, "fxx")
    e = {}
    for solver in ("qr", "cholesky"):
        op = fit(pts, ["fxx"], 6, neighbors=5.0 * dx, fallback=Fallback(cond_max=1e12),
                 options=FitOptions(solver=solver))
        e[solver] = np.max(np.abs(op.apply("fxx", P(pts)) - ref)) / np.abs(ref).max()
    assert e["qr"] < 1e-9
    assert e["qr"] < e["cholesky"]


def test_in_place_qr_equals_the_public_call():
    rng = np.random.default_rng(0)
    Bt = rng.standard_normal((5, 6, 11))
    h1, t1 = householder(Bt.copy(), inplace=False)
    h2, t2 = householder(Bt.copy(), inplace=True)
    np.testing.assert_array_equal(h1, h2)
    np.testing.assert_array_equal(t1, t2)


@pytest.mark.parametrize("accel", [False, True])
@pytest.mark.parametrize("support", [2.6, 3.0, 3.6, 5.0])
def test_condition_estimate_is_a_faithful_two_norm(accel, support):
    """The reported κ₂ is a lower bound within a factor 1.4 (asked: 2) of the singular-value ratio."""
    if accel and not HAVE_NUMBA:
        pytest.skip("numba is not installed")
    n = 24
    pts = jittered_cloud(n)
    op = fit(pts, ["fxx"], 5, "value", neighbors=support / n, fallback=Fallback("enlarge"),
             options=FitOptions(compiled=accel))
    nb = find_neighbors(pts, radius=op.diagnostics.radius)
    alphas = multi_indices(2, 5, 1)
    problem = Problem(alphas, (-1,), weight("quadratic"), np.eye(len(alphas))[:, :1])
    Bt, sw, npos, kmax = design(nb.offsets, nb.radius, nb.counts(), problem, False)
    sv = np.linalg.svd(np.swapaxes(np.asarray(Bt), 1, 2), compute_uv=False)
    exact = sv[:, 0] / sv[:, len(alphas) - 1]
    ratio = op.diagnostics.cond / exact
    assert np.all((ratio > 0.7) & (ratio < 1 + 1e-6)), (ratio.min(), ratio.max())
    assert np.median(ratio) > 0.99
