"""A linear system with a closed-form solution, on variable step sequences, for the time
integrators (mmsph_core.integrators):

    dy/dt = a(t) (M0 y + b),   a(t) = 1 + ½ sin 3t,

with a constant, non-normal 3×3 matrix M0 of eigenvalues −1, −6, −25 (stiff-ish: the
explicit Heun step must stay below 2 / (1.5 · 25)). Since z = y + M0⁻¹ b obeys
dz/dt = a(t) M0 z, the exact solution is

    y(t) = expm(A(t) M0) (y0 + M0⁻¹ b) − M0⁻¹ b,   A(t) = ∫₀ᵗ a = t + (1 − cos 3t)/6.

Both the matrix M(t) = a(t) M0 and the forcing c(t) = a(t) b depend on time, so a
stepper that evaluates them at the wrong time level loses its order too. ``PATTERNS`` are
step sequences whose ratio really varies; ``integrator(name, solver)`` makes an integrator
with a fresh solver of a kind; ``NAMES`` are the integrators with an error estimate."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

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


NAMES = ("esdirk3", "esdirk4")
