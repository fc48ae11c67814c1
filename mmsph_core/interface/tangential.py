"""The tangential derivatives of the interface nodes from the temperatures along the interface.

An interface node carries ``τ_j = t_j·∇T`` (continuous across the interface, as ``T`` is).
Its equation makes ``τ_j`` the slope of ``T`` along the interface: about each node ``I``
the interface nodes ``J`` within ``reach · dx`` give tangent-plane coordinates
``s_J = (t_j·(x_J − x_I))_j`` (``d − 1`` of them) and normal offsets
``h_J = n_I·(x_J − x_I)`` (``O(s²)`` on a curved interface). Along the interface

    T_J = T_I + Σ_j τ_j s_{J,j} + (∂T/∂n) h_J + (a smooth function of s, O(s²)),

with ``∂T/∂n = q/κ`` from either side (``q/κ̄``, ``1/κ̄ = ½(1/κ_0 + 1/κ_1)``, is used), and
the weighted least-squares polynomial of order ``p`` in ``s/R`` with no constant term,
fitted to ``T_J − T_I − (q_I/κ̄) h_J`` (weights ``(1 − |s_J|/R)²``, ``R`` the reach), has
the slopes ``τ_j``:

    τ_j(I) − Σ_J c_{jJ} (T_J − T_I − (q_I/κ̄) h_J) = 0.

``T`` along the interface is a smooth function of ``s`` (the projection onto the tangent
is one to one within the reach), so the slope is ``O(dx^p)`` accurate; it is exact for a
linear ``T`` with ``κ_0 = κ_1`` on any interface, and for a piecewise-linear ``T`` that
meets the jump conditions across a straight one (``h = 0``). A node with too few neighbours for
the fit (fewer than ``p + 1``, or a rank-deficient fit) has its reach enlarged by 1.25,
up to 6 times; then the fit is an error.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..basis import multi_indices, value_rows
from .nodes import NodeSet
from .onesided import Equations

__all__ = ["tangential_equations"]


def _slopes(offsets: np.ndarray, reach: float, order: int) -> np.ndarray | None:
    """Weights ``c`` (d − 1, J) of the slopes on ``T_J − T_I``, or None if the fit is degenerate."""
    s = offsets / reach
    alphas = multi_indices(s.shape[1], order, 1)
    if len(s) < len(alphas) + 1:
        return None
    w = np.maximum(1.0 - np.linalg.norm(s, axis=1), 0.0)          # the square root of the weight
    V = w[:, None] * value_rows(s, alphas)
    if np.linalg.matrix_rank(V) < len(alphas):
        return None
    first = [int(np.flatnonzero((alphas == np.eye(s.shape[1], dtype=int)[j]).all(axis=1))[0])
             for j in range(s.shape[1])]
    return np.linalg.pinv(V)[first] * w[None, :] / reach


def tangential_equations(nodes: NodeSet, dx: float, *, order: int = 4, reach: float = 2.6) -> Equations:
    """Rows ``τ_j − Σ_J c_{jJ}(T_J − T_I) = 0`` of every interface node, tangent-major
    (module docstring), scaled by ``dx`` (a slope times a length, like ``T``)."""
    lay = nodes.layout
    M = lay.n_iface
    names = [f for f in lay.iface_fields if f.startswith("tau")]
    if M == 0 or not names:
        return Equations(sp.csr_matrix((0, lay.size)), np.zeros(0))
    X, tang, nrm = nodes.iface.points, nodes.iface.tangents, nodes.iface.normals
    inv_kappa = 0.5 * (1.0 / nodes.kappa[0] + 1.0 / nodes.kappa[1])
    tree = cKDTree(X)
    rows, cols, vals = [], [], []
    for i in range(M):
        R = reach * dx
        for _ in range(7):
            nb = np.asarray([j for j in tree.query_ball_point(X[i], R) if j != i], dtype=np.int64)
            c = _slopes((X[nb] - X[i]) @ tang[i].T, R, order) if len(nb) else None
            if c is not None:
                break
            R *= 1.25
        else:
            raise ValueError(f"the interface node at {X[i].tolist()} has too few interface nodes within "
                             f"{R:.4g} to fit the slope of T along the interface (order {order})")
        h = (X[nb] - X[i]) @ nrm[i]
        for j, name in enumerate(names):
            r = j * M + i
            rows += [r] * (len(nb) + 3)
            cols += list(lay.iface("T", nb)) + [int(lay.iface(k, i)) for k in ("T", "q", name)]
            vals += list(-dx * c[j]) + [dx * c[j].sum(), dx * inv_kappa * (c[j] @ h), dx]
    A = sp.csr_matrix((vals, (rows, cols)), shape=(len(names) * M, lay.size))
    return Equations(A, np.zeros(len(names) * M))
