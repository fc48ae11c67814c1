"""The implicit-stage solvers of :mod:`mmsph_core.linsolve`: every policy solves
``(I − γM) y = b`` to rounding, each factorises exactly when it says it does, kept factors
are reused only for the same γΔt, and an integrator uses the solver it is given.

Operators are random sparse matrices with a negative-definite diffusion-like part (the
shape of the convection scene's ``I − γΔt M``), checked against a dense solve."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from mmsph_core.integrators import INTEGRATORS, integrator
from mmsph_core.linsolve import (GAMMA_RTOL, GMRESThenLU, JacobiGMRES, SOLVERS, SolverTraits, SparseLU, auto_solver,
                                 make_solver, same_gamma)


def _operator(n=60, seed=0):
    rng = np.random.default_rng(seed)
    lap = sp.diags([1.0, -2.0, 1.0], [-1, 0, 1], shape=(n, n)) * n * n
    noise = sp.random(n, n, density=0.05, random_state=seed) * 5.0
    return (lap + noise + noise.T).tocsr(), rng.standard_normal(n)


def _exact(M, g, b):
    return np.linalg.solve(np.eye(M.shape[0]) - g * M.toarray(), b)


@pytest.mark.parametrize("method", SOLVERS)
@pytest.mark.parametrize("constant", [True, False])
def test_every_registered_solver_solves_to_rounding(method, constant):
    M, b = _operator()
    s = SOLVERS[method](SolverTraits(constant=constant, steps_per_cycle=0 if constant else 3), 5, 1e-12)
    for g in (1e-4, 3e-4, 1e-4):
        np.testing.assert_allclose(s.solve(M, g, b), _exact(M, g, b), rtol=0, atol=1e-8 * np.abs(b).max())


def test_repeated_factorises_an_operator_at_its_second_use_and_keeps_it():
    M, b = _operator()
    s = GMRESThenLU()
    st = s.stats
    s.solve(M, 2e-4, b)
    assert (st.n_iterative, st.n_factorisations) == (1, 0)  # first use: GMRES
    s.solve(M, 2e-4, b)
    assert (st.n_iterative, st.n_factorisations) == (1, 1)  # second: LU, kept
    s.solve(M, 2e-4 * (1 + 1e-15), b)  # the same step to rounding (span / k): the same LU
    s.solve(M, 2e-4, b)
    assert (st.n_iterative, st.n_factorisations) == (1, 1)
    s.solve(M, 4e-4, b)  # another γ is another operator
    assert (st.n_iterative, st.n_factorisations) == (2, 1)


def test_kept_factors_are_evicted_least_recently_used():
    ops = [_operator(seed=k)[0] for k in range(3)]
    b = _operator()[1]
    s = SparseLU(keep=2)
    for M in (ops[0], ops[1], ops[0], ops[2]):  # ops[1] is the least recently used at the end
        s.solve(M, 1e-4, b)
    assert s.stats.n_factorisations == 3
    s.solve(ops[0], 1e-4, b)
    assert s.stats.n_factorisations == 3  # kept
    s.solve(ops[1], 1e-4, b)
    assert s.stats.n_factorisations == 4  # evicted, factorised again


def test_a_constant_operator_keeps_its_steps_factors_over_a_side_step():
    """Fixed clouds and grids: a side step to an output time (another γΔt) is factorised
    once, and the main step's factors survive it."""
    M, b = _operator()
    s = auto_solver(SolverTraits(constant=True), 5)
    for g in (2e-4, 2e-4, 0.7e-4, 2e-4, 2e-4, 0.3e-4, 2e-4):
        s.solve(M, g, b)
    assert s.stats.n_factorisations == 3


def test_a_zero_diagonal_is_solved():
    # I − γM with a 2×2 block [[0, 1], [1, 0]]: every diagonal pivot order meets a zero
    n = 6
    A = sp.lil_matrix(np.eye(n))
    A[0, 0], A[1, 1], A[0, 1], A[1, 0] = 0.0, 0.0, 1.0, 1.0
    M = (sp.identity(n) - A.tocsr()).tocsr()  # γ = 1
    b = np.arange(1.0, n + 1)
    s = SparseLU()
    x = s.solve(M, 1.0, b)  # SuperLU takes an off-diagonal pivot where the diagonal one is 0
    np.testing.assert_allclose(A.toarray() @ x, b, rtol=0, atol=1e-12)


def test_unknown_solver_names_the_allowed_ones():
    with pytest.raises(ValueError, match="auto, direct, iterative, repeated"):
        make_solver("cholesky", SolverTraits(constant=True), 1)


def test_a_tiny_diagonal_that_diagonal_pivots_cannot_handle_stably_falls_back():
    # [[ε, 1], [1, ε]] with ε = 1e-14: diagonal pivots grow the factors by 1/ε, and the
    # residual check sends the matrix to partial pivoting
    n = 4
    A = sp.lil_matrix(np.eye(n))
    A[0, 0], A[1, 1], A[0, 1], A[1, 0] = 1e-14, 1e-14, 1.0, 1.0
    M = (sp.identity(n) - A.tocsr()).tocsr()
    b = np.array([1.0, 2.0, 3.0, 4.0])
    s = SparseLU()
    x = s.solve(M, 1.0, b)
    assert s.stats.n_pivoted == 1
    np.testing.assert_allclose(A.toarray() @ x, b, rtol=0, atol=1e-10)


@pytest.mark.parametrize("kind", ["direct", "repeated"])
def test_kept_factors_serve_only_the_same_gamma(kind):
    """A solve at γΔt = 2.01e-4 after one at 2.0e-4 (the same operator) is a new
    factorisation and solves its own system: kept factors matched too loosely (1e-2,
    say) would solve it 8.5e-4 off. Within the rule (1e-11 relative) the factors are
    shared."""
    M, b = _operator()
    s = SparseLU(keep=8) if kind == "direct" else GMRESThenLU(keep=8)
    for g in (2.0e-4, 2.0e-4):  # GMRES-then-LU factorises at the second use
        s.solve(M, g, b)
    before = s.stats.n_factorisations
    assert before == 1
    for g in (2.01e-4, 2.01e-4):
        x = s.solve(M, g, b)
    np.testing.assert_allclose(x, _exact(M, 2.01e-4, b), rtol=0, atol=1e-10 * np.abs(b).max())
    assert s.stats.n_factorisations == 2
    s.solve(M, 2.0e-4 * (1 + 0.5 * GAMMA_RTOL), b)
    assert s.stats.n_factorisations == 2  # the same γΔt to the rule: kept factors
    assert same_gamma(1.0, 1.0 + 0.5 * GAMMA_RTOL) and not same_gamma(1.0, 1.0 + 2 * GAMMA_RTOL)


def test_an_integrator_uses_the_solver_object_it_is_given():
    """An ESDIRK4 integrator built with a solver made outside it: on a constant operator
    one LU serves every stage of every step (γΔt is the same), so ten steps factorise
    once and solve 5 stages each; with a second step size, one more factorisation."""
    M, b = _operator()
    M = (M - 1e4 * sp.identity(M.shape[0])).tocsr()  # stable

    class System:
        def operator(self, t):
            return M, b

    solver = SparseLU()
    st = integrator("esdirk4", solver)
    assert st.solver is solver
    y = np.zeros(M.shape[0])
    for k in range(10):
        y = st.step(System(), k * 1e-3, 1e-3, y)
    assert solver.stats.n_factorisations == 1
    assert solver.stats.n_solves == 10 * INTEGRATORS["esdirk4"].solves_per_step == 50
    st.step(System(), 0.01, 5e-4, y)
    assert solver.stats.n_factorisations == 2


def test_auto_follows_the_operators_traits():
    assert isinstance(auto_solver(SolverTraits(constant=True), 3), SparseLU)
    repeated = auto_solver(SolverTraits(constant=False, steps_per_cycle=4), 3)
    assert isinstance(repeated, GMRESThenLU)
    assert repeated._lu._kept.capacity == max(64, 3 * (4 + 1) + 4)
    assert type(auto_solver(SolverTraits(constant=False), 3)) is JacobiGMRES


def test_iterative_solver_matches_direct():
    rng = np.random.default_rng(0)
    A = sp.random(200, 200, density=0.05, random_state=1) - sp.identity(200) * 20
    b = rng.normal(size=200)
    ys = []
    for solver in (SparseLU(), JacobiGMRES(rtol=1e-12)):
        st = integrator("bdf2", solver)

        class S:
            def operator(self, t):
                return A.tocsr(), b

        y = np.zeros(200)
        for i in range(3):
            y = st.step(S(), 0.01 * i, 0.01, y)
        ys.append(y)
    np.testing.assert_allclose(ys[0], ys[1], rtol=1e-9, atol=1e-12)
