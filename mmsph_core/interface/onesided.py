"""The one-sided treatment of the least-squares methods: each stencil fitted with the
nodes of its own material only, the materials coupled through interface nodes.

Equations (``A U + c = 0``):

* at a free point of material ``s``, for each moment ``D^β T`` it carries, the diffusion
  target of that moment from its own-material stencil, times the conductivity:
  ``κ_s D^β ∇²T = 0`` (``β = 0``: ``∇²T``; mado also ``∂_k ∇²T``; IDO also ``∂_x∂_y ∇²T``) —
  the rows of ``∂/∂t`` of each moment under ``∂T/∂t = ∇·(κ∇T)``
  (:func:`point_equations`);
* at an interface node, which carries ``T``, ``q`` (and ``τ``), the two one-sided
  stencils anchored there (hard data ``T``, ``∂T/∂n = q/κ_s`` and ``τ``), one per material:
  ``κ_0 ∇²T|_0 = 0``, ``κ_1 ∇²T|_1 = 0`` (:func:`interface_equations`); the ``τ`` of a node
  is the slope of ``T`` along the interface (:mod:`.tangential`);
* at a wall node whose normal derivative is an unknown (gradient-carrying methods), its
  one-sided stencil (hard data: the wall value, its tangential derivatives, the unknown
  normal derivative): ``κ_s ∇²T = 0`` (:func:`wall_equations`).

The stencils of the interface and wall nodes may be fitted with a constant Laplacian
(``constant_laplacian``, :mod:`.localfit`): a polynomial whose every derivative of ``∇²``
vanishes at the node, as they do on either side for the steady source-free equation, so
the equation ``∇²T = 0`` there makes the fit harmonic. Nodes are algebraic: their
equations are the steady ones, whatever the points do.

The jump conditions themselves are in the data (:mod:`.nodes`): both sides see the same
``T`` and ``q``, each its own normal derivative ``q/κ_s``. On a straight interface and a
piecewise-linear ``T`` that satisfies them every stencil is exact, so the treatment is exact
there to rounding. The points within a thin band of the interface are slaved to these
interface stencils (:mod:`.slaving`): they take no equation and are no one's datum.

Stencils of points far from the interface whose diffusion block leaves the left 45°
sector (:func:`mmsph_core.stabilise.sector_scores` of the point's own block: a point
pressed against a wall node, typically) are refitted with a larger radius
(:func:`sector_refit`), as the moving clouds of mmx do.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..basis import multi_indices
from ..methods import diffusion_target
from ..stabilise import sector_scores
from .fits import AnchorFits, FitSpec, fit_anchors
from .nodes import NodeSet

__all__ = ["Equations", "point_equations", "interface_equations", "wall_equations", "stack_equations",
           "sector_refit", "fits_summary", "derivative_names"]


@dataclass
class Equations:
    """Rows of the steady system, ``A @ U + c = 0``, with the fits that made them.

    Attributes
    ----------
    A : (rows, n_unknowns) CSR
    c : (rows,)
    fits : name → :class:`~.fits.AnchorFits`
    """

    A: sp.csr_matrix
    c: np.ndarray
    fits: dict = field(default_factory=dict)


def derivative_names(dim: int, order: int) -> list[str]:
    """Target names of every derivative ``D^α`` with ``|α| ≤ order`` (``f``, ``fx``, ...)."""
    return ["f" + "".join("xyz"[k] * int(a[k]) for k in range(dim)) for a in multi_indices(dim, order, 0)]


def _empty(nodes: NodeSet) -> Equations:
    return Equations(sp.csr_matrix((0, nodes.layout.size)), np.zeros(0))


def point_equations(nodes: NodeSet, spec: FitSpec, ids, radius, *, see_all: bool = False) -> Equations:
    """``κ_s D^β ∇²T = 0`` for every moment of the points ``ids``, rows moment-major
    (``[f-rows of ids, then f_x-rows, ...]``), with per-point radii ``radius`` (N,)."""
    lay = nodes.layout
    dim = nodes.points.shape[1]
    ids = np.asarray(ids, dtype=np.int64)
    if len(ids) == 0:
        return _empty(nodes)
    targets = [diffusion_target(m, dim) for m in lay.moments]
    r = np.broadcast_to(np.asarray(radius, float), (lay.n_points,))[ids]
    fits = fit_anchors(nodes, ids, nodes.material[ids], r, targets, spec, see_all=see_all)
    kap = np.asarray(nodes.kappa)[nodes.material[ids]]
    scale = sp.diags(kap)
    A = sp.vstack([scale @ fits.rows[t] for t in targets], format="csr")
    c = np.concatenate([kap * fits.const[t] for t in targets])
    return Equations(A, c, {"points": fits})


def _combination(fits: AnchorFits, part: slice, target: str, dim: int, weight):
    """Rows and constant of a diffusion target (``lap``, ``lap_x``, ...) from fitted
    derivatives, each row times ``weight``."""
    from ..basis import parse_target

    A, c = None, 0.0
    for alpha, coef in parse_target(target, dim).items():
        name = "f" + "".join("xyz"[k] * a for k, a in enumerate(alpha))
        term = sp.diags(coef * weight) @ fits.rows[name][part]
        A = term if A is None else A + term
        c = c + coef * weight * fits.const[name][part]
    return A, c


def interface_equations(nodes: NodeSet, spec: FitSpec, *, constant_laplacian: bool = False) -> Equations:
    """``κ_0 ∇²T|_0 = 0`` and ``κ_1 ∇²T|_1 = 0`` at every interface node (rows: the
    material-0 rows of all nodes, then the material-1 rows), from its one-sided stencils
    of order ``spec.order``.

    The stencils are fitted for every derivative up to the order (their
    :class:`~.fits.AnchorFits` is kept as ``fits["interface"]``, anchors ordered material 0
    then material 1), so that the slaved points can be evaluated from them."""
    lay = nodes.layout
    M = lay.n_iface
    if M == 0:
        return _empty(nodes)
    dim = nodes.points.shape[1]
    anchors = np.concatenate([np.arange(M), np.arange(M)]) + lay.n_points
    sides = np.repeat([0, 1], M)
    fits = fit_anchors(nodes, anchors, sides, spec.radius * spec.one_sided, derivative_names(dim, spec.order), spec,
                       constant_laplacian=constant_laplacian)
    kap = np.asarray(nodes.kappa)
    rows, consts = [], []
    for s in (0, 1):
        A, c = _combination(fits, slice(s * M, (s + 1) * M), "lap", dim, np.full(M, kap[s]))
        rows.append(A)
        consts.append(c)
    return Equations(sp.vstack(rows, format="csr"), np.concatenate(consts), {"interface": fits})


def wall_equations(nodes: NodeSet, spec: FitSpec, *, constant_laplacian: bool = False) -> Equations:
    """``κ_s ∇²T = 0`` at every wall node whose normal derivative is an unknown
    (:meth:`~.nodes.NodeSet.wall_unknowns`, in that order), from its one-sided stencil of
    order ``spec.order`` (its fits kept as ``fits["walls"]``)."""
    ids = np.flatnonzero(nodes.wall_unknowns() >= 0)
    if len(ids) == 0:
        return _empty(nodes)
    sides = np.asarray(nodes.walls.material, np.int64)[ids]
    anchors = len(nodes.points) + len(nodes.iface) + ids
    fits = fit_anchors(nodes, anchors, sides, spec.radius * spec.one_sided, ["lap"], spec,
                       constant_laplacian=constant_laplacian)
    kap = np.asarray(nodes.kappa)[sides]
    return Equations(sp.diags(kap) @ fits.rows["lap"], kap * fits.const["lap"], {"walls": fits})


def stack_equations(parts: list[Equations]) -> Equations:
    """One system from its blocks, in order."""
    fits = {}
    for p in parts:
        fits.update(p.fits)
    return Equations(sp.vstack([p.A for p in parts], format="csr"), np.concatenate([p.c for p in parts]), fits)


def _own_blocks(A: sp.csr_matrix, ids, n_points: int, m: int, rows_of) -> np.ndarray:
    """The own block of each point ``ids``: its rows' entries on its own moments, (K, m, m)."""
    out = np.empty((len(ids), m, m))
    for a in range(m):
        for b in range(m):
            out[:, a, b] = np.asarray(A[rows_of(a, ids), b * n_points + ids]).ravel()
    return out


def sector_refit(nodes: NodeSet, spec: FitSpec, eq: Equations, ids, radius, candidates, *,
                 grow: float = 1.25, max_grow: int = 4) -> tuple[Equations, dict]:
    """Refit the points among ``candidates`` (a subset of ``ids``, the points whose rows
    ``eq`` holds, moment-major in the order of ``ids``) whose own diffusion block has an
    eigenvalue outside the left 45° sector, with their radius times ``grow``, until none is
    left or ``max_grow`` rounds; ``radius`` (N,) is updated in place. Returns the new
    equations and ``{n_refit, rounds, n_left}``."""
    lay = nodes.layout
    m = len(lay.moments)
    ids = np.asarray(ids, dtype=np.int64)
    K = len(ids)
    where = np.full(lay.n_points, -1)
    where[ids] = np.arange(K)

    def rows_of(a, pts):
        """Rows of the moment-``a`` equations of the points ``pts``."""
        return a * K + where[pts]

    A, c = eq.A.tocsr(), eq.c.copy()
    report = {"n_refit": 0, "rounds": 0, "n_left": 0}
    candidates = np.asarray(candidates, dtype=np.int64)
    bad = candidates[sector_scores(_own_blocks(A, candidates, lay.n_points, m, rows_of)) > 0] if len(candidates) \
        else candidates
    while len(bad) and report["rounds"] < max_grow:
        report["rounds"] += 1
        report["n_refit"] += len(bad)
        radius[bad] *= grow
        sub = point_equations(nodes, spec, bad, radius)
        rows = np.concatenate([rows_of(a, bad) for a in range(m)])
        keep = np.ones(A.shape[0])
        keep[rows] = 0.0
        lift = sp.csr_matrix((np.ones(len(rows)), (rows, np.arange(len(rows)))), shape=(A.shape[0], len(rows)))
        A = (sp.diags(keep) @ A + lift @ sub.A).tocsr()
        c = keep * c + lift @ sub.c
        bad = bad[sector_scores(_own_blocks(A, bad, lay.n_points, m, rows_of)) > 0]
    report["n_left"] = len(bad)
    return Equations(A, c, eq.fits), report


def fits_summary(fits: dict) -> dict:
    """The worst condition number, the stencils enlarged and the fewest samples, per block."""
    out = {}
    for name, f in fits.items():
        if not isinstance(f, AnchorFits) or len(f.cond) == 0:
            continue
        out[f"max_cond_{name}"] = float(np.max(f.cond))
        out[f"n_enlarged_{name}"] = int(np.count_nonzero(f.n_grown))
        out[f"min_samples_{name}"] = int(np.min(f.n_soft))
    return out
