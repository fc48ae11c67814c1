"""Dirichlet wall nodes of the unit square for the meshfree methods.

Each wall carries the nodes ``i · dx`` (``i = 0 .. n``) along it, the four corners shared,
so that the wall data are sampled at the point spacing and the heat through a wall can be
integrated by the composite Simpson rule on those nodes. A node's value is the prescribed
``T``; its tangential derivative is the derivative of the wall data along the wall (known);
at a corner both are tangential, so the whole gradient is known. The normal derivative of a
non-corner node is, for the gradient-carrying methods with the ``one-sided`` treatment, an
unknown (:attr:`~mmsph_core.interface.nodes.Layout.n_wall`,
:meth:`~mmsph_core.interface.nodes.NodeSet.wall_unknowns`).
"""
from __future__ import annotations

import numpy as np

from ..interface.nodes import WallNodes
from .exact import WallData

__all__ = ["square_wall_nodes", "simpson_weights", "wall_ids", "TOP"]

#: the wall ``z = 1``: axis 1, upper side
TOP = (1, 1)


def square_wall_nodes(n: int, data: WallData, material) -> WallNodes:
    """The ``4n`` wall nodes of the unit square at spacing ``1/n`` with their data.

    Parameters
    ----------
    n : intervals per wall (the node spacing is ``1/n``)
    data : the Dirichlet data (value and gradient of the field on the walls)
    material : callable ``(W, 2) wall points → (W,)`` materials (0 or 1), e.g. the sign of
        the level function there

    Returns
    -------
    WallNodes, ordered wall by wall (x = 0, x = 1, z = 0, z = 1), corners once.
    """
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 2:
        raise ValueError(f"wall nodes need n >= 2 intervals per wall, got {n!r}")
    s = np.arange(n + 1) / n
    pos, nrm = [], []
    for axis in (0, 1):
        for side in (0, 1):
            p = np.zeros((n + 1, 2))
            p[:, axis] = side
            p[:, 1 - axis] = s
            normal = np.zeros(2)
            normal[axis] = 1.0 if side else -1.0
            keep = slice(None) if axis == 0 else slice(1, n)  # the corners belong to the x-walls
            pos.append(p[keep])
            nrm.append(np.tile(normal, (len(p[keep]), 1)))
    pos, nrm = np.concatenate(pos), np.concatenate(nrm)
    corner = np.all((pos == 0) | (pos == 1), axis=1)
    value = np.asarray(data.value(pos), dtype=float)
    grad = np.asarray(data.gradient(pos), dtype=float)
    if value.shape != (len(pos),) or grad.shape != pos.shape:
        raise ValueError(f"the wall data must give one value and one gradient per node; got shapes {value.shape}, "
                         f"{grad.shape} for {len(pos)} nodes")
    if not (np.all(np.isfinite(value)) and np.all(np.isfinite(grad))):
        raise ValueError("the wall data are not finite at every wall node")
    known = grad.copy()
    known[~corner] *= 1.0 - np.abs(nrm[~corner])       # only the tangential part is data
    mat = np.asarray(material(pos))
    if mat.shape != (len(pos),) or not np.all((mat == 0) | (mat == 1)):
        raise ValueError("the wall nodes' materials must be 0 or 1, one per node")
    return WallNodes(points=pos, normals=nrm, value=value, gradient=known, known_normal=corner,
                     material=mat.astype(np.int8))


def simpson_weights(n: int) -> np.ndarray:
    """Composite Simpson weights on ``n + 1`` equally spaced nodes of [0, 1] (``n`` even);
    for odd ``n`` the last three intervals use Simpson's 3/8 rule. Exact on cubics."""
    if n < 2:
        raise ValueError(f"Simpson's rule needs n >= 2 intervals, got {n}")
    h = 1.0 / n
    w = np.zeros(n + 1)
    m = n if n % 2 == 0 else n - 3
    if m > 0:
        pattern = np.ones(m + 1)
        pattern[1:m:2] = 4.0
        pattern[2:m:2] = 2.0
        w[:m + 1] += h / 3.0 * pattern
    if n % 2:
        w[m:m + 4] += 3.0 * h / 8.0 * np.array([1.0, 3.0, 3.0, 1.0])
    return w


def wall_ids(walls: WallNodes, wall) -> np.ndarray:
    """Nodes of one wall ``(axis, side)`` ordered along it, corners included."""
    axis, side = wall
    on = np.isclose(walls.points[:, axis], float(side))
    ids = np.flatnonzero(on)
    return ids[np.argsort(walls.points[ids, 1 - axis], kind="stable")]
