"""Time integrators (mmsph_core.integrators) on variable step sequences.

The existing order test in test_convection.py uses constant steps, where the
variable-step BDF2 coefficients reduce to the constant-step ones (ω = 1): a wrong
ω-dependence there goes unnoticed. Here every integrator runs a linear system with a
closed-form solution on step sequences whose ratio really varies, at four refinements,
and the observed order must match the nominal one within 15 %.

The system (independent of the library):

    dy/dt = a(t) (M0 y + b),   a(t) = 1 + ½ sin 3t,

with a constant, non-normal 3×3 matrix M0 of eigenvalues −1, −6, −25 (stiff-ish: the
explicit Heun step must stay below 2 / (1.5 · 25)). Since z = y + M0⁻¹ b obeys
dz/dt = a(t) M0 z, the exact solution is

    y(t) = expm(A(t) M0) (y0 + M0⁻¹ b) − M0⁻¹ b,   A(t) = ∫₀ᵗ a = t + (1 − cos 3t)/6.

Both the matrix M(t) = a(t) M0 and the forcing c(t) = a(t) b depend on time, so a
stepper that evaluates them at the wrong time level loses its order too.
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

from mmsph_core.integrators import INTEGRATORS
from mmsph_core.integrators import integrator as _integrator
from mmsph_core.linsolve import GMRESThenLU, JacobiGMRES, SparseLU

_KINDS = {"iterative": JacobiGMRES, "repeated": GMRESThenLU}


def integrator(name, solver="direct", rtol=1e-9):
    """The integrator ``name`` with a fresh solver of the kind ``solver`` (GMRES to relative
    residual ``rtol``)."""
    return _integrator(name, SparseLU() if solver == "direct" else _KINDS[solver](rtol=rtol))

T_END = 1.0
# eigenvalues -1, -6, -25 through a non-orthogonal eigenvector basis
_V = np.array([[1.0, 0.4, -0.3], [0.2, 1.0, 0.5], [-0.1, 0.3, 1.0]])
M0 = _V @ np.diag([-1.0, -6.0, -25.0]) @ np.linalg.inv(_V)
B = np.array([1.0, -2.0, 0.5])
Y0 = np.array([1.0, 0.5, -1.0])


def a(t):
    return 1.0 + 0.5 * np.sin(3.0 * t)


def A_int(t):
    return t + (1.0 - np.cos(3.0 * t)) / 6.0


class LinearSystem:
    """The System protocol of integrators.py: operator(t) -> (M(t), c(t))."""

    def operator(self, t):
        return sp.csr_matrix(a(t) * M0), a(t) * B


_VINV = np.linalg.inv(_V)
_LAM = np.array([-1.0, -6.0, -25.0])
_SHIFT = np.linalg.solve(M0, B)


def exact(t):
    # expm(A M0) = V exp(A Λ) V⁻¹
    return _V @ (np.exp(A_int(t) * _LAM) * (_VINV @ (Y0 + _SHIFT))) - _SHIFT


def test_closed_form_solves_the_ode():
    """The closed form against expm and against the ODE itself (central difference)."""
    for t in (0.0, 0.3, 1.0):
        np.testing.assert_allclose(exact(t), sla.expm(A_int(t) * M0) @ (Y0 + _SHIFT) - _SHIFT, rtol=1e-12, atol=1e-13)
        e = 1e-5
        dydt = (exact(t + e) - exact(t - e)) / (2 * e)
        np.testing.assert_allclose(dydt, a(t) * (M0 @ exact(t) + B), rtol=1e-7, atol=1e-7)


# Step patterns: a fixed sequence of relative step lengths, repeated and scaled so that
# the steps add up to T_END; refining repeats the pattern twice as often with steps half
# as long, so the sequence of step ratios is the same at every refinement.
_l = np.random.default_rng(20240611).uniform(np.log(0.55), np.log(1.8), size=10)
_l -= _l.mean()  # the ten log ratios, wrap-around included, add up to zero
_rand = np.exp(np.r_[0.0, np.cumsum(_l[:-1])])
PATTERNS = {
    # alternating ratios 1.6 and 1/1.6
    "alternating": np.array([1.0, 1.6]),
    # a fixed random walk of the step length: every consecutive ratio (also across the
    # repeats of the pattern) in [0.5, 2]
    "random": _rand,
}


def steps(pattern, repeats):
    d = np.tile(PATTERNS[pattern], repeats)
    return d * (T_END / d.sum())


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
    from test_integrators_esdirk import ESDIRK_CASES  # the ESDIRK orders are tested there, on the same system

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
