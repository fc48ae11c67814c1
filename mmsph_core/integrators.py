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
``esdirk3``, ``esdirk4`` (one-step, implicit, L-stable, stiffly accurate, embedded error estimate)
    ESDIRK3(2)4L[2]SA and ESDIRK4(3)6L[2]SA of Kennedy & Carpenter (the implicit tableaux
    of their ARK3(2)4L[2]SA and ARK4(3)6L[2]SA, Appl. Numer. Math. 44, 2003; reviewed in
    NASA/TM-2016-219173): first stage explicit, every other stage solves
    ``(I − γΔt M(t_n + c_i Δt)) Y_i = y_n + Δt Σ_{j<i} a_ij k_j + γΔt c(t_n + c_i Δt)`` with
    one γ, so one LU of ``I − γΔt M`` serves every stage and step of a constant operator;
    ``y_{n+1} = Y_s`` and ``k_s`` is the next step's ``k_1`` (FSAL). ``error`` (after each
    step) is ``Δt Σ (b_j − b̂_j) k_j``, the local error estimate of the embedded method
    (orders 2 and 3), which :class:`StepController` turns into step sizes. No history:
    remeshing needs no interpolation of past states.
"""
from __future__ import annotations

from collections import OrderedDict
from typing import Protocol

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["SOLVERS", "LinearSolveError", "System", "Integrator", "BDF2", "BackwardEuler", "Heun", "ESDIRK", "ESDIRK3", "ESDIRK4",
           "StepController", "INTEGRATORS", "integrator", "IMPLICIT", "EMBEDDED"]


class System(Protocol):
    def operator(self, t: float) -> tuple[sp.csr_matrix, np.ndarray]:
        """``(M, c)`` of ``dy/dt = M y + c`` at time t."""


class LinearSolveError(RuntimeError):
    """The implicit system could not be solved to the requested tolerance."""


#: the linear solvers of :class:`_Solver`
SOLVERS = ("direct", "iterative", "repeated")


class _Solver:
    """Solves ``(I − γ M) y = b``.

    ``method="direct"``: one sparse LU per distinct matrix, reused while ``M`` is the
    same object (constant operators: fixed clouds and grids), more of them kept with
    ``lu_cache_size``. ``method="iterative"``: GMRES with a Jacobi preconditioner,
    warm-started from ``x0`` (operators that never come back: moving particles that
    are shifted or never regularised); 15-40 iterations at rtol 1e-9 (the diffusion
    number γΔt/dx² is O(1) and the gradient rows of IDO-SPH are not diagonally
    dominant). If GMRES does not converge the step falls back to a direct solve
    (counted in ``n_fallback``). ``method="repeated"``: GMRES for an operator at its
    first use, and a kept LU from its second use on (operators that repeat over a
    remesh cycle: particles reset onto their initial cloud; the one-off operators of
    a cycle cut short by an output time are never factorised).

    ``rtol`` is GMRES's relative residual ``‖b − A x‖ / ‖b‖``. The default 1e-9 was
    measured against 1e-11 on IDO-SPH (n = 32, U = 100, 200 steps): the state moved by
    at most 3e-8 while its error against the reference is 2.5e-3, and it saves 2
    iterations of 9 per solve.
    """

    def __init__(self, method: str = "direct", rtol: float = 1e-9):
        if not (0 < rtol < 1):
            raise ValueError(f"rtol must be in (0, 1), got {rtol}")
        if method not in SOLVERS:
            raise ValueError(f"unknown linear solver {method!r}; allowed: {', '.join(SOLVERS)}")
        self.method = method
        self.rtol = rtol
        self._key = None
        self._lu = None
        self.iterations = 0
        self.n_solves = 0
        self._systems = {}  # (id(M), γ) -> (M, I − γM, its diagonal), for repeated operators
        #: how many of those to keep (FIFO); a caller whose operators repeat in a longer
        #: cycle (ESDIRK stages over a remesh cycle) may raise it
        self.cache_size = 16
        self.n_fallback = 0
        #: LU factors kept by the direct solver (least recently used evicted first): 0 keeps
        #: only the last one (constant operators need no more); a caller whose operators
        #: repeat over a cycle (moving particles reset onto their initial cloud) raises it
        #: to the number of distinct ``I − γΔt M`` of a cycle, so that each is factorised once
        self.lu_cache_size = 0
        self._lus = OrderedDict()  # id(M) -> [M, (γ, LU), ...], least recently used first
        if method == "repeated":
            self.lu_cache_size = 64
        self._seen_ops = OrderedDict()  # id(M) -> [M, γ, ...]: operators solved once ("repeated")
        #: solves done by GMRES (all of them for "iterative"; first uses for "repeated")
        self.n_iterative = 0
        self.n_factorisations = 0
        #: factorisations that needed partial pivoting (the diagonal-pivot LU failed its check)
        self.n_pivoted = 0

    def _find_lu(self, M, gamma):
        """The kept factors of ``I − γM`` for this ``M`` and a γ equal to 1e-11 relative, or None.

        The steps of a remesh cycle (span / k) differ in their last bits from cycle to
        cycle, and the LU of I − γM for a γ 1e-16 apart is the same to rounding; rounding γ
        to 12 digits instead split some operators in two at a rounding boundary (measured,
        n = 16, to t = 0.3: 44 keys for 22 operators, and with FIFO eviction 759
        factorisations in 754 steps).
        """
        entry = self._lus.get(id(M))
        if entry is None or entry[0] is not M:
            return None
        for g, lu in entry[1:]:
            if abs(g - gamma) <= 1e-11 * abs(gamma):
                self._lus.move_to_end(id(M))
                return lu
        return None

    def _factorise(self, A):
        """Sparse LU of ``A`` (CSC): a fill-reducing ordering of A + Aᵀ with diagonal pivots,
        checked by the residual of a test solve, and COLAMD with partial pivoting if that
        fails.

        Measured (I − γΔt M, γΔt = 1.7e-4, 12,288 unknowns, IDO-SPH n = 64, h = 0.7):
        3.5e6 nonzeros in L + U and 0.2-0.4 s to factorise, against 6.9e6 and 0.9-1.0 s
        with COLAMD and partial pivoting, and 6-9 ms against 12-20 ms a solve; smaller or
        equal fill for every operator of the convection scene at n = 32 and 64 (grid
        IDO, fd, lsq, sph, mado on fixed and moving clouds). Threshold pivoting
        (``diag_pivot_thresh = 1e-3``) instead wrecked the ordering of grid IDO at n = 64
        (1.2e8 nonzeros, 126 s); pure diagonal pivots gave 4.3e6 and a residual of 1e-11.
        """
        self.n_factorisations += 1
        try:
            lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                           options=dict(SymmetricMode=True))
            b = np.random.default_rng(0).standard_normal(A.shape[0])  # a generic vector (fixed: reproducible)
            x = lu.solve(b)
            res = np.linalg.norm(A @ x - b) / np.linalg.norm(b)
            if np.isfinite(res) and res <= 1e-9:
                return lu
        except RuntimeError:  # a zero pivot on the diagonal
            pass
        self.n_pivoted += 1
        return spla.splu(A, permc_spec="COLAMD")

    def _direct(self, M, gamma, b):
        key = (id(M), gamma)
        if key != self._key:
            lu = self._find_lu(M, gamma) if self.lu_cache_size > 0 else None
            if lu is None:
                A = (sp.identity(M.shape[0], format="csc") - gamma * M.tocsc()).tocsc()
                lu = self._factorise(A)
                if self.lu_cache_size > 0:
                    entry = self._lus.setdefault(id(M), [M])  # M kept alive so id() stays unique
                    entry.append((gamma, lu))
                    self._lus.move_to_end(id(M))
                    while sum(len(e) - 1 for e in self._lus.values()) > self.lu_cache_size:
                        oldest = next(iter(self._lus.values()))  # least recently used operator
                        oldest.pop(1)
                        if len(oldest) == 1:
                            self._lus.pop(next(iter(self._lus)))
            self._lu = lu
            self._key = key
            self._M = M  # keep M alive so id() stays unique
        return self._lu.solve(b)

    def _seen(self, M, gamma) -> bool:
        """Has ``I − γM`` been solved before (γ to 1e-11 relative)? Records it if not."""
        entry = self._seen_ops.get(id(M))
        if entry is None or entry[0] is not M:
            entry = self._seen_ops[id(M)] = [M]
            while len(self._seen_ops) > 2 * self.lu_cache_size + 16:
                self._seen_ops.popitem(last=False)
        self._seen_ops.move_to_end(id(M))
        if any(abs(g - gamma) <= 1e-11 * abs(gamma) for g in entry[1:]):
            return True
        entry.append(gamma)
        return False

    def solve(self, M, gamma, b, x0=None):
        self.n_solves += 1
        if self.method == "direct":
            return self._direct(M, gamma, b)
        # every "repeated" solve touches the seen list, which holds more operators than the
        # LU cache holds factors, so an operator with kept factors is always among the seen
        if self.method == "repeated" and self._seen(M, gamma):
            return self._direct(M, gamma, b)
        self.n_iterative += 1
        key = (id(M), gamma)
        cached = self._systems.get(key)
        if cached is not None and cached[0] is M:
            A, d = cached[1], cached[2]
        else:
            A = (sp.identity(M.shape[0], format="csr") - gamma * M).tocsr()
            d = A.diagonal()
            if len(self._systems) >= self.cache_size:  # operators reused by phase come back; keep a few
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
    #: order of the embedded error estimate ``error`` (0: the method has none)
    embedded_order = 0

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

    def set_history(self, history):
        self._fsal = self._start = None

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
            Y = self._solver.solve(Mi, gdt, z + gdt * ci, x0=guess)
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

    name, order, embedded_order = "esdirk3", 3, 2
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

    name, order, embedded_order = "esdirk4", 4, 3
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


class StepController:
    """Step sizes from an embedded error estimate: PI control with a safety factor.

    ``norm(e, y0, y1) = RMS_i(e_i / (atol + rtol max(|y0_i|, |y1_i|)))``; a step is
    accepted when the norm is ≤ 1. After an accepted step the next step is
    ``Δt · clip(safety · ε_n^(−β1/q) · ε_{n−1}^(β2/q), min_factor, max_factor)`` with
    ``q = embedded order + 1`` (Gustafsson's PI controller; ``β2 = 0`` is the I
    controller), never growing right after a rejection; a rejected step is retried from
    the same state with ``Δt · max(min_factor, safety · ε^(−1/q))``. ``dt_min`` guards
    against a step-size collapse.
    """

    def __init__(self, rtol: float, atol: float | None = None, order: int = 2, safety: float = 0.9,
                 min_factor: float = 0.2, max_factor: float = 5.0, beta1: float = 0.7, beta2: float = 0.4,
                 dt_min: float = 1e-12):
        if not (rtol > 0 and np.isfinite(rtol)):
            raise ValueError(f"tol must be finite and > 0, got {rtol}")
        self.rtol = float(rtol)
        self.atol = float(rtol if atol is None else atol)
        self.q = int(order) + 1
        self.safety, self.min_factor, self.max_factor = safety, min_factor, max_factor
        self.beta1, self.beta2 = beta1, beta2
        self.dt_min = dt_min
        self.reset()

    def reset(self):
        self._err_prev = None
        self._rejected = False
        self.n_accepted = 0
        self.n_rejected = 0

    def norm(self, e, y0, y1):
        sc = self.atol + self.rtol * np.maximum(np.abs(y0), np.abs(y1))
        v = float(np.sqrt(np.mean((np.asarray(e) / sc) ** 2)))
        return v if np.isfinite(v) else np.inf

    def judge(self, err: float, dt: float) -> tuple[bool, float]:
        """``(accepted, next Δt)`` after a step of length ``dt`` with error norm ``err``."""
        q = self.q
        if err <= 1.0:
            e = max(err, 1e-10)
            fac = self.safety * e ** (-self.beta1 / q)
            if self._err_prev is not None:
                fac *= self._err_prev ** (self.beta2 / q)
            fac = min(self.max_factor, max(self.min_factor, fac))
            if self._rejected:
                fac = min(fac, 1.0)
            self._err_prev = e
            self._rejected = False
            self.n_accepted += 1
            return True, dt * fac
        fac = self.min_factor if not np.isfinite(err) else max(self.min_factor, self.safety * err ** (-1.0 / q))
        self._rejected = True
        self.n_rejected += 1
        new = dt * min(fac, 0.9)
        if new < self.dt_min:
            raise RuntimeError(f"step size {new:.3g} below dt_min = {self.dt_min:.3g} (error norm {err:.3g})")
        return False, new


INTEGRATORS: dict[str, type[Integrator]] = {c.name: c for c in (BDF2, BackwardEuler, Heun, ESDIRK3, ESDIRK4)}
IMPLICIT = tuple(k for k, c in INTEGRATORS.items() if c.implicit)
#: integrators with an embedded error estimate (adaptive steps)
EMBEDDED = tuple(k for k, c in INTEGRATORS.items() if c.embedded_order > 0)


def integrator(name: str, linear_solver: str = "direct", rtol: float = 1e-9) -> Integrator:
    """A fresh integrator registered as ``name`` (``linear_solver``: one of :data:`SOLVERS`;
    ``rtol``: relative residual of the iterative solves)."""
    try:
        return INTEGRATORS[name](linear_solver, rtol)
    except KeyError:
        raise ValueError(f"unknown time integrator {name!r}; allowed: {sorted(INTEGRATORS)}") from None
