"""Linear solvers of the implicit stages: ``(I − γΔt M) y = b`` for sparse ``M``.

An implicit integrator hands each stage to a solver object (:class:`LinearSolver`:
``solve(M, gamma_dt, b, x0)``); the solver keeps whatever it reuses and counts its work
in a :class:`SolveStats` record. Registered in :data:`SOLVERS`:

``auto`` (:func:`auto_solver`)
    chosen from what the model declares about its operators (below).
``direct`` (:class:`SparseLU`)
    one sparse LU per distinct ``I − γΔt M``, reused while the same ``M`` (the same
    object) comes back with the same ``γΔt``; ``keep`` more factors kept, least recently
    used evicted first (constant operators: fixed clouds and grids keep two, a step's and a side step's).
``iterative`` (:class:`JacobiGMRES`)
    GMRES with a Jacobi preconditioner, warm-started from ``x0`` (operators that never
    come back: moving particles that are shifted or never regularised); 15-40 iterations
    at ``rtol = 1e-9``. A solve that does not converge falls back to an LU.
``repeated`` (:class:`GMRESThenLU`)
    GMRES at an operator's first use, a kept LU from its second use on (operators that
    repeat over a remesh cycle: particles reset onto their initial cloud; the one-off
    operators of a cycle cut short by an output time, or of a side step to one, are never factorised).

Two ``γΔt`` are the same when :func:`same_gamma` says so (1e-11 relative, the one rule
of every cache here): the steps of a remesh cycle differ in their last bits from cycle
to cycle, and the LU of ``I − γΔt M`` for a ``γΔt`` 1e-16 apart is the same to rounding.

:func:`auto_solver` chooses and sizes a solver from what the model declares about its
operators (:class:`SolverTraits`: constant, or repeating every cycle of so many steps)
and how many implicit solves a step of the integrator makes.
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["GAMMA_RTOL", "same_gamma", "SolveStats", "LinearSolver", "SparseLU", "JacobiGMRES", "GMRESThenLU",
           "SOLVERS", "SolverTraits", "auto_solver", "make_solver", "LinearSolveError"]

#: relative difference below which two values of γΔt are one (see the module docstring)
GAMMA_RTOL = 1e-11


def same_gamma(a: float, b: float) -> bool:
    """Whether ``a`` and ``b`` are the same γΔt: ``|a − b| ≤ GAMMA_RTOL |b|``."""
    return abs(a - b) <= GAMMA_RTOL * abs(b)


class LinearSolveError(RuntimeError):
    """The implicit system could not be solved to the requested tolerance."""


@dataclass
class SolveStats:
    """What a solver did.

    Attributes:
        n_solves: systems solved.
        n_iterative: of those, solved by GMRES.
        iterations: GMRES iterations, summed over the GMRES solves.
        n_factorisations: sparse LU factorisations.
        n_pivoted: factorisations that needed partial pivoting (the diagonal-pivot LU
            failed its residual check).
        n_fallback: GMRES solves that did not converge (or had a zero diagonal) and were
            solved by an LU instead.
    """

    n_solves: int = 0
    n_iterative: int = 0
    iterations: int = 0
    n_factorisations: int = 0
    n_pivoted: int = 0
    n_fallback: int = 0

    @property
    def mean_iterations(self) -> float:
        """GMRES iterations per GMRES solve (0 when none was iterative)."""
        return self.iterations / self.n_iterative if self.n_iterative else 0.0


class LinearSolver(Protocol):
    """Solves ``(I − γΔt M) y = b``; ``x0`` is an initial guess (iterative solvers)."""

    stats: SolveStats

    def solve(self, M: sp.spmatrix, gamma_dt: float, b: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
        ...


def shifted(M: sp.spmatrix, gamma_dt: float, fmt: str) -> sp.spmatrix:
    """``I − γΔt M`` in sparse format ``fmt``."""
    return (sp.identity(M.shape[0], format=fmt) - gamma_dt * (M.tocsc() if fmt == "csc" else M)).asformat(fmt)


class _Kept:
    """Values kept per operator ``M`` (by identity, ``M`` held alive) and γΔt, at most
    ``capacity`` in all: the least recently used γΔt of the least recently used operator
    evicted first."""

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        self._by_op: OrderedDict[int, list] = OrderedDict()  # id(M) -> [M, (γΔt, value), ...]

    def get(self, M, gamma_dt):
        entry = self._by_op.get(id(M))
        if entry is None or entry[0] is not M:
            return None
        for i, (g, value) in enumerate(entry[1:], start=1):
            if same_gamma(gamma_dt, g):
                self._by_op.move_to_end(id(M))
                entry.append(entry.pop(i))  # the most recently used γΔt of M last
                return value
        return None

    def put(self, M, gamma_dt, value) -> None:
        if self.capacity <= 0:
            return
        entry = self._by_op.get(id(M))
        if entry is None or entry[0] is not M:
            entry = self._by_op[id(M)] = [M]
        entry.append((gamma_dt, value))
        self._by_op.move_to_end(id(M))
        while sum(len(e) - 1 for e in self._by_op.values()) > self.capacity:
            oldest = next(iter(self._by_op.values()))
            oldest.pop(1)
            if len(oldest) == 1:
                self._by_op.popitem(last=False)

    def __len__(self) -> int:
        return sum(len(e) - 1 for e in self._by_op.values())


class SparseLU:
    """Sparse LU of ``I − γΔt M``: the last factors always, and ``keep`` more of the most
    recently used ``(M, γΔt)`` (0: constant operators need no more).

    The factorisation orders ``A + Aᵀ`` by minimum degree and pivots on the diagonal,
    checked by the residual of one test solve (≤ 1e-9 relative), with COLAMD and partial
    pivoting as the fallback (``stats.n_pivoted``). Measured (γΔt = 1.7e-4, 12,288
    unknowns, IDO-SPH n = 64, h = 0.7): 3.5e6 nonzeros in L + U and 0.2-0.4 s to
    factorise, against 6.9e6 and 0.9-1.0 s with COLAMD and partial pivoting, 6-9 ms
    against 12-20 ms a solve; smaller or equal fill for every convection operator at n =
    32 and 64. Threshold pivoting (``diag_pivot_thresh = 1e-3``) instead wrecked the
    ordering of grid IDO at n = 64 (1.2e8 nonzeros, 126 s).
    """

    def __init__(self, keep: int = 0, stats: SolveStats | None = None):
        self.stats = stats if stats is not None else SolveStats()
        self._kept = _Kept(keep)
        self._last = None  # (M, γΔt, factors)

    def factors(self, M, gamma_dt):
        """The LU of ``I − γΔt M``: the last one, a kept one, or a new one."""
        last = self._last
        if last is not None and last[0] is M and same_gamma(gamma_dt, last[1]):
            return last[2]
        lu = self._kept.get(M, gamma_dt)
        if lu is None:
            lu = self._factorise(shifted(M, gamma_dt, "csc"))
            self._kept.put(M, gamma_dt, lu)
        self._last = (M, gamma_dt, lu)
        return lu

    def _factorise(self, A):
        self.stats.n_factorisations += 1
        try:
            lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options=dict(SymmetricMode=True))
            b = np.random.default_rng(0).standard_normal(A.shape[0])  # a generic vector (fixed: reproducible)
            res = np.linalg.norm(A @ lu.solve(b) - b) / np.linalg.norm(b)
            if np.isfinite(res) and res <= 1e-9:
                return lu
        except RuntimeError:  # a zero pivot on the diagonal
            pass
        self.stats.n_pivoted += 1
        return spla.splu(A, permc_spec="COLAMD")

    def solve(self, M, gamma_dt, b, x0=None):
        self.stats.n_solves += 1
        return self.factors(M, gamma_dt).solve(b)


class JacobiGMRES:
    """GMRES (restart 60, at most 20 cycles) with a Jacobi preconditioner to relative
    residual ``rtol``, warm-started from ``x0``; a solve that does not converge, or whose
    matrix has a zero or non-finite diagonal, is done by an LU (``stats.n_fallback``).

    ``keep`` matrices ``I − γΔt M`` are kept for operators that come back. ``rtol = 1e-9``
    was measured against 1e-11 on IDO-SPH (n = 32, U = 100, 200 steps): the state moved by
    at most 3e-8 while its error against the reference is 2.5e-3, and it saves 2
    iterations of 9 per solve.
    """

    def __init__(self, rtol: float = 1e-9, keep: int = 16, stats: SolveStats | None = None):
        if not (0 < rtol < 1):
            raise ValueError(f"rtol must be in (0, 1), got {rtol}")
        self.rtol = float(rtol)
        self.stats = stats if stats is not None else SolveStats()
        self._systems = _Kept(keep)
        self._lu = SparseLU(0, self.stats)

    def solve(self, M, gamma_dt, b, x0=None):
        self.stats.n_solves += 1
        return self._gmres(M, gamma_dt, b, x0)

    def _gmres(self, M, gamma_dt, b, x0):
        self.stats.n_iterative += 1
        kept = self._systems.get(M, gamma_dt)
        if kept is None:
            A = shifted(M, gamma_dt, "csr")
            kept = (A, A.diagonal())
            self._systems.put(M, gamma_dt, kept)
        A, d = kept
        if np.any(d == 0) or not np.all(np.isfinite(d)):
            self.stats.n_fallback += 1
            return self._lu.factors(M, gamma_dt).solve(b)
        P = spla.LinearOperator(A.shape, matvec=lambda v: v / d, dtype=float)
        count = [0]

        def cb(_):
            count[0] += 1

        x, info = spla.gmres(A, b, x0=x0, M=P, rtol=self.rtol, atol=0.0, restart=60, maxiter=20,
                             callback=cb, callback_type="pr_norm")
        self.stats.iterations += count[0]
        if info != 0:
            self.stats.n_fallback += 1
            return self._lu.factors(M, gamma_dt).solve(b)
        return x


class GMRESThenLU(JacobiGMRES):
    """GMRES at the first use of an ``(M, γΔt)``, its LU (kept, ``keep`` in all) from the
    second use on. Operators seen once are remembered (twice as many as the kept factors,
    plus 16), so an operator with kept factors is always among the seen."""

    def __init__(self, rtol: float = 1e-9, keep: int = 64, stats: SolveStats | None = None):
        super().__init__(rtol, keep=16, stats=stats)
        self._lu = SparseLU(keep, self.stats)
        self._seen = _Kept(2 * keep + 16)

    def solve(self, M, gamma_dt, b, x0=None):
        self.stats.n_solves += 1
        if self._seen.get(M, gamma_dt) is not None:
            return self._lu.factors(M, gamma_dt).solve(b)
        self._seen.put(M, gamma_dt, True)
        return self._gmres(M, gamma_dt, b, x0)


@dataclass(frozen=True)
class SolverTraits:
    """What a model declares about its operators ``M(t)`` for a given step.

    Attributes:
        constant: ``M`` never changes (fixed clouds and grids).
        steps_per_cycle: the operators come back every cycle of this many steps (moving
            particles reset onto their initial cloud at a fixed interval); 0 when no
            operator ever comes back (shifted or purely Lagrangian clouds).
    """

    constant: bool
    steps_per_cycle: int = 0


def _kept_operators(traits: SolverTraits, solves_per_step: int) -> int:
    """How many ``(M, γΔt)`` a cycle holds: every implicit solve of every step of one cycle
    (one more step for a cycle cut by an output time), and a few spare."""
    return solves_per_step * (traits.steps_per_cycle + 1) + 4


def _direct(traits: SolverTraits, solves_per_step: int, rtol: float) -> LinearSolver:
    # a constant operator: its step's factors and those of a side step to an output time
    return SparseLU(2 if traits.constant else _kept_operators(traits, solves_per_step))


def _iterative(traits: SolverTraits, solves_per_step: int, rtol: float) -> LinearSolver:
    return JacobiGMRES(rtol, keep=max(16, _kept_operators(traits, solves_per_step)))


def _repeated(traits: SolverTraits, solves_per_step: int, rtol: float) -> LinearSolver:
    return GMRESThenLU(rtol, keep=max(64, _kept_operators(traits, solves_per_step)))


def auto_solver(traits: SolverTraits, solves_per_step: int, rtol: float = 1e-9) -> LinearSolver:
    """A sparse LU for constant operators; GMRES-then-LU for operators that repeat every
    cycle; Jacobi-GMRES for operators that never come back.

    Measured (IDO-SPH, n = 64, U = 100, to t = 0.3, esdirk4, one step a remesh cycle):
    GMRES-then-LU 14.5 s (median of 3), GMRES 17.6 s to t = 0.1 alone (32 iterations a
    solve); n = 32 (esdirk3, dt = 2.5e-4): 0.93 of GMRES's wall time.
    """
    if traits.constant:
        return _direct(traits, solves_per_step, rtol)
    if traits.steps_per_cycle > 0:
        return _repeated(traits, solves_per_step, rtol)
    return _iterative(traits, solves_per_step, rtol)


#: the linear solvers by name (the ``linear_solver`` choices of a spec): each makes the solver
#: for a model's :class:`SolverTraits`, an integrator's implicit solves a step and the GMRES
#: tolerance, its caches sized for one cycle
SOLVERS: dict[str, Callable[[SolverTraits, int, float], LinearSolver]] = {
    "auto": auto_solver, "direct": _direct, "iterative": _iterative, "repeated": _repeated}


def make_solver(name: str, traits: SolverTraits, solves_per_step: int, rtol: float = 1e-9) -> LinearSolver:
    """The solver registered as ``name`` in :data:`SOLVERS`, its caches sized for a model
    with ``traits`` and an integrator of ``solves_per_step`` implicit solves a step."""
    try:
        make = SOLVERS[name]
    except KeyError:
        raise ValueError(f"unknown linear solver {name!r}; allowed: {', '.join(SOLVERS)}") from None
    return make(traits, solves_per_step, rtol)
