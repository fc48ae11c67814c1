"""The implicit-stage solvers of :mod:`mmsph_core.integrators`: every policy solves
``(I − γM) y = b`` to rounding, and each factorises exactly when it says it does.

Operators are random sparse matrices with a negative-definite diffusion-like part (the
shape of the convection scene's ``I − γΔt M``), checked against a dense solve.
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from mmsph_core.integrators import SOLVERS, _Solver


def _operator(n=60, seed=0):
    rng = np.random.default_rng(seed)
    lap = sp.diags([1.0, -2.0, 1.0], [-1, 0, 1], shape=(n, n)) * n * n
    noise = sp.random(n, n, density=0.05, random_state=seed) * 5.0
    return (lap + noise + noise.T).tocsr(), rng.standard_normal(n)


def _exact(M, g, b):
    return np.linalg.solve(np.eye(M.shape[0]) - g * M.toarray(), b)


@pytest.mark.parametrize("method", SOLVERS)
def test_every_policy_solves_to_rounding(method):
    M, b = _operator()
    s = _Solver(method)
    for g in (1e-4, 3e-4, 1e-4):
        np.testing.assert_allclose(s.solve(M, g, b), _exact(M, g, b), rtol=0, atol=1e-8 * np.abs(b).max())


def test_repeated_factorises_an_operator_at_its_second_use_and_keeps_it():
    M, b = _operator()
    s = _Solver("repeated")
    s.solve(M, 2e-4, b)
    assert (s.n_iterative, s.n_factorisations) == (1, 0)  # first use: GMRES
    s.solve(M, 2e-4, b)
    assert (s.n_iterative, s.n_factorisations) == (1, 1)  # second: LU, kept
    s.solve(M, 2e-4 * (1 + 1e-15), b)  # the same step to rounding (span / k): the same LU
    s.solve(M, 2e-4, b)
    assert (s.n_iterative, s.n_factorisations) == (1, 1)
    s.solve(M, 4e-4, b)  # another γ is another operator
    assert (s.n_iterative, s.n_factorisations) == (2, 1)


def test_kept_factors_are_evicted_least_recently_used():
    ops = [_operator(seed=k)[0] for k in range(3)]
    b = _operator()[1]
    s = _Solver("direct")
    s.lu_cache_size = 2
    for M in (ops[0], ops[1], ops[0], ops[2]):  # ops[1] is the least recently used at the end
        s.solve(M, 1e-4, b)
    assert s.n_factorisations == 3
    s.solve(ops[0], 1e-4, b)
    assert s.n_factorisations == 3  # kept
    s.solve(ops[1], 1e-4, b)
    assert s.n_factorisations == 4  # evicted, factorised again


def test_a_zero_diagonal_is_solved():
    # I − γM with a 2×2 block [[0, 1], [1, 0]]: every diagonal pivot order meets a zero
    n = 6
    A = sp.lil_matrix(np.eye(n))
    A[0, 0], A[1, 1], A[0, 1], A[1, 0] = 0.0, 0.0, 1.0, 1.0
    M = (sp.identity(n) - A.tocsr()).tocsr()  # γ = 1
    b = np.arange(1.0, n + 1)
    s = _Solver("direct")
    x = s.solve(M, 1.0, b)  # SuperLU takes an off-diagonal pivot where the diagonal one is 0
    np.testing.assert_allclose(A.toarray() @ x, b, rtol=0, atol=1e-12)


def test_unknown_solver_names_the_allowed_ones():
    with pytest.raises(ValueError, match="direct, iterative, repeated"):
        _Solver("cholesky")


def test_a_tiny_diagonal_that_diagonal_pivots_cannot_handle_stably_falls_back():
    # [[ε, 1], [1, ε]] with ε = 1e-14: diagonal pivots grow the factors by 1/ε, and the
    # residual check sends the matrix to partial pivoting
    n = 4
    A = sp.lil_matrix(np.eye(n))
    A[0, 0], A[1, 1], A[0, 1], A[1, 0] = 1e-14, 1e-14, 1.0, 1.0
    M = (sp.identity(n) - A.tocsr()).tocsr()
    b = np.array([1.0, 2.0, 3.0, 4.0])
    s = _Solver("direct")
    x = s.solve(M, 1.0, b)
    assert s.n_pivoted == 1
    np.testing.assert_allclose(A.toarray() @ x, b, rtol=0, atol=1e-10)
