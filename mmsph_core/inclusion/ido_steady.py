"""IDO on the lattice across a conductivity jump: IDO stencils where they see one material,
one-sided multi-moment fits where they would cross the interface or reach the walls.

IDO carries ``(f, f_x, f_y, f_xy)`` at the nodes and takes ``∇²``, ``∂_x∇²``, ``∂_y∇²`` and
``∂_x∂_y∇²`` from the quintic Hermite stencils of eqs 19-20 on the five-node cross
(:func:`mmsph_core.grid.ido_operators`): 4th order for smooth fields, but a stencil whose
cross straddles the interface sees a kink and is first order, and a node next to a wall
has no wall data in its cross. So:

* ``one-sided``: a node whose cross lies in the box, in its own material and clear of the
  slaved band keeps its IDO rows (``κ_s`` times them); every other node gets the rows of the
  one-sided multi-moment least squares of the least-squares families (value, gradient and
  ``f_xy`` samples, order p, :mod:`mmsph_core.interface.onesided`), coupled through the same
  interface nodes (``T, q, τ``) with the same equations and slaving, and the same wall
  nodes carrying their normal derivative (:mod:`.meshfree`). Measured (lattice, a = 0.25,
  k = 0.01 … 100): max err_T 7e-4 … 1.7e-3 at n = 16, 1.6e-5 … 4.9e-5 at n = 32,
  2.8e-7 … 1.4e-6 at n = 64 (orders 5.1-6.2), and no eigenvalue with a positive real part
  at n = 16;
* ``none``: the product rule with κ pointwise (:mod:`mmsph_core.interface.product`) with
  IDO's own derivatives at the nodes whose cross lies in the box, the fitted ones at the
  nodes next to the walls.

Walls: the wall nodes of the least-squares families (values and tangential derivatives).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..grid import ido_operators
from ..interface.fits import FitSpec
from ..interface.nodes import NodeSet
from ..interface.onesided import Equations
from ..interface.product import kappa_derivatives, leibniz_terms
from ..methods import diffusion_target
from .exact import WallData
from .meshfree import Family, assemble, finish, fitted_rows
from .options import MaterialPair, SteadyOptions
from .registry import register_solver

__all__ = ["solve_ido", "ido_rows", "cross_nodes"]

MOMENTS = ("f", "fx", "fy", "fxy")
_IDO_NAMES = ("fxx", "fyy", "fxxx", "fyyy", "fxyy", "fxxy", "fxxxy", "fxyyy")


def cross_nodes(nodes: NodeSet, ids, interface: str) -> np.ndarray:
    """Which of the nodes ``ids`` keep IDO rows: the cross in the box and (``one-sided``)
    all five nodes of one material and visible."""
    n = int(round(np.sqrt(nodes.layout.n_points)))
    ids = np.asarray(ids)
    i, j = ids // n, ids % n
    ok = (i > 0) & (i < n - 1) & (j > 0) & (j < n - 1)
    if interface != "one-sided":
        return ok
    mat = nodes.node_material[:nodes.layout.n_points]
    for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        nb = np.clip(i + di, 0, n - 1) * n + np.clip(j + dj, 0, n - 1)
        ok &= mat[nb] == mat[ids]
    return ok & (mat[ids] >= 0)


def _ido_derivative(op, name: str, n_points: int) -> sp.csr_matrix:
    """IDO's operator for a derivative: a moment's selection or one of its targets."""
    if name in MOMENTS:
        k = MOMENTS.index(name)
        return sp.hstack([sp.identity(n_points, format="csr") if m == k else sp.csr_matrix((n_points, n_points))
                          for m in range(len(MOMENTS))], format="csr")
    return op.matrices[name]


def ido_rows(nodes: NodeSet, spec: FitSpec, ids, radius, interface: str) -> Equations:
    """The rows of the nodes ``ids`` (moment-major): IDO where :func:`cross_nodes`, fitted
    (:func:`~mmsph_core.inclusion.meshfree.fitted_rows`) elsewhere."""
    lay = nodes.layout
    N = lay.n_points
    n = int(round(np.sqrt(N)))
    ids = np.asarray(ids, dtype=np.int64)
    keep = cross_nodes(nodes, ids, interface)
    own, rest = ids[keep], ids[~keep]
    fitted = fitted_rows(nodes, spec, rest, radius, interface)
    targets = [diffusion_target(m, 2) for m in MOMENTS]
    op = ido_operators(n, 2, targets + list(_IDO_NAMES), closure="one-sided")
    if interface == "one-sided":
        kap = np.asarray(nodes.kappa)[nodes.material[own]]
        blocks = [sp.diags(kap) @ op.matrices[t][own] for t in targets]
    else:
        dk = kappa_derivatives(nodes.points, np.asarray(nodes.kappa)[nodes.material], 3, spec.radius, 3)
        blocks = []
        for m in MOMENTS:
            beta = (m[1:].count("x"), m[1:].count("y"))
            acc = None
            for coef, gamma, delta in leibniz_terms(beta, 2):
                D = _ido_derivative(op, "f" + "x" * delta[0] + "y" * delta[1], N)[own]
                term = sp.diags(coef * dk[gamma][own]) @ D
                acc = term if acc is None else acc + term
            blocks.append(acc)
    size = lay.size
    pad = sp.csr_matrix((len(own), size - len(MOMENTS) * N))
    ido = [sp.hstack([b, pad], format="csr") for b in blocks]
    return _merge(ids, keep, fitted, ido)


def _merge(ids, keep, fitted: Equations, ido) -> Equations:
    """Rows in the order of ``ids``, moment by moment, from the fitted and the IDO blocks."""
    K = len(ids)
    n_fit, n_ido = int((~keep).sum()), int(keep.sum())
    pos_fit, pos_ido = np.flatnonzero(~keep), np.flatnonzero(keep)
    rows, consts = [], []
    for a, block in enumerate(ido):
        lift_f = sp.csr_matrix((np.ones(n_fit), (pos_fit, np.arange(n_fit))), shape=(K, n_fit))
        lift_i = sp.csr_matrix((np.ones(n_ido), (pos_ido, np.arange(n_ido))), shape=(K, n_ido))
        rows.append(lift_f @ fitted.A[a * n_fit:(a + 1) * n_fit] + lift_i @ block)
        c = np.zeros(K)
        c[pos_fit] = fitted.c[a * n_fit:(a + 1) * n_fit]
        consts.append(c)
    return Equations(sp.vstack(rows, format="csr"), np.concatenate(consts), fitted.fits)


@register_solver("ido", ("one-sided", "none"), lattice=True, order=5, node_order=6, h=0.7, support=3.0,
                 one_sided=1.25, slave_band=0.3)
def solve_ido(points, material: MaterialPair, walls: WallData, dx: float, interface: str, options: SteadyOptions):
    """IDO with one-sided multi-moment fits at the cut and wall nodes (module docstring)."""
    family = Family("ido", MOMENTS, ido_rows, steady_nodes=True)
    return finish(assemble(family, points, material, walls, dx, interface, options), options)
