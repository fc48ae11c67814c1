"""Time steppers for linear semi-discrete systems ``dy/dt = M(t) y + c(t)``.

The steppers know nothing of particles: a *system* supplies ``M(t)`` (sparse) and
``c(t)`` through ``system.operator(t)`` at the times :meth:`Integrator.stage_times` names
(for moving particles the time loop moves them there before the step). Registered in
:data:`INTEGRATORS`:

``bdf2`` (implicit, L-stable; variable step)
    ``(1+2ω)/(1+ω) y_{n+1} − (1+ω) y_n + ω²/(1+ω) y_{n−1} = Δt_n (M_{n+1} y_{n+1} + c_{n+1})``
    with ``ω = Δt_n / Δt_{n−1}``; the first step is backward Euler. Diffusion does not
    restrict the step.
``be`` (implicit Euler)
    ``y_{n+1} − y_n = Δt (M_{n+1} y_{n+1} + c_{n+1})``, first order.
``rk2`` (explicit Heun, for comparison)
    ``k1 = f(t_n, y_n)``, ``k2 = f(t_{n+1}, y_n + Δt k1)``, ``y_{n+1} = y_n + Δt (k1 + k2)/2``;
    stable only for ``Δt`` below about ``2 / |λ_max(M)|`` (∝ dx²).
``esdirk3``, ``esdirk4`` (one-step, implicit, L-stable, stiffly accurate, embedded error estimate;
the convection scene's default is ``esdirk4`` with the automatic step, ``esdirk3`` with a given one)
    ESDIRK3(2)4L[2]SA and ESDIRK4(3)6L[2]SA of Kennedy & Carpenter (the implicit tableaux
    of their ARK3(2)4L[2]SA and ARK4(3)6L[2]SA, Appl. Numer. Math. 44, 2003; reviewed in
    NASA/TM-2016-219173): first stage explicit, every other stage solves
    ``(I − γΔt M(t_n + c_i Δt)) Y_i = y_n + Δt Σ_{j<i} a_ij k_j + γΔt c(t_n + c_i Δt)`` with
    one γ, so one LU of ``I − γΔt M`` serves every stage and step of a constant operator;
    ``y_{n+1} = Y_s`` and ``k_s`` is the next step's ``k_1`` (FSAL). ``error`` (after each
    step) is ``Δt Σ (b_j − b̂_j) k_j``, the local error estimate of the embedded method
    (orders 2 and 3), which :class:`mmsph_core.march.StepController` turns into step sizes. No history:
    remeshing needs no interpolation of past states.

Every integrator can take a *side step* (:meth:`Integrator.save`, :meth:`Integrator.restore`):
a step from the last step's start to an output time inside it, after which the state of the
integrator is put back, so the main steps are those of a run without that output. (A cubic
Hermite interpolant of the step, from ``y_n, k_1, y_{n+1}, k_s``, was measured instead: on
IDO-SPH, n = 32, U = 10, two ESDIRK4 steps per half strain time, it doubled err_T at
t = 0.6 and made the Nusselt error 7.8e-5 against 1.6e-5 from a step that ends there.)
"""
from __future__ import annotations

from typing import Protocol

import numpy as np
import scipy.sparse as sp

from .linsolve import LinearSolver, SparseLU

__all__ = ["System", "Integrator", "BDF2", "BackwardEuler", "Heun", "ESDIRK", "ESDIRK3", "ESDIRK4",
           "INTEGRATORS", "integrator", "IMPLICIT", "EMBEDDED"]


class System(Protocol):
    def operator(self, t: float) -> tuple[sp.csr_matrix, np.ndarray]:
        """``(M, c)`` of ``dy/dt = M y + c`` at time t."""


class Integrator:
    """Base class: ``step(system, t, dt, y) -> y_new``; keeps its own history.

    ``solver`` (:class:`~mmsph_core.linsolve.LinearSolver`) solves the implicit stages;
    by default a sparse LU that keeps only its last factors. Its counters are
    ``solver.stats``.
    """

    name = ""
    implicit = True
    order = 1
    #: order of the embedded error estimate ``error`` (0: the method has none)
    embedded_order = 0
    #: implicit solves per step (the operators a step asks the solver for)
    solves_per_step = 1

    def __init__(self, solver: LinearSolver | None = None):
        self.solver = solver if solver is not None else SparseLU()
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

    def stage_times(self, t: float, dt: float) -> list[float]:
        """The times a step from t of length dt asks ``system.operator`` for, in the order
        it asks (the time loop moves the points there first)."""
        return [t + dt]

    def step(self, system: System, t: float, dt: float, y: np.ndarray) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def save(self):
        """What a step changes of the integrator (its history), to :meth:`restore` after a side step."""
        return self._prev, self._prev2

    def restore(self, saved) -> None:
        self._prev, self._prev2 = saved


class BackwardEuler(Integrator):
    name, order = "be", 1

    def step(self, system, t, dt, y):
        M, c = system.operator(t + dt)
        return self.solver.solve(M, dt, y + dt * c, x0=y)


class BDF2(Integrator):
    name, order = "bdf2", 2

    def step(self, system, t, dt, y):
        M, c = system.operator(t + dt)
        if self._prev is None:
            y_new = self.solver.solve(M, dt, y + dt * c, x0=y)
        else:
            y_old, dt_old = self._prev
            w = dt / dt_old
            a0 = (1 + 2 * w) / (1 + w)
            rhs = ((1 + w) * y - w * w / (1 + w) * y_old + dt * c) / a0
            y_new = self.solver.solve(M, dt / a0, rhs, x0=self._guess(y, dt))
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
    name, order, implicit, solves_per_step = "rk2", 2, False, 0

    def stage_times(self, t, dt):
        return [t, t + dt]

    def step(self, system, t, dt, y):
        M0, c0 = system.operator(t)
        k1 = M0 @ y + c0
        M1, c1 = system.operator(t + dt)
        k2 = M1 @ (y + dt * k1) + c1
        return y + 0.5 * dt * (k1 + k2)


class ESDIRK(Integrator):
    """Explicit-first-stage, singly diagonally implicit Runge-Kutta method, stiffly accurate.

    Subclasses give the Butcher tableau ``A`` (lower triangular, ``A[0] = 0``, every other
    diagonal entry ``gamma``), ``b`` (= the last row of ``A``), ``b_hat`` (embedded) and
    ``c``. After a step, ``error`` holds ``Δt Σ (b_j − b̂_j) k_j`` and ``n_stage_evals``
    counts operator requests (stage times the system is asked for).
    """

    A: np.ndarray
    b: np.ndarray
    b_hat: np.ndarray
    c: np.ndarray
    gamma: float

    def reset(self):
        super().reset()
        self._fsal = None  # (t_{n+1}, y_{n+1}, k_s): k_1 of the next step if it starts there
        self._start = None  # (t_n, y_n, k_1) of the last step: a retried (rejected) step reuses k_1
        self.error = None
        if not hasattr(self, "n_stage_evals"):
            self.n_stage_evals = 0

    def history(self):
        return None  # one-step: nothing to carry over a remeshing

    def stage_times(self, t, dt):
        s = len(self.c)
        return [t] + [t + self.c[i] * dt for i in range(1, s - 1)] + [t + dt]

    def set_history(self, history):
        self._fsal = self._start = None

    def save(self):
        return self._fsal, self._start, self.error

    def restore(self, saved) -> None:
        self._fsal, self._start, self.error = saved

    def step(self, system, t, dt, y):
        A, c, g = self.A, self.c, self.gamma
        s = len(c)
        k = np.empty((s, len(y)))
        for f in (self._fsal, self._start):  # end of the last step; start of a rejected one
            if f is not None and f[0] == t and f[1] is y:
                k[0] = f[2]
                break
        else:
            M0, c0 = system.operator(t)
            self.n_stage_evals += 1
            k[0] = M0 @ y + c0
        self._start = (t, y, k[0].copy())
        gdt = g * dt
        Y = y
        for i in range(1, s):
            z = y + dt * (A[i, :i] @ k[:i])
            ti = t + c[i] * dt if i < s - 1 else t + dt
            Mi, ci = system.operator(ti)
            self.n_stage_evals += 1
            guess = y + (c[i] * dt) * k[i - 1]
            Y = self.solver.solve(Mi, gdt, z + gdt * ci, x0=guess)
            k[i] = (Y - z) / gdt
        self.error = dt * ((self.b - self.b_hat) @ k)
        self._fsal = (t + dt, Y, k[-1])
        return Y


def _frac(p, q):
    return p / q


class ESDIRK3(ESDIRK):
    """ESDIRK3(2)4L[2]SA: 4 stages, order 3, stage order 2, embedded order 2.

    γ ≈ 0.4358665215 (the root of 6γ³ − 18γ² + 9γ − 1 = 0 in (1/3, 1/2) that makes the
    method L-stable), ``c = (0, 2γ, 3/5, 1)``; rational coefficients as published.
    """

    name, order, embedded_order, solves_per_step = "esdirk3", 3, 2, 3
    gamma = _frac(1767732205903, 4055673282236)
    c = np.array([0.0, 2 * gamma, 0.6, 1.0])
    b = np.array([_frac(1471266399579, 7840856788654), _frac(-4482444167858, 7529755066697),
                  _frac(11266239266428, 11593286722821), gamma])
    A = np.array([
        [0.0, 0.0, 0.0, 0.0],
        [gamma, gamma, 0.0, 0.0],
        [_frac(2746238789719, 10658868560708), _frac(-640167445237, 6845629431997), gamma, 0.0],
        b,
    ])
    b_hat = np.array([_frac(2756255671327, 12835298489170), _frac(-10771552573575, 22201958757719),
                      _frac(9247589265047, 10645013368117), _frac(2193209047091, 5459859503100)])


class ESDIRK4(ESDIRK):
    """ESDIRK4(3)6L[2]SA: 6 stages, order 4, stage order 2, embedded order 3; γ = 1/4,
    ``c = (0, 1/2, 83/250, 31/50, 17/20, 1)``; rational coefficients as published."""

    name, order, embedded_order, solves_per_step = "esdirk4", 4, 3, 5
    gamma = 0.25
    b = np.array([_frac(82889, 524892), 0.0, _frac(15625, 83664), _frac(69875, 102672), _frac(-2260, 8211), 0.25])
    A = np.array([
        [0.0] * 6,
        [0.25, 0.25, 0.0, 0.0, 0.0, 0.0],
        [_frac(8611, 62500), _frac(-1743, 31250), 0.25, 0.0, 0.0, 0.0],
        [_frac(5012029, 34652500), _frac(-654441, 2922500), _frac(174375, 388108), 0.25, 0.0, 0.0],
        [_frac(15267082809, 155376265600), _frac(-71443401, 120774400), _frac(730878875, 902184768),
         _frac(2285395, 8070912), 0.25, 0.0],
        b,
    ])
    c = np.array([0.0, 0.5, _frac(83, 250), _frac(31, 50), _frac(17, 20), 1.0])
    b_hat = np.array([_frac(4586570599, 29645900160), 0.0, _frac(178811875, 945068544), _frac(814220225, 1159782912),
                      _frac(-3700637, 11593932), _frac(61727, 225920)])


INTEGRATORS: dict[str, type[Integrator]] = {c.name: c for c in (BDF2, BackwardEuler, Heun, ESDIRK3, ESDIRK4)}
IMPLICIT = tuple(k for k, c in INTEGRATORS.items() if c.implicit)
#: integrators with an embedded error estimate (adaptive steps)
EMBEDDED = tuple(k for k, c in INTEGRATORS.items() if c.embedded_order > 0)


def integrator(name: str, solver: LinearSolver | None = None) -> Integrator:
    """A fresh integrator registered as ``name``, solving its implicit stages with
    ``solver`` (a :class:`~mmsph_core.linsolve.LinearSolver`; default: a sparse LU)."""
    try:
        cls = INTEGRATORS[name]
    except KeyError:
        raise ValueError(f"unknown time integrator {name!r}; allowed: {sorted(INTEGRATORS)}") from None
    return cls(solver)
