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

__all__ = ["System", "Integrator", "BDF2", "BackwardEuler", "Heun", "INTEGRATORS", "integrator", "IMPLICIT"]


class System(Protocol):
    def operator(self, t: float) -> tuple[sp.csr_matrix, np.ndarray]:
        """``(M, c)`` of ``dy/dt = M y + c`` at time t."""


class _Solver:
    """Solves ``(I − γ M) y = b``: one sparse LU per distinct matrix (reused while M is the same object)."""

    def __init__(self):
        self._key = None
        self._lu = None

    def solve(self, M, gamma, b):
        key = (id(M), gamma)
        if key != self._key:
            A = (sp.identity(M.shape[0], format="csc") - gamma * M.tocsc()).tocsc()
            self._lu = spla.splu(A, permc_spec="COLAMD")
            self._key = key
            self._M = M  # keep M alive so id() stays unique
        return self._lu.solve(b)


class Integrator:
    """Base class: ``step(system, t, dt, y) -> y_new``; keeps its own history."""

    name = ""
    implicit = True
    order = 1

    def __init__(self):
        self.reset()

    def reset(self):
        self._solver = _Solver()
        self._prev = None  # (y_{n-1}, dt_{n-1})

    def step(self, system: System, t: float, dt: float, y: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError


class BackwardEuler(Integrator):
    name, order = "be", 1

    def step(self, system, t, dt, y):
        M, c = system.operator(t + dt)
        return self._solver.solve(M, dt, y + dt * c)


class BDF2(Integrator):
    name, order = "bdf2", 2

    def step(self, system, t, dt, y):
        M, c = system.operator(t + dt)
        if self._prev is None:
            y_new = self._solver.solve(M, dt, y + dt * c)
        else:
            y_old, dt_old = self._prev
            w = dt / dt_old
            a0 = (1 + 2 * w) / (1 + w)
            rhs = ((1 + w) * y - w * w / (1 + w) * y_old + dt * c) / a0
            y_new = self._solver.solve(M, dt / a0, rhs)
        self._prev = (y, dt)
        return y_new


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


def integrator(name: str) -> Integrator:
    """A fresh integrator registered as ``name``."""
    try:
        return INTEGRATORS[name]()
    except KeyError:
        raise ValueError(f"unknown time integrator {name!r}; allowed: {sorted(INTEGRATORS)}") from None
