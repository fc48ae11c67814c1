"""Fitting the stencils of a node set: neighbour search, which nodes a stencil may see,
the anchor's hard data, the batched solve and the fallback for bad stencils.

A stencil anchored at a node and fitted for material ``s`` sees the nodes within its
support radius that lie in material ``s`` and every interface node, or every node
(``see_all``, for the plain operator); hidden points are seen by no one. Its own functionals are hard, its
neighbours' soft (:mod:`.localfit`). A stencil whose system is rank deficient or has
``κ₂ > cond_max`` gets its radius multiplied by ``grow`` and is fitted again, at most
``max_grow`` times; then :class:`~mmsph_core.operator.FitError` names the node, its kind,
its material and how many nodes it saw. How many stencils were enlarged is counted.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..neighbors import find_neighbors
from ..operator import FitError
from ..weights import weight as get_weight
from .localfit import Functionals, solve_stencils
from .nodes import BOTH, HIDDEN, NodeSet, Pairs

__all__ = ["FitSpec", "AnchorFits", "fit_anchors", "distance_weighted", "DERIVATIVE_WEIGHTS"]

_KIND_NAMES = ("point", "interface node", "wall node")
#: how the derivative samples of a stencil are weighted (see :class:`FitSpec`)
DERIVATIVE_WEIGHTS = ("distance", "radius")


@dataclass(frozen=True)
class FitSpec:
    """How the stencils of a least-squares treatment are fitted.

    Attributes
    ----------
    order : Taylor order p (≥ 2; ≥ 3 where third derivatives are equations)
    radius : support radius ``re`` of the point stencils (absolute)
    one_sided : radius factor of the stencils anchored at interface and wall nodes (they
        see one side only)
    weight : weight function (:data:`mmsph_core.weights.WEIGHTS`)
    cond_max : largest accepted condition number
    grow, max_grow : the fallback: radius factor per retry, number of retries
    derivative_weight : ``"distance"`` (default): a derivative sample of order ``q`` at
        distance ``r`` is weighted by ``(r/re)^{2q}`` on top of ``w(r/re)``, i.e. its residual
        is measured by the value error ``r^q R`` it implies at the sample; ``"radius"``: by
        ``re^q R`` (eq 24 as mmx's ``fit`` uses it)
    """

    order: int
    radius: float
    one_sided: float = 1.5
    weight: str = "quadratic"
    cond_max: float = 1e10
    grow: float = 1.25
    max_grow: int = 6
    derivative_weight: str = "distance"

    def __post_init__(self):
        if not isinstance(self.order, (int, np.integer)) or isinstance(self.order, bool) or self.order < 1:
            raise ValueError(f"order must be a whole number >= 1, got {self.order!r}")
        for name in ("radius", "one_sided", "cond_max", "grow"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if self.grow <= 1 or self.cond_max <= 1:
            raise ValueError(f"grow and cond_max must be > 1, got {self.grow!r}, {self.cond_max!r}")
        get_weight(self.weight)
        if self.derivative_weight not in DERIVATIVE_WEIGHTS:
            raise ValueError(f"derivative_weight={self.derivative_weight!r}: allowed: {DERIVATIVE_WEIGHTS}")


@dataclass
class AnchorFits:
    """Fitted target rows of a list of anchors.

    Attributes
    ----------
    rows, const : target → (S, n_unknowns) CSR and (S,) constant
    cond : (S,) condition number of the accepted fit
    radius : (S,) radius finally used
    n_grown : (S,) how many times the radius was enlarged
    n_soft : (S,) soft samples of the accepted fit
    """

    rows: dict
    const: dict
    cond: np.ndarray
    radius: np.ndarray
    n_grown: np.ndarray
    n_soft: np.ndarray


def distance_weighted(fun: Functionals, radius, rule: str) -> Functionals:
    """The soft functionals with a derivative of order ``q`` weighted by ``(r/re)^{2q}``
    (``rule="distance"``) or left as they are (``"radius"``, eq 24 as mmx uses it)."""
    if rule == "radius":
        return fun
    q = np.linalg.norm(fun.offset, axis=1) / np.asarray(radius)[fun.anchor]
    fields = {k: getattr(fun, k) for k in Functionals.__dataclass_fields__}
    fields["weight"] = fun.weight * q ** (2 * fun.order)
    return Functionals(**fields)


def _visible(nodes: NodeSet, cols, sides, see_all: bool) -> np.ndarray:
    """Which neighbours a stencil of material ``sides`` may see (hidden points: never)."""
    mat = nodes.node_material[cols]
    if see_all:
        return mat != HIDDEN
    return (mat == BOTH) | (mat == sides)


def _pass(nodes: NodeSet, anchors, sides, radius, targets, spec: FitSpec, flags: tuple[bool, bool]):
    """One batched fit of the given anchors at the given radii; ``flags = (see_all,
    constant_laplacian)``."""
    see_all, constant_laplacian = flags
    pos = nodes.positions
    nb = find_neighbors(pos, pos[anchors], radius=radius, exclude_self=True, target_ids=anchors)
    rows, cols, off = nb.rows(), nb.indices, nb.offsets
    keep = _visible(nodes, cols, sides[rows], see_all)
    rows, cols, off = rows[keep], cols[keep], off[keep]
    w = get_weight(spec.weight)(np.linalg.norm(off, axis=1) / radius[rows])
    S = len(anchors)
    soft = distance_weighted(nodes.functionals(Pairs(rows, cols, sides[rows], off, w, False)), radius,
                             spec.derivative_weight)
    hard = nodes.functionals(Pairs(np.arange(S), anchors, sides, np.zeros((S, pos.shape[1])), np.ones(S), True))
    fun = Functionals.concat([soft, hard])
    return solve_stencils(fun, radius, targets, spec.order, n_unknowns=nodes.layout.size, cond_max=spec.cond_max,
                          constant_laplacian=constant_laplacian)


def fit_anchors(nodes: NodeSet, anchors, sides, radius, targets, spec: FitSpec, *,
                see_all: bool = False, constant_laplacian: bool = False) -> AnchorFits:
    """Fit the stencils anchored at the nodes ``anchors`` for the materials ``sides``.

    Parameters
    ----------
    nodes : the node set
    anchors : (S,) node ids
    sides : (S,) material of each stencil (0 or 1)
    radius : (S,) or scalar initial support radius
    targets : target names (:func:`~mmsph_core.basis.parse_target`)
    spec : :class:`FitSpec`
    see_all : every node (but hidden points) is visible: the plain operator, no interface
    constant_laplacian : fit with a constant Laplacian (:mod:`.localfit`): the stencils of
        the nodes where the steady equation is imposed from one side (interface, walls)

    Raises
    ------
    FitError
        a stencil still degenerate after ``spec.max_grow`` enlargements.
    """
    anchors = np.asarray(anchors, dtype=np.int64)
    sides = np.asarray(sides, dtype=np.int64)
    S = len(anchors)
    radius = np.broadcast_to(np.asarray(radius, float), (S,)).copy()
    out = AnchorFits(rows={}, const={t: np.zeros(S) for t in targets}, cond=np.full(S, np.inf), radius=radius,
                     n_grown=np.zeros(S, int), n_soft=np.zeros(S, int))
    blocks = {t: [] for t in targets}
    pending = np.arange(S)
    for step in range(spec.max_grow + 1):
        res = _pass(nodes, anchors[pending], sides[pending], radius[pending], targets, spec,
                    (see_all, constant_laplacian))
        good = ~res.failed
        done = pending[good]
        out.cond[done], out.n_soft[done] = res.cond[good], res.n_soft[good]
        lift = sp.csr_matrix((np.ones(good.sum()), (done, np.arange(good.sum()))), shape=(S, good.sum()))
        for t in targets:
            blocks[t].append(lift @ res.rows[t][good])
            out.const[t][done] = res.const[t][good]
        pending = pending[res.failed]
        if len(pending) == 0:
            break
        if step == spec.max_grow:
            _raise(nodes, anchors, sides, radius, res, pending, spec)
        radius[pending] *= spec.grow
        out.n_grown[pending] += 1
    for t in targets:
        out.rows[t] = sum(blocks[t][1:], blocks[t][0]).tocsr()
    return out


def _raise(nodes, anchors, sides, radius, res, pending, spec):
    first = int(pending[0])
    node = int(anchors[first])
    kind = _KIND_NAMES[int(nodes.kinds[node])]
    where = nodes.positions[node].tolist()
    loc = int(np.flatnonzero(res.failed)[0])
    raise FitError(f"{len(pending)} stencil(s) of order {spec.order} stay degenerate or ill conditioned (cond limit "
                   f"{spec.cond_max:.1e}) after enlarging their radius {spec.max_grow} times by {spec.grow}; first: "
                   f"the {kind} at {where}, material {int(sides[first])}, {int(res.n_soft[loc])} sample(s) of its "
                   f"own material and the interface within radius {radius[first]:.4g}, cond = {res.cond[loc]:.3g}. "
                   "Too few nodes of one material near the interface: refine the points or raise the support")
