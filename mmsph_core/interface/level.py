"""The material interface as the methods see it: from a level function sampled at the points.

A material is given by the values ``φ_i`` of a level function at the points (for a circle
its signed distance ``|x − c| − a``); material 0 (the inclusion) is ``φ < 0``, material 1
is ``φ ≥ 0``. Nothing here knows the exact shape: the interface ``φ = 0`` is found from the
samples, so the same code serves a material that moves with the points.

Interface nodes (:func:`locate_interface`):

1. candidates: the points with a point of the other material within ``(band + 1) dx``
   whose distance estimate ``|φ̃|/|∇φ̃|`` (the first Newton step below) is under
   ``(band + ½) dx``;
2. about each candidate ``x_c`` the *local least-squares fit* of φ (the unanchored value
   fit of order ``p`` of :func:`mmsph_core.lsq.fit`) gives a Taylor polynomial
   ``φ̃(x) = Σ_{|α|≤p} D^αφ̃(x_c) (x − x_c)^α/α!``, and the candidate is projected onto its
   zero set by Newton steps ``x ← x − φ̃(x) ∇φ̃(x)/|∇φ̃(x)|²`` until the step is below
   ``1e-13 dx`` (at most ``newton`` steps; a vanishing ``|∇φ̃|`` or a projection that does
   not settle within the support is an error). For a signed distance the first step is
   already the closest-point projection ``x − φ∇φ/|∇φ|²``;
3. the feet within ``band · dx`` of their point are kept and thinned greedily, the closest
   first: a node is kept when no kept node lies within ``min_gap · dx``. Distances are
   those of the projection, so the level function need not be a distance.

The normal is ``n = ∇φ̃/|∇φ̃|`` at the node (pointing from material 0 into material 1);
the tangents are an orthonormal basis of its complement (in 2-D ``t = (−n_y, n_x)``). For a
fit of order p the node lies within ``O(dx^{p+1})`` of the true interface and the normal
is ``O(dx^p)`` accurate, whatever the level function (signed distance or not).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..basis import gradient_rows, multi_indices, value_rows
from ..lsq import Fallback, Radius, fit
from ..neighbors import check_points, find_neighbors

__all__ = ["InterfaceNodes", "locate_interface", "nodes_at", "project_to_interface", "subset", "tangent_basis",
           "material_of"]


def material_of(phi) -> np.ndarray:
    """The material of each sample: 0 where ``φ < 0`` (the inclusion), 1 elsewhere."""
    phi = np.asarray(phi, dtype=float)
    if not np.all(np.isfinite(phi)):
        bad = int(np.flatnonzero(~np.isfinite(phi))[0])
        raise ValueError(f"the level function must be finite at every point; point {bad} has {phi[bad]}")
    return (phi >= 0).astype(np.int8)


@dataclass(frozen=True)
class InterfaceNodes:
    """Points on the interface found from the sampled level function.

    Attributes
    ----------
    points : (M, d) positions on ``φ̃ = 0``
    normals : (M, d) unit normals from material 0 into material 1
    tangents : (M, d − 1, d) orthonormal tangents
    source : (M,) the point each node was projected from
    residual : (M,) ``|φ̃|`` of the fit at the node after the last step
    steps : (M,) Newton steps taken
    """

    points: np.ndarray
    normals: np.ndarray
    tangents: np.ndarray
    source: np.ndarray
    residual: np.ndarray
    steps: np.ndarray

    def __len__(self) -> int:
        return len(self.points)


def tangent_basis(normals: np.ndarray) -> np.ndarray:
    """An orthonormal basis of the plane normal to each unit normal: (M, d − 1, d).

    In 2-D ``t = (−n_y, n_x)`` (the normal turned anticlockwise); in 3-D the last two right
    singular vectors of ``nᵀ``, made right-handed."""
    n = np.asarray(normals, dtype=float)
    d = n.shape[1]
    if d == 1:
        return np.zeros((len(n), 0, 1))
    if d == 2:
        return np.stack([-n[:, 1], n[:, 0]], axis=1)[:, None, :]
    _, _, vt = np.linalg.svd(n[:, None, :], full_matrices=True)
    t = vt[:, 1:, :].copy()
    flip = np.einsum("ij,ij->i", np.cross(t[:, 0], t[:, 1]), n) < 0
    t[flip, 1] *= -1
    return t


def _local_polynomials(points, phi, centres, order, radius):
    """The Taylor coefficients ``D^α φ̃`` (all ``|α| ≤ p``) of the unanchored local fit of
    order ``p`` about each centre: ``(alphas (M, d), coefficients (n_centres, M))``."""
    d = points.shape[1]
    alphas = multi_indices(d, order, 0)
    names = ["f" + "".join("xyz"[k] * int(a[k]) for k in range(d)) for a in alphas]
    op = fit(points, names, order, "value", neighbors=Radius(radius), target_points=centres,
             fallback=Fallback("enlarge", grow=1.25, max_grow=4))
    return alphas, np.stack([op.apply(t, phi) for t in names], axis=1)


def _evaluate(alphas, coef, offset):
    """A Taylor polynomial ``Σ c_α Δ^α/α!`` and its gradient at the offsets Δ (one polynomial per row)."""
    val = np.einsum("im,im->i", coef, value_rows(offset, alphas))
    grad = np.stack([np.einsum("im,im->i", coef, gradient_rows(offset, alphas, k)) for k in range(offset.shape[1])],
                    axis=1)
    return val, grad


def _newton(alphas, coef, newton, tol, reach, pts, cand):
    """Newton steps onto the zero set of each local polynomial, from its centre: the offsets
    and the steps taken (errors when a gradient vanishes or a step does not settle)."""
    off = np.zeros((len(coef), alphas.shape[1]))
    steps = np.zeros(len(coef), int)
    active = np.ones(len(coef), bool)
    for _ in range(newton):
        val, grad = _evaluate(alphas, coef[active], off[active])
        g2 = np.einsum("ij,ij->i", grad, grad)
        if np.any(g2 <= 1e-24):
            i = int(cand[np.flatnonzero(active)[np.argmin(g2)]])
            raise ValueError(f"the fitted level function has no gradient near point {i} at {pts[i].tolist()}: "
                             "its zero set cannot be located there")
        step = -(val / g2)[:, None] * grad
        off[active] += step
        steps[active] += 1
        done = np.linalg.norm(step, axis=1) <= tol
        active[np.flatnonzero(active)[done]] = False
        if not active.any():
            break
    far = np.linalg.norm(off, axis=1) > reach
    if active.any() or far.any():
        i = int(cand[np.flatnonzero(active | far)[0]])
        raise ValueError(f"projecting point {i} at {pts[i].tolist()} onto the interface did not settle within "
                         f"the support of its fit in {newton} Newton steps")
    return off, steps


def _thin(points, priority, gap):
    """Indices of a greedy selection: in order of ``priority``, keep a point when no kept
    point lies closer than ``gap``."""
    order = np.argsort(priority, kind="stable")
    tree = cKDTree(points)
    close = tree.query_ball_point(points, gap * (1 - 1e-12))
    taken = np.zeros(len(points), bool)
    blocked = np.zeros(len(points), bool)
    for i in order:
        if blocked[i]:
            continue
        taken[i] = True
        blocked[close[i]] = True
    return np.flatnonzero(taken)


def _check(points, phi, dx, **positive):
    pts = check_points(points, "points")
    phi = np.asarray(phi, dtype=float)
    if phi.shape != (len(pts),):
        raise ValueError(f"phi must have one value per point, shape ({len(pts)},), got {phi.shape}")
    material_of(phi)
    for name, v in dict(dx=dx, **positive).items():
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    return pts, phi


def _empty(d: int) -> InterfaceNodes:
    return InterfaceNodes(np.zeros((0, d)), np.zeros((0, d)), np.zeros((0, max(d - 1, 0), d)), np.zeros(0, int),
                          np.zeros(0), np.zeros(0, int))


def project_to_interface(points, phi, ids, dx: float, *, order: int = 4, support: float = 2.5, newton: int = 6,
                         recentre: int = 0) -> InterfaceNodes:
    """The feet of the points ``ids`` on the interface (steps 2 of the module docstring),
    with their normals and tangents, one per point, in the order of ``ids``.

    ``recentre`` repeats the fit about the foot and the projection that many times."""
    pts, phi = _check(points, phi, dx, support=support)
    ids = np.asarray(ids, dtype=np.int64)
    if len(ids) == 0:
        return _empty(pts.shape[1])
    x = pts[ids]
    steps = np.zeros(len(ids), int)
    for _ in range(1 + recentre):
        alphas, coef = _local_polynomials(pts, phi, x, order, support * dx)
        off, k = _newton(alphas, coef, newton, 1e-13 * dx, support * dx, pts, ids)
        x = x + off
        steps += k
    val, grad = _evaluate(alphas, coef, off)
    normals = grad / np.linalg.norm(grad, axis=1)[:, None]
    return InterfaceNodes(points=x, normals=normals, tangents=tangent_basis(normals), source=ids,
                          residual=np.abs(val), steps=steps)


def nodes_at(points, phi, at, dx: float, *, order: int = 4, support: float = 2.5) -> InterfaceNodes:
    """Interface nodes at given positions ``at`` (nodes carried with the material, which stay
    on its interface), their normals and tangents from the local fit of ``φ`` about each."""
    pts, phi = _check(points, phi, dx, support=support)
    at = np.asarray(at, float)
    if len(at) == 0:
        return _empty(pts.shape[1])
    alphas, coef = _local_polynomials(pts, phi, at, order, support * dx)
    val, grad = _evaluate(alphas, coef, np.zeros_like(at))
    norm = np.linalg.norm(grad, axis=1)
    if np.any(norm <= 1e-12):
        i = int(np.argmin(norm))
        raise ValueError(f"the fitted level function has no gradient at the interface node {at[i].tolist()}")
    normals = grad / norm[:, None]
    return InterfaceNodes(points=at.copy(), normals=normals, tangents=tangent_basis(normals),
                          source=np.full(len(at), -1), residual=np.abs(val), steps=np.zeros(len(at), int))


def subset(nodes: InterfaceNodes, keep) -> InterfaceNodes:
    """The interface nodes ``keep`` (indices or a mask)."""
    return InterfaceNodes(*(getattr(nodes, f)[keep] for f in InterfaceNodes.__dataclass_fields__))


def locate_interface(points, phi, dx: float, *, band: float = 0.75, min_gap: float = 0.6, order: int = 4,
                     support: float = 2.5, newton: int = 6) -> InterfaceNodes:
    """Interface nodes, normals and tangents from the level values ``phi`` at ``points``
    (candidates, projection and thinning: see the module docstring).

    Parameters
    ----------
    points : (N, d) the points where φ is sampled
    phi : (N,) the level values (material 0 where φ < 0)
    dx : the point spacing
    band : nodes are the feet of the points within ``band · dx`` of the interface
    min_gap : nodes are at least ``min_gap · dx`` apart
    order : Taylor order of the local fit of φ
    support : its radius in spacings (enlarged where the fit is ill conditioned)
    newton : largest number of Newton steps

    Returns
    -------
    InterfaceNodes (empty when no point is near the interface)

    Raises
    ------
    ValueError
        bad arguments, a non-finite φ, a fitted gradient that vanishes, or a projection
        that does not settle.
    """
    pts, phi = _check(points, phi, dx, band=band, min_gap=min_gap, support=support)
    mat = material_of(phi)
    nb = find_neighbors(pts, radius=(band + 1.0) * dx)
    rows = nb.rows()
    cut = np.bincount(rows[mat[nb.indices] != mat[rows]], minlength=len(pts)) > 0
    cand = np.flatnonzero(cut)
    if len(cand):      # the first Newton step estimates the distance: far candidates are not projected
        alphas, coef = _local_polynomials(pts, phi, pts[cand], order, support * dx)
        val, grad = _evaluate(alphas, coef, np.zeros((len(cand), pts.shape[1])))
        with np.errstate(divide="ignore", invalid="ignore"):
            estimate = np.abs(val) / np.linalg.norm(grad, axis=1)
        cand = cand[estimate < (band + 0.5) * dx]
    if len(cand) == 0:
        return _empty(pts.shape[1])
    feet = project_to_interface(pts, phi, cand, dx, order=order, support=support, newton=newton)
    dist = np.linalg.norm(feet.points - pts[cand], axis=1)
    near = np.flatnonzero(dist < band * dx)
    feet = subset(feet, near)
    return subset(feet, _thin(feet.points, dist[near], min_gap * dx))
