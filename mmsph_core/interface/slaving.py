"""Points slaved to the interface: the points within a thin band of it take their moments
from the one-sided stencil of the nearest interface node.

A point at a distance ``ε ≪ dx`` from an interface node that it sees as a datum (value and
derivatives) is coupled to it by entries ``O(1/ε²)``, and for data with derivatives the
coupling of its gradient moment to its own third derivatives is anti-diffusive (a value
and a slope sample at offset ``ε`` fix ``T_nnn ≈ (6ε b − 12 a)/ε³`` with ``a, b`` the
mismatches, ``∂T_nnn/∂T_n = +6/ε²``). So the points with ``|φ| < band · dx`` are *slaved*:
they carry no equation, are no one's datum (hidden, :mod:`.nodes`), and their moments are
the Taylor polynomial of the nearest interface node's one-sided stencil of their own
material evaluated at the point,

    D^β T(x_i) = Σ_{|α| ≤ p} D^α P_I(x_I) ∂^β[(x_i − x_I)^α / α!],

a fixed linear combination of the unknowns (the stencils are those of the interface
equations, fitted for every derivative, :func:`~.onesided.interface_equations`).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..basis import multi_indices
from .fits import AnchorFits
from .localfit import GAMMAS, derivative_rows
from .nodes import NodeSet
from .onesided import derivative_names

__all__ = ["slaved_points", "slaved_moments"]


def slaved_points(phi, dx: float, band: float) -> np.ndarray:
    """The points with ``|φ| < band · dx`` (none when ``band`` is 0)."""
    if not (np.isfinite(band) and band >= 0):
        raise ValueError(f"the slaving band must be a finite number >= 0 (spacings), got {band!r}")
    return np.flatnonzero(np.abs(np.asarray(phi, float)) < band * dx)


def slaved_moments(nodes: NodeSet, fits: AnchorFits, ids, order: int) -> tuple[sp.csr_matrix, np.ndarray]:
    """The moments of the slaved points ``ids`` as ``R @ U + r``: rows moment-major
    (``[f of ids, f_x of ids, ...]``). ``fits`` are the interface stencils of
    :func:`~.onesided.interface_equations` (all derivatives, material 0 then 1)."""
    lay = nodes.layout
    ids = np.asarray(ids, dtype=np.int64)
    dim = nodes.points.shape[1]
    if len(ids) == 0:
        return sp.csr_matrix((0, lay.size)), np.zeros(0)
    if lay.n_iface == 0:
        raise ValueError("points are slaved to the interface but no interface node was found")
    _, near = cKDTree(nodes.iface.points).query(nodes.points[ids])
    anchor = np.asarray(nodes.material, np.int64)[ids] * lay.n_iface + near     # materials are int8
    alphas = multi_indices(dim, order, 0)
    names = derivative_names(dim, order)
    gammas = GAMMAS(dim)
    off = nodes.points[ids] - nodes.iface.points[near]
    pick = sp.csr_matrix((np.ones(len(ids)), (np.arange(len(ids)), anchor)), shape=(len(ids), 2 * lay.n_iface))
    n_s, n_a = len(ids), len(alphas)
    D = sp.vstack([pick @ fits.rows[t] for t in names], format="csr")  # D^α P_I, α-major, per slaved point
    d0 = np.stack([pick @ fits.const[t] for t in names], axis=1)
    # row i of the moment's block: Σ_α w[i, α] (D^α P_I)[i], one product over the stacked rows
    cols = (np.arange(n_a)[None, :] * n_s + np.arange(n_s)[:, None]).ravel()
    rows = np.repeat(np.arange(n_s), n_a)
    blocks, consts = [], []
    for moment in lay.moments:
        g = np.zeros((n_s, len(gammas)))
        g[:, int(np.flatnonzero((gammas == [moment[1:].count("xyz"[k]) for k in range(dim)]).all(axis=1))[0])] = 1.0
        w = derivative_rows(off, alphas, g, gammas)             # ∂^β (Δ^α/α!)
        W = sp.csr_matrix((w.ravel(), (rows, cols)), shape=(n_s, n_a * n_s))
        blocks.append(W @ D)
        consts.append((w * d0).sum(axis=1))
    return sp.vstack(blocks, format="csr"), np.concatenate(consts)
