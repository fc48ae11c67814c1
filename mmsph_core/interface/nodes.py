"""The nodes of a least-squares interface problem, their unknowns and their data.

Three kinds of node carry data for the local fits of :mod:`.localfit`:

* **points** (the particles or lattice nodes): their material (0 where ``φ < 0``) and their
  moments, ``f`` (lsq), ``f, ∇f`` (mado) or ``f, f_x, f_y, f_xy`` (2-D IDO), all unknowns.
  A point may be *hidden*: it carries unknowns but is no one's datum (the points slaved to
  the interface, :mod:`.slaving`);
* **interface nodes** (:class:`~.level.InterfaceNodes`): shared by both materials. They
  carry ``T`` (continuous), the normal flux ``q = κ ∂T/∂n`` (continuous) and, optionally,
  the tangential derivatives ``τ_j = t_j·∇T`` (continuous). Seen from material ``s`` of
  conductivity ``κ_s`` they are a value sample ``T``, a normal-derivative sample
  ``∂T/∂n = q/κ_s`` and tangential samples ``τ_j``: the jump conditions ``[T] = 0``,
  ``[κ ∂T/∂n] = 0``, ``[∂T/∂t] = 0`` are built into the data;
* **wall nodes** (:class:`WallNodes`): Dirichlet data, the value ``g`` and (for the
  gradient-carrying methods) its tangential derivatives, all known; when the layout has a
  wall block (``Layout.n_wall``), the normal derivative ``∂T/∂n`` of every node whose
  gradient is not all known (all but the corners) is an unknown, and a datum too.

Unknowns are stacked ``[point moments (moment-major, as every mmx operator), interface
fields (field-major), wall normal derivatives (in the order of the wall nodes)]``
(:class:`Layout`). :meth:`NodeSet.functionals` emits, for a list of
(anchor, node) pairs, one entry per functional a node offers, with the affine expression
of its value in the unknowns.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .level import InterfaceNodes
from .localfit import GAMMAS, Functionals

__all__ = ["WallNodes", "Layout", "NodeSet", "Pairs", "POINT", "IFACE", "WALL", "BOTH", "HIDDEN"]

POINT, IFACE, WALL = 0, 1, 2
#: the material of an interface node: seen from both sides
BOTH = -1
#: the material a hidden point shows: seen by no one
HIDDEN = -2


@dataclass(frozen=True)
class WallNodes:
    """Dirichlet nodes on the walls of a box (axis-aligned normals).

    Attributes
    ----------
    points : (W, d)
    normals : (W, d) outward unit normals (at a corner: one of the two)
    value : (W,) the prescribed ``T``
    gradient : (W, d) the known part of ``∇T``: its tangential components (at a corner, all)
    known_normal : (W,) bool, the whole gradient is known (corners)
    material : (W,) the material the node lies in
    """

    points: np.ndarray
    normals: np.ndarray
    value: np.ndarray
    gradient: np.ndarray
    known_normal: np.ndarray
    material: np.ndarray

    def __len__(self) -> int:
        return len(self.points)


@dataclass(frozen=True)
class Layout:
    """Where each unknown sits in the global vector.

    Attributes
    ----------
    n_points, moments : the points and the names of their moments (``f``, ``fx``, ...)
    n_iface, iface_fields : interface nodes and what they carry (``T``, ``q``, ``tau1``...)
    n_wall : wall normal derivatives that are unknowns (0: the walls carry data only)
    """

    n_points: int
    moments: tuple[str, ...]
    n_iface: int
    iface_fields: tuple[str, ...]
    n_wall: int = 0

    @property
    def iface_start(self) -> int:
        """Index of the first interface unknown."""
        return self.n_points * len(self.moments)

    @property
    def wall_start(self) -> int:
        """Index of the first wall unknown."""
        return self.iface_start + self.n_iface * len(self.iface_fields)

    @property
    def size(self) -> int:
        """Number of unknowns."""
        return self.wall_start + self.n_wall

    def point(self, moment: str, ids) -> np.ndarray:
        """Indices of the moment ``moment`` of the points ``ids``."""
        return self.moments.index(moment) * self.n_points + np.asarray(ids)

    def iface(self, field: str, ids) -> np.ndarray:
        """Indices of the field ``field`` of the interface nodes ``ids``."""
        return self.iface_start + self.iface_fields.index(field) * self.n_iface + np.asarray(ids)

    def points_of(self, ids) -> np.ndarray:
        """Every moment of the points ``ids``, moment-major."""
        return np.concatenate([self.point(m, ids) for m in self.moments])


@dataclass(frozen=True)
class Pairs:
    """(anchor, node) pairs: the stencil, the node id, the material the stencil is fitted
    for, the offset ``x_node − x_anchor``, the weight, and whether the data are hard."""

    anchor: np.ndarray
    node: np.ndarray
    side: np.ndarray
    offset: np.ndarray
    weight: np.ndarray
    hard: bool


def _gamma_index(gammas: np.ndarray, g) -> int:
    return int(np.flatnonzero((gammas == np.asarray(g)).all(axis=1))[0])


@dataclass(frozen=True)
class NodeSet:
    """All nodes of one problem: points, interface nodes, wall nodes, with their materials.

    ``kappa`` is the conductivity of each material (``(κ_0, κ_1)``); node ids run over
    ``[points, interface nodes, wall nodes]``; ``hidden`` marks points that are no one's datum.
    """

    points: np.ndarray
    material: np.ndarray
    iface: InterfaceNodes
    walls: WallNodes
    kappa: tuple[float, float]
    layout: Layout
    hidden: np.ndarray | None = None

    @property
    def positions(self) -> np.ndarray:
        """(n_nodes, d) positions of all nodes, by node id."""
        return np.concatenate([self.points, self.iface.points, self.walls.points])

    @property
    def kinds(self) -> np.ndarray:
        """(n_nodes,) POINT, IFACE or WALL by node id."""
        return np.repeat(np.array([POINT, IFACE, WALL]), [len(self.points), len(self.iface), len(self.walls)])

    @property
    def node_material(self) -> np.ndarray:
        """(n_nodes,) the material each node shows (BOTH for interface nodes, HIDDEN for hidden points)."""
        mat = np.asarray(self.material, dtype=np.int64).copy()
        if self.hidden is not None:
            mat[self.hidden] = HIDDEN
        return np.concatenate([mat, np.full(len(self.iface), BOTH), np.asarray(self.walls.material, np.int64)])

    def functionals(self, pairs: Pairs) -> Functionals:
        """One entry per functional of each pair's node, for the pair's stencil seen from
        the pair's material (the interface's normal derivative is ``q/κ_side``)."""
        kinds = self.kinds[pairs.node]
        parts = []
        for kind, emit in ((POINT, self._point_functionals), (IFACE, self._iface_functionals),
                           (WALL, self._wall_functionals)):
            sel = np.flatnonzero(kinds == kind)
            if len(sel):
                parts += emit(pairs, sel)
        return Functionals.concat(parts)

    # ------------------------------------------------------------------ one kind at a time
    @staticmethod
    def _entries(pairs: Pairs, sel, gamma, order: int, expr) -> Functionals:
        """Entries for the pairs ``sel`` with functional ``gamma`` of order ``order`` and
        the expression ``(unknown, coefficient, constant)``."""
        idx, coef, const = expr
        E = len(sel)
        return Functionals(anchor=pairs.anchor[sel], offset=pairs.offset[sel], gamma=gamma, order=np.full(E, order),
                           weight=pairs.weight[sel], hard=np.full(E, bool(pairs.hard)),
                           idx=np.asarray(idx, dtype=np.int64), coef=np.asarray(coef, float),
                           const=np.asarray(const, float), node=pairs.node[sel].astype(np.int64))

    def _directional(self, dirs):
        """γ-coefficients of the directional derivatives along ``dirs`` (E, d)."""
        dim = dirs.shape[1]
        gammas = GAMMAS(dim)
        gam = np.zeros((len(dirs), len(gammas)))
        for k in range(dim):
            gam[:, _gamma_index(gammas, np.eye(dim, dtype=int)[k])] = dirs[:, k]
        return gam

    def _point_functionals(self, pairs: Pairs, sel):
        dim = self.points.shape[1]
        gammas = GAMMAS(dim)
        ids = pairs.node[sel]
        E = len(sel)
        out = []
        for name in self.layout.moments:
            g = [name[1:].count("xyz"[k]) for k in range(dim)]
            gam = np.zeros((E, len(gammas)))
            gam[:, _gamma_index(gammas, g)] = 1.0
            out.append(self._entries(pairs, sel, gam, sum(g), (self.layout.point(name, ids), np.ones(E), np.zeros(E))))
        return out

    def _iface_functionals(self, pairs: Pairs, sel):
        fields = self.layout.iface_fields
        if not fields:                               # interface nodes that carry nothing
            return []
        dim = self.points.shape[1]
        ids = pairs.node[sel] - len(self.points)
        E = len(sel)
        val = np.zeros((E, len(GAMMAS(dim))))
        val[:, 0] = 1.0
        lay = self.layout
        out = [self._entries(pairs, sel, val, 0, (lay.iface("T", ids), np.ones(E), np.zeros(E)))]
        if "q" in fields:
            kap = np.asarray(self.kappa)[pairs.side[sel]]
            out.append(self._entries(pairs, sel, self._directional(self.iface.normals[ids]), 1,
                                     (lay.iface("q", ids), 1.0 / kap, np.zeros(E))))
        for j, name in enumerate(f for f in fields if f.startswith("tau")):
            out.append(self._entries(pairs, sel, self._directional(self.iface.tangents[ids, j]), 1,
                                     (lay.iface(name, ids), np.ones(E), np.zeros(E))))
        return out

    def _wall_functionals(self, pairs: Pairs, sel):
        dim = self.points.shape[1]
        w = self.walls
        ids = pairs.node[sel] - len(self.points) - len(self.iface)
        E = len(sel)
        val = np.zeros((E, len(GAMMAS(dim))))
        val[:, 0] = 1.0
        out = [self._entries(pairs, sel, val, 0, (np.full(E, -1), np.zeros(E), w.value[ids]))]
        if len(self.layout.moments) == 1:          # value-only methods see the wall values only
            return out
        for k in range(dim):                        # the known gradient components, axis by axis
            known = (np.abs(w.normals[ids, k]) < 0.5) | w.known_normal[ids]
            if not known.any():
                continue
            part = np.flatnonzero(known)
            e = np.zeros((len(part), dim))
            e[:, k] = 1.0
            out.append(self._entries(pairs, sel[part], self._directional(e), 1,
                                     (np.full(len(part), -1), np.zeros(len(part)), w.gradient[ids[part], k])))
        if self.layout.n_wall:                     # the normal derivative, an unknown
            slot = self.wall_unknowns()[ids]
            part = np.flatnonzero(slot >= 0)
            out.append(self._entries(pairs, sel[part], self._directional(w.normals[ids[part]]), 1,
                                     (self.layout.wall_start + slot[part], np.ones(len(part)), np.zeros(len(part)))))
        return out

    def wall_unknowns(self) -> np.ndarray:
        """(W,) the slot of each wall node's normal derivative in the wall block (−1: known,
        or no wall block); the nodes whose gradient is not all known, in order."""
        free = ~np.asarray(self.walls.known_normal, bool)
        if not self.layout.n_wall:
            return np.full(len(free), -1)
        if self.layout.n_wall != int(free.sum()):
            raise ValueError(f"the layout has {self.layout.n_wall} wall unknowns but {int(free.sum())} wall nodes "
                             "have an unknown normal derivative")
        return np.where(free, np.cumsum(free) - 1, -1)
