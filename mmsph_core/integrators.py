"""Time steppers for linear semi-discrete systems ``dy/dt = M(t) y + c(t)``.

The steppers know nothing of particles: a *system* supplies ``M(t)`` (sparse) and
``c(t)`` through ``system.operator(t)``; for moving particles the system moves them and
refits its operators when asked for a new time. Registered in :data:`INTEGRATORS`:

``bdf2`` (default, implicit, L-stable; variable step)
    ``(1+2ω)/(1+ω) y_{n+1} − (1+ω) y_n + ω²/(1+ω) y_{n−1} = Δt_n (M_{n+1} y_{n+1} + c_{n+1})``
    with ``ω = Δt_n / Δt_{n−1}``; the first step is backward Euler. Diffusion does not
    restrict the step.
``be`` (implicit Euler)
    ``y_{n+1} − y_n = Δt (M_{n+1} y_{n+1} + c_{n+1})``, first order.
``rk2`` (explicit Heun, for comparison)
    ``k1 = f(t_n, y_n)``, ``k2 = f(t_{n+1}, y_n + Δt k1)``, ``y_{n+1} = y_n + Δt (k1 + k2)/2``;
    stable only for ``Δt`` below about ``2 / |λ_max(M)|`` (∝ dx²).
"""
from __future__ import annotations

from typing import Protocol

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["LinearSolveError", "System", "Integrator", "BDF2", "BackwardEuler", "Heun", "INTEGRATORS", "integrator", "IMPLICIT"]


class System(Protocol):
    def operator(self, t: float) -> tuple[sp.csr_matrix, np.ndarray]:
        """``(M, c)`` of ``dy/dt = M y + c`` at time t."""


class LinearSolveError(RuntimeError):
    """The implicit system could not be solved to the requested tolerance."""


class _Solver:
    """Solves ``(I − γ M) y = b``.

    ``method="direct"``: one sparse LU per distinct matrix, reused while ``M`` is the
    same object (constant operators: fixed clouds and grids). ``method="iterative"``:
    GMRES with a Jacobi preconditioner, warm-started from ``x0`` (operators rebuilt at
    every step: moving particles); the system is ``I`` plus a step-sized operator, so
    it is well conditioned and needs ~5-15 iterations. If GMRES does not converge the
    step falls back to a direct solve (counted in ``n_fallback``).

    ``rtol`` is GMRES's relative residual ``‖b − A x‖ / ‖b‖``. The default 1e-9 was
    measured against 1e-11 on IDO-SPH (n = 32, U = 100, 200 steps): the state moved by
    at most 3e-8 while its error against the reference is 2.5e-3, and it saves 2
    iterations of 9 per solve.
    """

    def __init__(self, method: str = "direct", rtol: float = 1e-9):
        if not (0 < rtol < 1):
            raise ValueError(f"rtol must be in (0, 1), got {rtol}")
        if method not in ("direct", "iterative"):
            raise ValueError(f"unknown linear solver {method!r}; allowed: direct, iterative")
        self.method = method
        self.rtol = rtol
        self._key = None
        self._lu = None
        self.iterations = 0
        self.n_solves = 0
        self._systems = {}  # (id(M), γ) -> (M, I − γM, its diagonal), for repeated operators
        self.n_fallback = 0

    def _direct(self, M, gamma, b):
        key = (id(M), gamma)
        if key != self._key:
            A = (sp.identity(M.shape[0], format="csc") - gamma * M.tocsc()).tocsc()
            self._lu = spla.splu(A, permc_spec="COLAMD")  # measured: 0.03 s vs 5 s (MMD) for 2-D ido, n = 32
            self._key = key
            self._M = M  # keep M alive so id() stays unique
        return self._lu.solve(b)

    def solve(self, M, gamma, b, x0=None):
        self.n_solves += 1
        if self.method == "direct":
            return self._direct(M, gamma, b)
        key = (id(M), gamma)
        cached = self._systems.get(key)
        if cached is not None and cached[0] is M:
            A, d = cached[1], cached[2]
        else:
            A = (sp.identity(M.shape[0], format="csr") - gamma * M).tocsr()
            d = A.diagonal()
            if len(self._systems) >= 16:  # operators reused by phase come back; keep a few
                self._systems.pop(next(iter(self._systems)))
            self._systems[key] = (M, A, d)
        if np.any(d == 0) or not np.all(np.isfinite(d)):
            self.n_fallback += 1
            return self._direct(M, gamma, b)
        P = spla.LinearOperator(A.shape, matvec=lambda v: v / d, dtype=float)
        count = [0]

        def cb(_):
            count[0] += 1

        x, info = spla.gmres(A, b, x0=x0, M=P, rtol=self.rtol, atol=0.0, restart=60, maxiter=20,
                             callback=cb, callback_type="pr_norm")
        self.iterations += count[0]
        if info != 0:
            self.n_fallback += 1
            return self._direct(M, gamma, b)
        return x


class Integrator:
    """Base class: ``step(system, t, dt, y) -> y_new``; keeps its own history."""

    name = ""
    implicit = True
    order = 1

    def __init__(self, linear_solver: str = "direct", rtol: float = 1e-9):
        self.linear_solver = linear_solver
        self._solver = _Solver(linear_solver, rtol)
        self.reset()

    def reset(self):
        """Forget the step history (e.g. after particles were remeshed); keeps solver statistics."""
        self._prev = None  # (y_{n-1}, dt_{n-1})
        self._prev2 = None  # (y_{n-2}, dt_{n-2}): only for the iterative solver's initial guess

    def history(self):
        """``(y_{n−1}, Δt_{n−1})`` of a multistep method, or None."""
        return self._prev

    def set_history(self, history):
        """Replace the history (e.g. with remeshed values); None restarts with a one-step method."""
        self._prev = history
        self._prev2 = None

    def step(self, system: System, t: float, dt: float, y: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError


class BackwardEuler(Integrator):
    name, order = "be", 1

    def step(self, system, t, dt, y):
        M, c = system.operator(t + dt)
        return self._solver.solve(M, dt, y + dt * c, x0=y)


class BDF2(Integrator):
    name, order = "bdf2", 2

    def step(self, system, t, dt, y):
        M, c = system.operator(t + dt)
        if self._prev is None:
            y_new = self._solver.solve(M, dt, y + dt * c, x0=y)
        else:
            y_old, dt_old = self._prev
            w = dt / dt_old
            a0 = (1 + 2 * w) / (1 + w)
            rhs = ((1 + w) * y - w * w / (1 + w) * y_old + dt * c) / a0
            y_new = self._solver.solve(M, dt / a0, rhs, x0=self._guess(y, dt))
        self._prev2 = self._prev
        self._prev = (y, dt)
        return y_new

    def _guess(self, y, dt):
        """Initial guess of y_{n+1} for GMRES: the polynomial through the last two or three states.

        Quadratic when three states on the current cloud are known (Lagrange weights for
        variable steps), linear otherwise; measured: 0.8 fewer GMRES iterations per solve
        than the linear guess (IDO-SPH, n = 32).
        """
        y1, h1 = self._prev  # y_{n-1}, t_n − t_{n−1}
        if self._prev2 is None or self._prev2[0].shape != y.shape:
            return y + dt / h1 * (y - y1)
        y2, h2 = self._prev2
        # nodes relative to t_n: 0, −h1, −h1−h2; evaluate at dt
        a, b = -h1, -h1 - h2
        l0 = (dt - a) * (dt - b) / (a * b)
        l1 = dt * (dt - b) / (a * (a - b))
        l2 = dt * (dt - a) / (b * (b - a))
        return l0 * y + l1 * y1 + l2 * y2


class Heun(Integrator):
    name, order, implicit = "rk2", 2, False

    def step(self, system, t, dt, y):
        M0, c0 = system.operator(t)
        k1 = M0 @ y + c0
        M1, c1 = system.operator(t + dt)
        k2 = M1 @ (y + dt * k1) + c1
        return y + 0.5 * dt * (k1 + k2)


INTEGRATORS: dict[str, type[Integrator]] = {c.name: c for c in (BDF2, BackwardEuler, Heun)}
IMPLICIT = tuple(k for k, c in INTEGRATORS.items() if c.implicit)


def integrator(name: str, linear_solver: str = "direct", rtol: float = 1e-9) -> Integrator:
    """A fresh integrator registered as ``name`` (``linear_solver``: ``direct`` or ``iterative``;
    ``rtol``: relative residual of the iterative solves)."""
    try:
        return INTEGRATORS[name](linear_solver, rtol)
    except KeyError:
        raise ValueError(f"unknown time integrator {name!r}; allowed: {sorted(INTEGRATORS)}") from None
