"""The spectrum of a steady operator: no eigenvalue may have a positive real part.

A steady system ``A U = b`` of a diffusion problem is the right-hand side of
``M dU/dt = A U − b`` with ``M = diag(1 for the moments of the points, 0 for algebraic
unknowns)`` (interface nodes). The operator that evolves the points is the Schur complement

    L = A_pp − A_pa A_aa⁻¹ A_ap,

(``p``: the first ``n_dynamic`` unknowns, ``a``: the rest), and a diffusion problem needs
``Re λ ≤ 0`` for every eigenvalue λ of ``L``. Dense: for checks on small problems.
"""
from __future__ import annotations

import numpy as np

from .steady import SteadyResult

__all__ = ["dynamic_operator", "max_real_eigenvalue"]


def dynamic_operator(result: SteadyResult) -> np.ndarray:
    """``L`` (dense) of a steady result (module docstring)."""
    A = result.matrix.toarray()
    p = result.n_dynamic
    if p == A.shape[0]:
        return A
    return A[:p, :p] - A[:p, p:] @ np.linalg.solve(A[p:, p:], A[p:, :p])


def max_real_eigenvalue(result: SteadyResult) -> tuple[float, float]:
    """``(max Re λ, min |λ|)`` over the eigenvalues of :func:`dynamic_operator`."""
    ev = np.linalg.eigvals(dynamic_operator(result))
    return float(ev.real.max()), float(np.abs(ev).min())
