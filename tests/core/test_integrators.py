"""Time integrators (mmsph_core.integrators): orders, step formulas and the ESDIRK tableaux.

* Orders on constant steps (a scalar ODE), and on variable step sequences whose ratio really
  varies (the linear system of support/linear_system.py, at four refinements): the observed
  order must match the nominal one within 15 %. On constant steps the variable-step BDF2
  coefficients reduce to the constant-step ones (ω = 1): a wrong ω-dependence there goes
  unnoticed, hence the variable steps.
* Single steps against the formulas written out; the BDF2 initial guess.
* The ESDIRK tableaux are checked against the conditions, not against a transcription:
  row sums, the ESDIRK structure (explicit first stage, one γ), stiff accuracy, the
  order conditions up to the claimed order (and at least one of the next order failing,
  for the main and the embedded method), stage order 2, and L-stability of
  ``R(z) = 1 + z bᵀ (I − zA)⁻¹ 1``; halving Δt divides the error by 2^p within 15 % on a
  stiff diffusion matrix (exact solution by expm) and on the variable-step system; one LU
  serves every stage, and a retried step reuses its first stage."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

from mmsph_core.integrators import INTEGRATORS
from mmsph_core.integrators import integrator as _integrator
from mmsph_core.linsolve import JacobiGMRES

from support.fixed_systems import diffusion, fixed_step_errors
from support.linear_system import (A_int, B, LinearSystem, M0, NAMES, PATTERNS, T_END, Y0, _SHIFT, a, exact,
                                   integrator, steps)


class _Scalar:
    """dy/dt = λ y + c(t) with y(0) = 1, c = cos t: exact solution known."""

    lam = -3.0

    def operator(self, t):
        return sp.csr_matrix([[self.lam]]), np.array([np.cos(t)])

    def exact(self, t):
        lam = self.lam
        part = (-lam * np.cos(t) + np.sin(t)) / (lam**2 + 1)
        return (1 - (-lam) / (lam**2 + 1)) * np.exp(lam * t) + part


@pytest.mark.parametrize("name,order", [("bdf2", 2), ("be", 1), ("rk2", 2)])
def test_integrator_orders(name, order):
    sysm = _Scalar()
    errs = []
    for k in (40, 80):
        st = _integrator(name)
        y, t, dt = np.array([1.0]), 0.0, 1.0 / k
        for _ in range(k):
            y = st.step(sysm, t, dt, y)
            t += dt
        errs.append(abs(y[0] - sysm.exact(1.0)))
    assert abs(np.log2(errs[0] / errs[1]) - order) < 0.2, errs


def test_closed_form_solves_the_ode():
    """The closed form against expm and against the ODE itself (central difference)."""
    for t in (0.0, 0.3, 1.0):
        np.testing.assert_allclose(exact(t), sla.expm(A_int(t) * M0) @ (Y0 + _SHIFT) - _SHIFT, rtol=1e-12, atol=1e-13)
        e = 1e-5
        dydt = (exact(t + e) - exact(t - e)) / (2 * e)
        np.testing.assert_allclose(dydt, a(t) * (M0 @ exact(t) + B), rtol=1e-7, atol=1e-7)


def test_patterns_really_vary():
    for name in PATTERNS:
        d = steps(name, 4)
        w = d[1:] / d[:-1]
        assert w.min() < 0.7 and w.max() > 1.4, name
        assert np.all((w > 0.5 - 1e-12) & (w < 2.0 + 1e-12)), name
    assert len(np.unique(np.round(steps("random", 1), 12))) == len(PATTERNS["random"])


def final_error(name, solver, pattern, repeats):
    """Max-norm error at T_END. (The max over all step times converges to order 2 only
    slowly here: early on the stiff mode's transient, |λ| Δt ≈ 0.5 at the coarsest level,
    dominates it.)"""
    # GMRES to 1e-13: its default 1e-9 per solve would pile up to the size of the
    # finest errors here over the ~2000 steps
    st = integrator(name, solver, rtol=1e-13)
    sysm = LinearSystem()
    y, t = Y0.copy(), 0.0
    for dt in steps(pattern, repeats):
        y = st.step(sysm, t, dt, y)
        t += dt
    assert t == pytest.approx(T_END, abs=1e-12)
    return float(np.max(np.abs(y - exact(T_END))))


N_STEPS = (80, 160, 320, 640)  # steps per refinement level (patterns of 2 and 10 steps)


def observed_orders(name, solver, pattern):
    errs = np.array([final_error(name, solver, pattern, n // len(PATTERNS[pattern])) for n in N_STEPS])
    return np.log2(errs[:-1] / errs[1:]), errs


CASES = [("bdf2", "direct", 2), ("bdf2", "iterative", 2), ("be", "direct", 1), ("be", "iterative", 1),
         ("rk2", "direct", 2)]


@pytest.mark.parametrize("pattern", sorted(PATTERNS))
@pytest.mark.parametrize("name,solver,order", CASES)
def test_order_on_variable_steps(name, solver, order, pattern):
    """Observed order within 15 % of the nominal order between every pair of refinements.

    Fails for BDF2 if the coefficient ω²/(1+ω) of y_{n−1} becomes ω/(1+ω) (then the
    coefficients no longer sum to zero for ω ≠ 1: inconsistent, no convergence at all),
    or if any ω-dependent coefficient is wrong; for every method if M or c is taken at
    the wrong time level.
    """
    orders, errs = observed_orders(name, solver, pattern)
    assert np.all(np.abs(orders - order) <= 0.15 * order), (orders, errs)
    assert errs[-1] < {1: 1e-2, 2: 1e-3}[order], errs


def test_every_registered_integrator_is_tested():
    # the ESDIRK orders are tested in this file too (ESDIRK_CASES), on the same system
    cases = CASES + ESDIRK_CASES
    assert {c[0] for c in cases} == set(INTEGRATORS)
    assert {c[0]: c[2] for c in cases} == {k: v.order for k, v in INTEGRATORS.items()}


class _ScalarTV:
    """dy/dt = λ(t) y + c(t), scalar, both time dependent."""

    @staticmethod
    def lam(t):
        return -2.0 - t

    @staticmethod
    def c(t):
        return 0.7 + np.sin(t)

    def operator(self, t):
        return sp.csr_matrix([[self.lam(t)]]), np.array([self.c(t)])


@pytest.mark.parametrize("solver", ["direct", "iterative"])
def test_one_step_of_each_method_against_its_formula_written_out(solver):
    """Single steps from the formulas of the integrators.py docstring, solved by hand.

    BE: y1 = (y0 + Δt c(t+Δt)) / (1 − Δt λ(t+Δt)). BDF2 (second step, ω = Δt1/Δt0):
    (1+2ω)/(1+ω) y2 − (1+ω) y1 + ω²/(1+ω) y0 = Δt1 (λ2 y2 + c2), so
    y2 = ((1+ω) y1 − ω²/(1+ω) y0 + Δt1 c2) / ((1+2ω)/(1+ω) − Δt1 λ2).
    Heun: k1 = f(t, y), k2 = f(t+Δt, y + Δt k1), y + Δt (k1 + k2)/2.
    """
    S = _ScalarTV()
    t0, dt0, dt1, y0 = 0.2, 0.1, 0.16, 1.3
    t1, t2 = t0 + dt0, t0 + dt0 + dt1
    be1 = (y0 + dt0 * S.c(t1)) / (1 - dt0 * S.lam(t1))
    st = integrator("be", solver, rtol=1e-14)
    assert st.step(S, t0, dt0, np.array([y0]))[0] == pytest.approx(be1, rel=1e-12)

    st = integrator("bdf2", solver, rtol=1e-14)
    y1 = st.step(S, t0, dt0, np.array([y0]))
    assert y1[0] == pytest.approx(be1, rel=1e-12)  # the first step is backward Euler
    y2 = st.step(S, t1, dt1, y1)
    w = dt1 / dt0
    want = ((1 + w) * be1 - w * w / (1 + w) * y0 + dt1 * S.c(t2)) / ((1 + 2 * w) / (1 + w) - dt1 * S.lam(t2))
    assert y2[0] == pytest.approx(want, rel=1e-12)

    st = integrator("rk2", solver)
    k1 = S.lam(t0) * y0 + S.c(t0)
    k2 = S.lam(t1) * (y0 + dt0 * k1) + S.c(t1)
    assert st.step(S, t0, dt0, np.array([y0]))[0] == pytest.approx(y0 + dt0 * (k1 + k2) / 2, rel=1e-13)


ESDIRK_CASES = [("esdirk3", "direct", 3), ("esdirk3", "iterative", 3), ("esdirk4", "direct", 4),
                ("esdirk4", "iterative", 4)]


# ------------------------------------------------------------------ tableaux
def conditions(A, b, c):
    """Order conditions (residuals) by order, for the trees up to order 4."""
    return {
        1: [b.sum() - 1],
        2: [b @ c - 1 / 2],
        3: [b @ c**2 - 1 / 3, b @ A @ c - 1 / 6],
        4: [b @ c**3 - 1 / 4, b @ (c * (A @ c)) - 1 / 8, b @ A @ c**2 - 1 / 12, b @ A @ A @ c - 1 / 24],
    }


def R(cls, z, b=None):
    b = cls.b if b is None else b
    s = len(cls.c)
    return 1 + z * b @ np.linalg.solve(np.eye(s) - z * cls.A, np.ones(s))


def stages(cls, z):
    """Stage values of y' = λy, y0 = 1, z = λΔt: Y_i = (1 + z Σ_{j<i} a_ij Y_j) / (1 − γz)."""
    A = cls.A
    Y = [1.0]
    for i in range(1, len(cls.c)):
        Y.append((1 + z * sum(A[i, j] * Y[j] for j in range(i))) / (1 - A[i, i] * z))
    return Y


@pytest.mark.parametrize("name", NAMES)
def test_tableau_structure(name):
    cls = INTEGRATORS[name]
    A, b, c, g = cls.A, cls.b, cls.c, cls.gamma
    np.testing.assert_allclose(A.sum(axis=1), c, atol=1e-15)  # row sums = c
    assert np.all(np.triu(A, 1) == 0) and np.all(A[0] == 0)  # explicit first stage
    np.testing.assert_array_equal(np.diag(A)[1:], g)  # one γ for every implicit stage
    np.testing.assert_array_equal(A[-1], b)  # stiffly accurate
    assert c[-1] == 1.0
    np.testing.assert_allclose(A @ c, c**2 / 2, atol=1e-15)  # stage order 2 (the [2])
    assert cls.b_hat.sum() == pytest.approx(1, abs=1e-15)


@pytest.mark.parametrize("name", NAMES)
def test_order_conditions(name):
    cls = INTEGRATORS[name]
    p, q = cls.order, cls.embedded_order
    main = conditions(cls.A, cls.b, cls.c)
    emb = conditions(cls.A, cls.b_hat, cls.c)
    for k in range(1, p + 1):
        np.testing.assert_allclose(main[k], 0, atol=1e-15, err_msg=f"order {k}")
    for k in range(1, q + 1):
        np.testing.assert_allclose(emb[k], 0, atol=1e-15, err_msg=f"embedded order {k}")
    assert np.max(np.abs(emb[q + 1])) > 1e-4  # the embedded method is of order q exactly
    if p + 1 in main:
        assert np.max(np.abs(main[p + 1])) > 1e-4


def test_esdirk3_coefficients_follow_from_gamma_and_c3():
    """Derived independently: γ is the root in (1/3, 1/2) of 6γ³ − 18γ² + 9γ − 1 (R(∞) = 0),
    c3 = 3/5, stage order 2 fixes a32, the three quadrature conditions fix b1..b3 (b4 = γ)."""
    cls = INTEGRATORS["esdirk3"]
    roots = np.roots([6, -18, 9, -1]).real
    g = roots[(roots > 1 / 3) & (roots < 1 / 2)][0]
    assert cls.gamma == pytest.approx(g, rel=1e-12)
    c = np.array([0, 2 * g, 0.6, 1.0])
    a32 = (c[2] ** 2 / 2 - g * c[2]) / c[1]
    assert cls.A[2, 1] == pytest.approx(a32, rel=1e-11)
    assert cls.A[2, 0] == pytest.approx(c[2] - a32 - g, rel=1e-11)
    V = np.vstack([c[:3] ** k for k in range(3)])
    rhs = np.array([1, 1 / 2, 1 / 3]) - g * c[3] ** np.arange(3)
    np.testing.assert_allclose(cls.b[:3], np.linalg.solve(V, rhs), rtol=1e-11)


@pytest.mark.parametrize("name", NAMES)
def test_L_stability(name):
    cls = INTEGRATORS[name]
    for z in (-1e2, -1e3, -1e4):
        assert abs(R(cls, z)) < 100 / abs(z)  # R(z) ~ 1/z
        # stiffly accurate: R(z) is the last stage value, Y = (I − zA)⁻¹ 1
        assert R(cls, z) == pytest.approx(stages(cls, z)[-1], rel=1e-6, abs=1e-12)
    # R(∞) = 0: the stage recursion (free of the cancellation in 1 + z bᵀ(...)) at huge z
    assert abs(stages(cls, -1e14)[-1]) < 1e-12
    ys = np.r_[0.0, np.logspace(-3, 5, 800)]
    amp = np.array([abs(R(cls, 1j * y)) for y in ys])
    assert amp.max() <= 1 + 1e-12
    # the poles 1/γ lie in the right half-plane, so |R| ≤ 1 on the imaginary axis gives
    # A-stability; sample the left half-plane too
    rng = np.random.default_rng(3)
    z = -np.abs(rng.lognormal(0, 3, 500)) + 1j * rng.normal(0, 1, 500) * rng.lognormal(0, 3, 500)
    assert max(abs(R(cls, zz)) for zz in z) <= 1 + 1e-12
    # the embedded method is A-stable on the sample too (the estimator stays bounded)
    assert max(abs(R(cls, 1j * y, cls.b_hat)) for y in ys) <= 1 + 1e-12


@pytest.mark.parametrize("name", NAMES)
def test_order_on_stiff_diffusion(name):
    p = INTEGRATORS[name].order
    orders, errs = fixed_step_errors(name, diffusion(), 0.1, (5, 10, 20, 40, 80))
    assert np.all(np.abs(orders - p) <= 0.15 * p), (orders, errs)


@pytest.mark.parametrize("pattern", sorted(PATTERNS))
@pytest.mark.parametrize("name,solver,order", ESDIRK_CASES)
def test_order_on_variable_steps_time_dependent(name, solver, order, pattern):
    """The system of support/linear_system.py: M(t), c(t) both time dependent, steps varying."""
    errs = []
    for n in (20, 40, 80, 160):
        st = integrator(name, solver, rtol=1e-14)
        y, t = Y0.copy(), 0.0
        for dt in steps(pattern, n // len(PATTERNS[pattern])):
            y = st.step(LinearSystem(), t, dt, y)
            t += dt
        errs.append(np.max(np.abs(y - exact(T_END))))
    errs = np.array(errs)
    orders = np.log2(errs[:-1] / errs[1:])
    assert np.all(np.abs(orders - order) <= 0.15 * order), (orders, errs)


def test_one_lu_serves_every_stage_of_a_constant_operator():
    sys_ = diffusion()
    st = integrator("esdirk4")
    y = sys_.y0
    for i in range(5):
        y = st.step(sys_, 0.01 * i, 0.01, y)
    assert st.solver.stats.n_solves == 5 * 5  # five implicit stages per step
    assert st.solver.stats.n_factorisations == 1  # one γΔt, one constant operator: one LU
    # FSAL: the explicit first stage reuses k_s of the previous step, so the operator is
    # asked for once more per step than there are implicit stages only on the first step
    assert st.n_stage_evals == 1 + 5 * 5


def test_a_retried_step_reuses_its_first_stage():
    """After a rejection the step restarts from the same (t, y): k_1 is not recomputed
    (on moving particles that would be a refit at a time the model has left)."""
    sys_ = diffusion()
    st = integrator("esdirk3")
    y0 = sys_.y0
    st.step(sys_, 0.0, 0.01, y0)
    n = st.n_stage_evals
    y_short = st.step(sys_, 0.0, 0.005, y0)  # the retry, shorter
    assert st.n_stage_evals == n + 3  # three implicit stages, no explicit one
    fresh = integrator("esdirk3").step(sys_, 0.0, 0.005, y0)
    np.testing.assert_allclose(y_short, fresh, rtol=1e-14, atol=1e-14)


def test_bdf2_initial_guess_is_the_quadratic_through_the_last_three_states():
    st = _integrator("bdf2", JacobiGMRES())
    f = lambda t: np.array([1 + 2 * t - 3 * t * t, -t * t])  # noqa: E731
    t2, t1, t0, dt = 0.0, 0.3, 0.45, 0.2  # variable steps
    st._prev2, st._prev = (f(t2), t1 - t2), (f(t1), t0 - t1)
    np.testing.assert_allclose(st._guess(f(t0), dt), f(t0 + dt), rtol=1e-13)
    st._prev2 = None  # after a remeshing: linear through two states
    lin = f(t0) + dt / (t0 - t1) * (f(t0) - f(t1))
    np.testing.assert_allclose(st._guess(f(t0), dt), lin, rtol=1e-13)
