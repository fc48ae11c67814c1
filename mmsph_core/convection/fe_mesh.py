"""Quadratic triangle meshes of the unit square that fit a material's interface.

:func:`fitted_mesh` makes the mesh of :class:`~.fe_reference.FEReference`: a background
lattice (spacing ``h``, optionally graded towards the walls), the interface sampled at
spacing about ``h`` with one ring of points on each side of it at distance ``√3/2`` of the
spacing, and the Delaunay triangulation of all of them. The rings make the chords between
neighbouring interface points the short diagonals of near-rhombi, so the triangulation
contains them: no triangle crosses the interface, which is checked, not assumed. The
quadratic (P2) elements put the mid-edge node of every interface chord on the interface
itself (isoparametric elements), so the material boundary is curved to third order in the
spacing.

The interface is that of :class:`~.materials.Material` at t = 0: the disk's circle, or the
layer's curve ``z = 0.5 + 0.1 sin 2πx`` from wall to wall.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay

from .materials import DISK_CENTRE, DISK_RADIUS, Material, label_curve

__all__ = ["P2Mesh", "fitted_mesh", "graded_coordinates", "project"]


@dataclass(frozen=True)
class P2Mesh:
    """A quadratic triangle mesh.

    ``nodes`` (n, 2); ``elements`` (m, 6) node indices, vertices then the mid-edge nodes of
    the edges (0, 1), (1, 2), (2, 0); ``material`` (m,) 1 inside the material, 0 outside;
    ``triangulation`` the Delaunay triangulation of the vertices (to locate points);
    ``h`` the background spacing.
    """

    nodes: np.ndarray
    elements: np.ndarray
    material: np.ndarray
    triangulation: Delaunay
    h: float

    @property
    def n_nodes(self) -> int:
        return len(self.nodes)


def graded_coordinates(h: float, wall_h: float | None) -> np.ndarray:
    """Lattice coordinates in [0, 1]: uniform at spacing about ``h``; with ``wall_h`` < h the
    spacing grows geometrically (ratio ≤ 1.15) from ``wall_h`` at 0 and 1 to ``h``."""
    if wall_h is None or wall_h >= h:
        n = int(np.ceil(1.0 / h))
        return np.linspace(0.0, 1.0, n + 1)
    steps = [wall_h]
    while steps[-1] < h:
        steps.append(min(h, steps[-1] * 1.15))
    edge = np.cumsum(steps)
    edge = edge[edge < 0.5 - h]
    middle = np.linspace(edge[-1], 1.0 - edge[-1], max(2, int(np.ceil((1 - 2 * edge[-1]) / h)) + 1))
    return np.unique(np.concatenate([[0.0], edge, middle, 1.0 - edge[::-1], [1.0]]))


def _circle(h):
    n_c = max(12, int(np.ceil(2 * np.pi * DISK_RADIUS / h)))
    ang = 2 * np.pi * np.arange(n_c) / n_c
    half = ang + np.pi / n_c
    chord = 2 * DISK_RADIUS * np.sin(np.pi / n_c)
    delta = chord * np.sqrt(3) / 2
    c = np.asarray(DISK_CENTRE)

    def ring(a, r):
        return c + r * np.c_[np.cos(a), np.sin(a)]

    on = ring(ang, DISK_RADIUS)
    edges = np.c_[np.arange(n_c), (np.arange(n_c) + 1) % n_c]
    return on, edges, np.vstack([ring(half, DISK_RADIUS - delta), ring(half, DISK_RADIUS + delta)]), delta


def _curve(h):
    # arc-length sampling of z = 0.5 + 0.1 sin 2πx, wall to wall
    x = np.linspace(0, 1, 4001)
    z = label_curve(x)
    s = np.concatenate([[0], np.cumsum(np.hypot(np.diff(x), np.diff(z)))])
    n_c = max(8, int(np.ceil(s[-1] / h)))
    xs = np.interp(np.linspace(0, s[-1], n_c + 1), s, x)
    on = np.c_[xs, label_curve(xs)]
    mid = np.interp(np.linspace(0, s[-1], 2 * n_c + 1)[1::2], s, x)
    slope = 0.2 * np.pi * np.cos(2 * np.pi * mid)
    normal = np.c_[-slope, np.ones_like(slope)] / np.hypot(slope, 1)[:, None]
    chord = s[-1] / n_c
    delta = chord * np.sqrt(3) / 2
    base = np.c_[mid, label_curve(mid)]
    edges = np.c_[np.arange(n_c), np.arange(1, n_c + 1)]
    # the rings reach the walls: a point there on each side, on the wall itself
    ends = np.array([[0.0, label_curve(0.0) - delta], [0.0, label_curve(0.0) + delta],
                     [1.0, label_curve(1.0) - delta], [1.0, label_curve(1.0) + delta]])
    return on, edges, np.vstack([base - delta * normal, base + delta * normal, ends]), delta


def _distance(material: Material, p: np.ndarray) -> np.ndarray:
    """The material's level function (< 0 inside): the signed distance to the circle, or
    the height above the layer's curve."""
    if material.shape == "disk":
        return np.hypot(p[:, 0] - DISK_CENTRE[0], p[:, 1] - DISK_CENTRE[1]) - DISK_RADIUS
    return p[:, 1] - label_curve(p[:, 0])


def project(material: Material, p: np.ndarray) -> np.ndarray:
    """Points near the interface moved onto it (the disk: radially; the layer: vertically)."""
    if material.shape == "disk":
        c = np.asarray(DISK_CENTRE)
        d = p - c
        return c + DISK_RADIUS * d / np.linalg.norm(d, axis=1)[:, None]
    return np.c_[p[:, 0], label_curve(p[:, 0])]


def fitted_mesh(material: Material | None, h: float, wall_h: float | None = None) -> P2Mesh:
    """The P2 mesh of the unit square at background spacing ``h`` (``wall_h``: the spacing
    at the walls, see :func:`graded_coordinates`), fitted to ``material``'s interface (None:
    no interface, every element of material 0). Raises ValueError if a triangle crosses the
    interface or an interface chord is missing (a spacing too coarse for the shape)."""
    if not (0 < h <= 0.1):
        raise ValueError(f"the mesh spacing h must be in (0, 0.1], got {h!r}")
    xs = graded_coordinates(h, wall_h)
    X, Z = np.meshgrid(xs, xs, indexing="ij")
    bg = np.c_[X.ravel(), Z.ravel()]
    if material is None:
        on = np.zeros((0, 2))
        edges = np.zeros((0, 2), int)
        rings = np.zeros((0, 2))
    else:
        on, edges, rings, delta = (_circle if material.shape == "disk" else _curve)(h)
        dist = np.abs(_distance(material, bg))
        # the layer's level function is vertical distance; fine near a gentle curve
        spacing = np.minimum(np.gradient(xs).min(), h)
        bg = bg[dist > delta + 0.55 * max(spacing, 0.5 * delta)]
        rings = rings[(rings >= 0).all(axis=1) & (rings <= 1).all(axis=1)]
    pts = np.vstack([on, rings, bg])
    tri = Delaunay(pts)
    simp = tri.simplices
    p = pts[simp]
    area = 0.5 * ((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
                  - (p[:, 2, 0] - p[:, 0, 0]) * (p[:, 1, 1] - p[:, 0, 1]))
    if area.min() <= 1e-14:
        raise ValueError(f"the mesh at h = {h} has a degenerate triangle (area {area.min():.3g})")
    n_on = len(on)
    if material is None:
        mat = np.zeros(len(simp), int)
    else:
        d = _distance(material, pts)
        d[:n_on] = 0.0
        tol = 1e-9
        inside = (d[simp] < -tol).any(axis=1)
        outside = (d[simp] > tol).any(axis=1)
        if np.any(inside & outside):
            raise ValueError(f"the mesh at h = {h} has {int(np.sum(inside & outside))} triangles across the interface")
        if not inside.any() or not outside.any():
            raise ValueError(f"the mesh at h = {h} has no element on one side of the interface")
        mat = inside.astype(int)
    # edges and their mid-edge nodes
    local = np.array([[0, 1], [1, 2], [2, 0]])
    e = np.sort(simp[:, local].reshape(-1, 2), axis=1)
    uniq, inv = np.unique(e, axis=0, return_inverse=True)
    inv = inv.ravel()
    mids = 0.5 * (pts[uniq[:, 0]] + pts[uniq[:, 1]])
    if len(edges):
        want = np.sort(edges, axis=1)
        key = uniq[:, 0] * len(pts) + uniq[:, 1]
        wkey = want[:, 0] * len(pts) + want[:, 1]
        found = np.isin(wkey, key)
        if not found.all():
            raise ValueError(f"the mesh at h = {h} misses {int(np.sum(~found))} interface chords")
        curved = np.isin(key, wkey)
        mids[curved] = project(material, mids[curved])
    nodes = np.vstack([pts, mids])
    elements = np.c_[simp, len(pts) + inv.reshape(-1, 3)]
    return P2Mesh(nodes, elements, mat, tri, float(h))
