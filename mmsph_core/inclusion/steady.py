"""The steady solve and what is reported about it: the result of every steady solver, the
sparse direct solve with its checks and conditioning, and the error measures.

Every solver assembles ``A U = b`` (its unknowns ``U``: point moments and, for some
treatments, interface unknowns), solves it by a sparse LU (SuperLU, COLAMD ordering) and
returns a :class:`SteadyResult`. Numerical trouble is an error, never a NaN: a singular
or non-finite system, a non-finite solution, raise :class:`SteadyError` with what was found.

The conditioning reported is Hager–Higham's 1-norm estimate
``κ₁(A) ≈ ‖A‖₁ ‖A⁻¹‖₁`` (``scipy.sparse.linalg.onenormest`` on ``A`` and on the LU solves),
of the matrix with every row scaled to unit max-norm (the rows of a stencil carry ``1/dx²``,
``1/dx³``, ...: without the scaling the estimate measures the units).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .exact import Inclusion

__all__ = ["SteadyError", "SteadyResult", "solve_system", "condest", "inclusion_errors"]


class SteadyError(RuntimeError):
    """A steady system that cannot be solved trustworthily."""


@dataclass
class SteadyResult:
    """What a steady solver returns.

    Attributes
    ----------
    method, interface : the solver and its interface treatment
    points : (N, d) where ``T`` is given
    T : (N,) the temperature at the points
    heat_top : the heat through the top wall, ``∫ −κ ∂T/∂z dx`` at ``z = 1``
    matrix, rhs : the assembled system ``A U = b`` (for the spectrum, the conditioning)
    n_dynamic : the first ``n_dynamic`` unknowns are the moments of the points that carry
        an equation of their own (the rest are interface unknowns: algebraic)
    timings : ``{"build": s, "solve": s}``
    diagnostics : counts and condition numbers (see each solver)
    """

    method: str
    interface: str
    points: np.ndarray
    T: np.ndarray
    heat_top: float
    matrix: sp.csr_matrix
    rhs: np.ndarray
    n_dynamic: int
    timings: dict = field(default_factory=dict)
    diagnostics: dict = field(default_factory=dict)


def _row_scaled(A: sp.csr_matrix) -> sp.csr_matrix:
    A = sp.csr_matrix(A)
    big = np.asarray(abs(A).max(axis=1).todense()).ravel()
    big[big == 0] = 1.0
    return sp.diags(1.0 / big) @ A


def condest(A: sp.spmatrix, lu=None) -> float:
    """``κ₁`` estimate of ``A`` with its rows scaled to unit max-norm (module docstring)."""
    As = _row_scaled(A).tocsc()
    lu = spla.splu(As) if lu is None else lu
    n = As.shape[0]
    inv = spla.LinearOperator((n, n), matvec=lu.solve, rmatvec=lambda x: lu.solve(x, trans="T"), dtype=float)
    return float(spla.onenormest(As) * spla.onenormest(inv))


def solve_system(A: sp.spmatrix, b: np.ndarray, *, conditioning: bool = True) -> tuple[np.ndarray, dict]:
    """Solve ``A U = b`` by a sparse LU; returns ``U`` and ``{"solve": s, "cond1": κ₁}``.

    Raises
    ------
    SteadyError
        a non-square, non-finite or singular system, or a non-finite solution.
    """
    A = sp.csc_matrix(A)
    b = np.asarray(b, dtype=float)
    if A.shape[0] != A.shape[1] or b.shape != (A.shape[0],):
        raise SteadyError(f"the steady system is {A.shape[0]} × {A.shape[1]} with {b.shape} right-hand side: "
                          "it must be square")
    if not (np.all(np.isfinite(A.data)) and np.all(np.isfinite(b))):
        raise SteadyError("the steady system has non-finite entries")
    t0 = time.perf_counter()
    try:
        lu = spla.splu(A)
    except RuntimeError as exc:
        raise SteadyError(f"the steady system ({A.shape[0]} unknowns) is singular: {exc}") from None
    U = lu.solve(b)
    elapsed = time.perf_counter() - t0
    if not np.all(np.isfinite(U)):
        raise SteadyError("the steady solve gave non-finite values: the system is numerically singular")
    res = np.linalg.norm(A @ U - b) / max(np.linalg.norm(b), 1e-300)
    if res > 1e-6:
        raise SteadyError(f"the steady solve left a relative residual of {res:.2e}: the system is numerically singular")
    info = {"solve": elapsed, "residual": float(res)}
    if conditioning:
        info["cond1"] = condest(A)
    return U, info


def inclusion_errors(result: SteadyResult, inclusion: Inclusion) -> dict:
    """``err_T_max``, ``err_T_rms`` (over the points, absolute) and ``err_flux``
    (``|Q − Q_exact| / |Q_exact|`` of the heat through the top wall)."""
    e = result.T - inclusion.temperature(result.points)
    q = inclusion.top_heat()
    return {"err_T_max": float(np.max(np.abs(e))), "err_T_rms": float(np.sqrt(np.mean(e * e))),
            "err_flux": float(abs(result.heat_top - q) / abs(q))}
