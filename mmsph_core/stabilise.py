"""Diffusion operators that stay stable on strained clouds: the own-block sector test.

On a cloud strained by a flow, the least-squares diffusion block (``∇²``, and for
value+gradient moments ``∂_x∇², ∂_y∇²``) can have eigenvalues with a positive real part,
and a purely Lagrangian run blows up. Measured (mado, order 5, mirror walls, the lattice
advected by the exact cellular flow at U = 100; n = 32, h = 1.3): the largest real part is
+5.5e3 at the 6× stretch of the steady flow (t = 0.006) and +2.6e5 at a quarter period of
a reversing one (P = 0.02), while the condition numbers (2e3-2e4) do not tell stable from
unstable clouds. The unstable eigenvectors sit on one or two particles (participation
1.0-2.1), mostly near a plate where a particle's own mirror image is close, and the
particle's *own block* predicts the eigenvalue: ``D_i[a, b] = A_a[i, b·N + i]`` (rows: the
diffusion targets; columns: the particle's own moments, the anchored terms and its own
mirror images included) has eigenvalues 5452, 868, 2613 where the operator has 5490, 869,
2635.

The test (:func:`sector_scores`): ``s_i = max_μ (Re μ + |Im μ|)`` over the eigenvalues μ of
``D_i``; a stencil with ``s_i > 0`` (an eigenvalue outside the left sector
``|arg(−μ)| ≤ 45°``) is refitted with its support radius times ``grow``, alone
(:func:`stabilised`), until none is flagged or ``max_grow`` times. Only radii change, so
the fit stays exact on polynomials of its degree. On the lattice every own block has real
eigenvalues ≤ −152 at n = 32 (nothing is flagged). Measured on 20 strained clouds: the
plain operator was unstable on 9 at n = 32, h = 1.3 (5 of 20 at n = 16, h = 1.0); with the
test on none, the largest real part −π², with err of ∇² 0.92-1.27× the plain one. Testing
only the real part left 2 clouds unstable (own blocks of small clusters near the side
walls, μ ≈ −292 ± 372i).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.sparse as sp

from .operator import FitDiagnostics, Operator

__all__ = ["own_blocks", "sector_scores", "replace_rows", "Stabilised", "stabilised"]


def own_blocks(op: Operator, targets) -> np.ndarray:
    """``(N, m, m)``: for every point i the entries ``A_a[i, b·N + i]`` of the targets ``a``
    (e.g. the diffusion targets, one per moment) on the point's own moments ``b``."""
    targets = list(targets)
    N = op.n_sources
    m = op.n_moments
    out = np.empty((N, len(targets), m))
    for a, t in enumerate(targets):
        A = op.matrices[t]
        for b in range(m):
            out[:, a, b] = A[:, b * N:(b + 1) * N].diagonal()
    return out


def sector_scores(blocks: np.ndarray) -> np.ndarray:
    """``max_μ (Re μ + |Im μ|)`` over the eigenvalues of each block (> 0: outside the left
    45° sector)."""
    if blocks.shape[1] == 1:
        return blocks[:, 0, 0].copy()
    mu = np.linalg.eigvals(blocks)
    return np.max(mu.real + np.abs(mu.imag), axis=1)


def replace_rows(op: Operator, sub: Operator, rows: np.ndarray) -> Operator:
    """``op`` with the rows ``rows`` of every operator (and their diagnostics) taken from
    ``sub``, a refit of just those rows (its other rows zero)."""
    keep = np.ones(op.matrices[next(iter(op.matrices))].shape[0])
    keep[rows] = 0.0
    K = sp.diags(keep)
    matrices = {t: (K @ A + sub.matrices[t]).tocsr() for t, A in op.matrices.items()}
    offsets = {t: keep * c + sub.offsets[t] for t, c in op.offsets.items()}
    d, e = op.diagnostics, sub.diagnostics
    diag = None
    if d is not None and e is not None:
        merged = {}
        for name in ("n_neighbors", "cond", "radius", "radius_factor"):
            v = getattr(d, name).copy()
            v[rows] = getattr(e, name)[rows]
            merged[name] = v
        diag = FitDiagnostics(n_unknowns=d.n_unknowns, **merged)
    timings = {k: op.timings.get(k, 0.0) + sub.timings.get(k, 0.0) for k in set(op.timings) | set(sub.timings)}
    return Operator(op.method, op.dim, op.n_moments, matrices, offsets, diagnostics=diag, timings=timings)


@dataclass
class Stabilised:
    """What :func:`stabilised` did: targets flagged in all, rounds, the largest factor on a
    radius, and the stencils still flagged after the last round (0 when stable)."""

    n_flagged: int = 0
    rounds: int = 0
    max_factor: float = 1.0
    n_left: int = 0


def stabilised(op: Operator, refit: Callable[[np.ndarray, np.ndarray], Operator], radius: float | np.ndarray,
               targets, grow: float = 1.25, max_grow: int = 8) -> tuple[Operator, Stabilised]:
    """``op`` with every stencil whose own block of ``targets`` fails the sector test refitted
    with a larger radius (see the module docstring).

    ``refit(radii, rows)`` fits the rows ``rows`` with the per-point radii ``radii`` (an
    anchored fit with ``only=rows``); ``radius`` is the radius ``op`` was fitted with.
    """
    N = op.n_sources
    r = np.broadcast_to(np.asarray(radius, dtype=float), (N,)).copy()
    factor = np.ones(N)
    report = Stabilised()
    for _ in range(max_grow + 1):
        rows = np.flatnonzero(sector_scores(own_blocks(op, targets)) > 0)
        report.n_left = len(rows)
        if len(rows) == 0 or report.rounds == max_grow:
            break
        report.rounds += 1
        report.n_flagged += len(rows)
        factor[rows] *= grow
        op = replace_rows(op, refit(r * factor, rows), rows)
    report.max_factor = float(factor.max())
    return op, report
