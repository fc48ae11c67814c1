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

The test (:func:`sector_scores`): ``s = max_μ (Re μ + |Im μ|)`` over the eigenvalues μ of a
block; a block with ``s > 0`` (an eigenvalue outside the left sector ``|arg(−μ)| ≤ 45°``)
fails. Two blocks per point: its own ``D_i``, and the block of the pair it forms with its
nearest particle (:func:`cluster_blocks`: rows and columns of both points' moments). The
stencils of a failing point, and of its partner when the pair fails, are refitted with
their support radius times ``grow``, alone (:func:`stabilised`), until nothing fails or
``max_grow`` times. Only radii change, so the fit stays exact on polynomials of its degree.

Measured: on the lattice every own block has real eigenvalues ≤ −152 at n = 32 (nothing
fails). On 20 strained clouds the plain operator was unstable on 9 at n = 32, h = 1.3 (5 of
20 at n = 16, h = 1.0); with the own-block test on none (largest real part −π²), with err
of ∇² 0.92-1.27× the plain one; testing only the real part left 2 clouds unstable (μ ≈
−292 ± 372i). At n = 64, h = 1.0, at P/2 of the reversing flow with P = 0.04, the own
blocks all passed and the operator still had +3.6e3 ± 5.0e3i: a mode on four particles
0.41 dx apart squeezed against a side wall (participation 4.6), whose pair blocks fail
(+2.0e3); with the pair test too, −π².
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from .lsq import Radius
from .operator import FitDiagnostics, Operator

__all__ = ["applies", "own_blocks", "cluster_blocks", "sector_scores", "replace_rows", "Stabilised", "stabilised",
           "stabilised_build"]


def applies(method) -> bool:
    """Whether the sector test applies to ``method``: it refits least-squares stencils, so
    methods that fit on neighbour lists (lsq, mado); classic SPH and the grids have none."""
    return bool(method.uses_neighbors)


def own_blocks(op: Operator, targets, rows: np.ndarray | None = None) -> np.ndarray:
    """``(N, m, m)`` (or ``(len(rows), m, m)``): for every point i the entries
    ``A_a[i, b·N + i]`` of the targets ``a`` (e.g. the diffusion targets, one per moment) on
    the point's own moments ``b`` (the ``b·N``-th diagonal of each matrix)."""
    targets = list(targets)
    N = op.n_sources
    m = op.n_moments
    out = np.empty((N, len(targets), m))
    for a, t in enumerate(targets):
        A = op.matrices[t]
        for b in range(m):
            out[:, a, b] = A.diagonal(k=b * N)
    return out if rows is None else out[rows]


def cluster_blocks(op: Operator, targets, groups: np.ndarray) -> np.ndarray:
    """``(K, m·g, m·g)``: for every group of ``g`` points (rows of ``groups``) the entries of
    the targets at the group's points on the group's own moments, ordered target-major then
    point (rows) and moment-major then point (columns)."""
    targets = list(targets)
    groups = np.asarray(groups)
    K, g = groups.shape
    N, m = op.n_sources, op.n_moments
    out = np.empty((K, len(targets) * g, m * g))
    rows = np.repeat(groups, g, axis=1).ravel()  # (K·g·g,) the row point of each entry
    cols = np.tile(groups, (1, g)).ravel()  # its column point
    for a, t in enumerate(targets):
        A = op.matrices[t]
        for b in range(m):
            vals = np.asarray(A[rows, b * N + cols]).reshape(K, g, g)
            out[:, a * g:(a + 1) * g, b * g:(b + 1) * g] = vals
    return out


def sector_scores(blocks: np.ndarray) -> np.ndarray:
    """``max_μ (Re μ + |Im μ|)`` over the eigenvalues of each block (> 0: outside the left
    45° sector). Blocks whose Gershgorin discs bound it below zero (``D_jj + 2 R_j ≤ 0`` for
    every row j, R_j the row's off-diagonal sum: ``Re μ ≤ D_jj + R_j``, ``|Im μ| ≤ R_j``)
    get that bound instead of an eigendecomposition: it is negative too."""
    if blocks.shape[1] == 1:
        return blocks[:, 0, 0].copy()
    diag = np.diagonal(blocks, axis1=1, axis2=2)
    radius = np.abs(blocks).sum(axis=2) - np.abs(diag)
    out = np.max(diag + 2 * radius, axis=1)
    unsure = out > 0
    if unsure.any():
        mu = np.linalg.eigvals(blocks[unsure])
        out[unsure] = np.max(mu.real + np.abs(mu.imag), axis=1)
    return out


def replace_rows(op: Operator, subs: list[tuple[np.ndarray, Operator]]) -> Operator:
    """``op`` with the rows of every operator (and their diagnostics) taken from refits
    ``(rows, sub)`` of just those rows (a sub's other rows zero), the later refits of a row
    replacing the earlier ones."""
    n_rows = op.matrices[next(iter(op.matrices))].shape[0]
    owner = np.full(n_rows, -1)  # which refit a row is finally taken from
    for r, (rows, _) in enumerate(subs):
        owner[rows] = r
    keep = (owner < 0).astype(float)
    K = sp.diags(keep)
    masks = [sp.diags((owner == r).astype(float)) for r in range(len(subs))]
    matrices, offsets = {}, {}
    for t, A in op.matrices.items():
        out = K @ A
        c = keep * op.offsets[t]
        for D, (_, sub) in zip(masks, subs):
            out = out + D @ sub.matrices[t]
            c = c + D.diagonal() * sub.offsets[t]
        matrices[t], offsets[t] = out.tocsr(), c
    diag = op.diagnostics
    if diag is not None and all(sub.diagnostics is not None for _, sub in subs):
        merged = {}
        for name in ("n_neighbors", "cond", "radius", "radius_factor"):
            v = getattr(diag, name).copy()
            for r, (_, sub) in enumerate(subs):
                mine = owner == r
                v[mine] = getattr(sub.diagnostics, name)[mine]
            merged[name] = v
        diag = FitDiagnostics(n_unknowns=diag.n_unknowns, **merged)
    timings = dict(op.timings)
    for _, sub in subs:
        for k, v in sub.timings.items():
            timings[k] = timings.get(k, 0.0) + v
    return Operator(op.method, op.dim, op.n_moments, matrices, offsets, diagnostics=diag, timings=timings)


@dataclass
class Stabilised:
    """What :func:`stabilised` did: targets flagged in all, rounds, the largest factor on a
    radius, and the stencils still flagged after the last round (0 when stable)."""

    n_flagged: int = 0
    rounds: int = 0
    max_factor: float = 1.0
    n_left: int = 0


def _scores(op, targets, rows, partner):
    """The sector score of each row: the worse of its own block and of the block of the
    pair it forms with its nearest particle."""
    own = sector_scores(own_blocks(op, targets, rows))
    pair = sector_scores(cluster_blocks(op, targets, np.c_[rows, partner[rows]]))
    return np.maximum(own, pair)


def stabilised(op: Operator, refit: Callable[[np.ndarray, np.ndarray], Operator], radius: float | np.ndarray,
               targets, points: np.ndarray, grow: float = 1.25, max_grow: int = 8) -> tuple[Operator, Stabilised]:
    """``op`` with every stencil that fails the sector test refitted with a larger radius
    (see the module docstring): the test of a point's own block and of the block of the pair
    it forms with its nearest particle (``points``: the positions); a failing pair enlarges
    both.

    ``refit(radii, rows)`` fits the rows ``rows`` with the per-point radii ``radii`` (an
    anchored fit with ``only=rows``); ``radius`` is the radius ``op`` was fitted with. After
    the first test only the pairs with a refitted member are tested again, and the rows are
    put into ``op`` once, at the end.
    """
    N = op.n_sources
    r = np.broadcast_to(np.asarray(radius, dtype=float), (N,)).copy()
    partner = cKDTree(points).query(points, k=2)[1][:, 1]
    factor = np.ones(N)
    report = Stabilised()
    everyone = np.arange(N)
    rows = everyone[_scores(op, targets, everyone, partner) > 0]
    subs, current = [], op
    while len(rows) and report.rounds < max_grow:
        report.rounds += 1
        grown = np.union1d(rows, partner[rows])
        report.n_flagged += len(grown)
        factor[grown] *= grow
        subs.append((grown, refit(r * factor, grown)))
        current = replace_rows(op, subs)
        touched = np.flatnonzero(np.isin(everyone, grown) | np.isin(partner, grown))
        rows = touched[_scores(current, targets, touched, partner) > 0]
    report.n_left = len(rows)
    report.max_factor = float(factor.max())
    return current, report


def stabilised_build(method, points: np.ndarray, targets, settings, op: Operator) -> tuple[Operator, Stabilised]:
    """:func:`stabilised` for ``op``, the build of ``targets`` by ``method`` at ``points``:
    the failing stencils are refitted by the same method with ``settings`` at their grown
    per-point radii (``settings.neighbors`` is the ``Radius`` of ``op``), the test on the
    method's diffusion targets."""
    def refit(radii, rows):
        return method.build(points, targets, settings.with_(neighbors=Radius(radii), only=rows))

    return stabilised(op, refit, settings.neighbors.value, method.diffusion_targets(points.shape[1]), points)
