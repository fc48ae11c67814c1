"""The stencil engine's constant-Laplacian fits: the exactness boundary (exact on the
polynomials of degree ≤ p whose Laplacian is constant, not on a cubic whose Laplacian is
not, which the plain fit of the same order reproduces) and the count of constraints."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core import find_neighbors, jitter, lattice
from mmsph_core.basis import multi_indices
from mmsph_core.interface import Functionals, solve_stencils
from mmsph_core.interface.localfit import GAMMAS, laplacian_constraints

N_SIDE, ORDER = 12, 5


def _value_stencils(constant_laplacian: bool):
    """Anchored value stencils (hard: the anchor's value) of every point of a jittered cloud."""
    P = jitter(lattice(N_SIDE, 2), 0.2, 1 / N_SIDE, np.random.default_rng(4))
    re = 3.9 / N_SIDE
    nb = find_neighbors(P, radius=re)
    rows, cols = nb.rows(), nb.indices
    G = len(GAMMAS(2))
    gam = np.zeros((len(rows), G))
    gam[:, 0] = 1.0
    w = (1 - np.linalg.norm(nb.offsets, axis=1) / re) ** 2
    soft = Functionals(rows, nb.offsets, gam, np.zeros(len(rows), int), w, np.zeros(len(rows), bool), cols,
                       np.ones(len(rows)), np.zeros(len(rows)), cols)
    n = len(P)
    g0 = np.zeros((n, G))
    g0[:, 0] = 1.0
    hard = Functionals(np.arange(n), np.zeros((n, 2)), g0, np.zeros(n, int), np.ones(n), np.ones(n, bool), np.arange(n),
                       np.ones(n), np.zeros(n), np.arange(n))
    res = solve_stencils(Functionals.concat([soft, hard]), np.full(n, re), ["lap", "fx", "fxy"], ORDER, n_unknowns=n,
                         constant_laplacian=constant_laplacian)
    ok = ~res.failed                       # the plain order-5 fit is short of samples in the corners
    assert ok.sum() > 0.8 * n
    return P, res, ok


FIELDS = {  # name: (f, f_x, f_xy, ∇²f)
    "harmonic quintic Re z^5": (lambda x, y: x**5 - 10 * x**3 * y**2 + 5 * x * y**4,
                                lambda x, y: 5 * x**4 - 30 * x**2 * y**2 + 5 * y**4,
                                lambda x, y: -60 * x**2 * y + 20 * y**3, lambda x, y: 0 * x),
    "x^2 + 3xy (Laplacian 2)": (lambda x, y: x**2 + 3 * x * y, lambda x, y: 2 * x + 3 * y, lambda x, y: 3 + 0 * x,
                                lambda x, y: 2 + 0 * x),
}


@pytest.mark.parametrize("name", list(FIELDS))
def test_exact_on_polynomials_with_a_constant_laplacian(name):
    f, fx, fxy, lap = FIELDS[name]
    P, res, ok = _value_stencils(True)
    assert ok.all()
    x, y = P[:, 0] - 0.3, P[:, 1] - 0.6
    u = f(x, y)
    for target, exact in (("lap", lap), ("fx", fx), ("fxy", fxy)):
        err = np.max(np.abs(res.rows[target] @ u + res.const[target] - exact(x, y)))
        assert err < 1e-8 * max(1.0, np.max(np.abs(exact(x, y))))


def test_not_exact_on_a_cubic_whose_laplacian_varies_but_the_plain_fit_is():
    P, con, _ = _value_stencils(True)
    _, plain, ok = _value_stencils(False)
    u = P[:, 0] ** 3                                       # ∇² = 6x, not constant
    exact = 6 * P[:, 0]
    assert np.max(np.abs(plain.rows["lap"] @ u - exact)[ok]) < 1e-8
    assert np.max(np.abs(con.rows["lap"] @ u - exact)[ok]) > 1e-3


@pytest.mark.parametrize("order", [2, 3, 4, 5, 6])
def test_constraints_leave_2p_plus_2_coefficients(order):
    C = laplacian_constraints(2, order)
    M = len(multi_indices(2, order, 0))
    assert M - np.linalg.matrix_rank(C) == (2 * order + 2 if order >= 2 else M)
