"""Neighbour search with ``scipy.spatial.cKDTree`` and mirror images across box walls.

Neighbour lists are flat and CSR-like: the neighbours of target ``i`` are entries
``indptr[i]:indptr[i+1]`` of ``indices`` (the real source index), ``offsets``
(``x_j − x_i`` of the *image* actually used) and ``flips`` (which walls the image was
reflected across; 0 for the real point).

Mirror images make symmetric boundary conditions: a source closer than the search radius
to a wall of the box is reflected across it (and across two or three walls near edges and
corners). What value an image carries depends on the field and is decided later, when an
operator is assembled, by a :class:`Parity` per wall.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .walls import WALLS, Box, Parity

from . import threads

__all__ = ["Box", "Parity", "Neighborhood", "KNearest", "find_neighbors", "WALLS", "check_points"]



def check_points(points: np.ndarray, what: str = "points") -> np.ndarray:
    """Validate a point array: 2-D, shape (N, d) with d in 1..3, N ≥ 1, all finite."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim == 1:
        pts = pts[:, None]
    if pts.ndim != 2 or pts.shape[1] not in (1, 2, 3):
        raise ValueError(f"{what} must have shape (N, d) with d = 1, 2 or 3, got {pts.shape}")
    if pts.shape[0] == 0:
        raise ValueError(f"{what} is empty: at least one point is needed")
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        count = int(bad.sum())
        raise ValueError(f"{what} has {count} point{'s' if count > 1 else ''} with a non-finite coordinate; "
                         f"first is point {first}: {pts[first]}")
    return pts


def flip_axes(flips: np.ndarray, dim: int) -> np.ndarray:
    """Boolean (…, dim): whether the image was reflected across a wall normal to axis k."""
    flips = np.asarray(flips)
    return np.stack([((flips >> (2 * k)) & 3) != 0 for k in range(dim)], axis=-1)


@dataclass(frozen=True)
class Neighborhood:
    """Flat (CSR-style) neighbour lists.

    Attributes
    ----------
    indptr : (n_targets + 1,) int64
    indices : (nnz,) int64, real source index of each neighbour
    offsets : (nnz, d) float, ``x_j − x_i`` for the image used
    flips : (nnz,) int8 bit mask of walls reflected across (bit 2k: lower wall of axis k,
        bit 2k + 1: upper wall); 0 for real points
    radius : (n_targets,) search radius of each target
    n_sources : int
    """

    indptr: np.ndarray
    indices: np.ndarray
    offsets: np.ndarray
    flips: np.ndarray
    radius: np.ndarray
    n_sources: int

    @property
    def n_targets(self) -> int:
        return len(self.indptr) - 1

    @property
    def dim(self) -> int:
        return self.offsets.shape[1]

    def counts(self) -> np.ndarray:
        return np.diff(self.indptr)

    def rows(self) -> np.ndarray:
        """Target index of each entry."""
        return np.repeat(np.arange(self.n_targets), self.counts())

    def moved(self, points: np.ndarray, box: Box | None = None) -> "Neighborhood":
        """The same lists with offsets recomputed for new positions of the same points.

        Valid for lists built with targets = sources; images are re-reflected across the
        walls their flip masks name. Used with a skin: lists built for ``re + skin`` stay
        complete for radius ``re`` while no point has moved more than ``skin / 2``.
        """
        pts = np.asarray(points, dtype=float)
        img = pts[self.indices].copy()
        if np.any(self.flips):
            if box is None:
                raise ValueError("lists with mirror images need the box to be moved")
            lo, hi = np.asarray(box.lo), np.asarray(box.hi)
            for k in range(self.dim):
                f_lo = (self.flips >> (2 * k)) & 1 == 1
                f_hi = (self.flips >> (2 * k + 1)) & 1 == 1
                img[f_lo, k] = 2 * lo[k] - img[f_lo, k]
                img[f_hi, k] = 2 * hi[k] - img[f_hi, k]
        offsets = img - pts[self.rows()]
        return Neighborhood(self.indptr, self.indices, offsets, self.flips, self.radius, self.n_sources)

    def with_radius(self, radius) -> "Neighborhood":
        """The same lists with another support radius (entries beyond it get zero weight)."""
        r = np.broadcast_to(np.asarray(radius, dtype=float), (self.n_targets,)).copy()
        return Neighborhood(self.indptr, self.indices, self.offsets, self.flips, r, self.n_sources)

    def subset(self, targets: np.ndarray) -> "Neighborhood":
        targets = np.asarray(targets)
        starts, stops = self.indptr[targets], self.indptr[targets + 1]
        take = np.concatenate([np.arange(a, b) for a, b in zip(starts, stops)]) if len(targets) else np.zeros(0, int)
        indptr = np.concatenate([[0], np.cumsum(stops - starts)])
        return Neighborhood(indptr, self.indices[take], self.offsets[take], self.flips[take],
                            self.radius[targets], self.n_sources)

    def replace(self, targets: np.ndarray, other: "Neighborhood") -> "Neighborhood":
        """A copy with the lists of ``targets`` replaced by those of ``other`` (same order)."""
        targets = np.asarray(targets)
        counts = self.counts().copy()
        counts[targets] = other.counts()
        indptr = np.concatenate([[0], np.cumsum(counts)])
        n = self.n_targets
        keep = np.ones(n, bool)
        keep[targets] = False
        src_of = np.full(n, -1)
        src_of[targets] = np.arange(len(targets))
        parts_i, parts_o, parts_f = [], [], []
        for t in range(n):
            if keep[t]:
                a, b = self.indptr[t], self.indptr[t + 1]
                parts_i.append(self.indices[a:b]); parts_o.append(self.offsets[a:b]); parts_f.append(self.flips[a:b])
            else:
                s = src_of[t]
                a, b = other.indptr[s], other.indptr[s + 1]
                parts_i.append(other.indices[a:b]); parts_o.append(other.offsets[a:b]); parts_f.append(other.flips[a:b])
        radius = self.radius.copy()
        radius[targets] = other.radius
        return Neighborhood(indptr, np.concatenate(parts_i), np.concatenate(parts_o),
                            np.concatenate(parts_f), radius, self.n_sources)


def _knn_lists(src, tgt, tree, kk, exclude_self, target_ids, spare: int = 2, workers: int | None = None):
    """The lists of the k-nearest query from one parallel ``query`` (no images), or None.

    Same result as the general path (radius 1.0001 × the k-th distance, ties included,
    each list in source order), from a ``kk + spare`` nearest query on ``workers`` threads
    (default: :func:`mmsph_core.threads.workers`) instead of a ball query per target. The
    few targets with more than ``spare`` ties at their radius get a ball query of their
    own; if they are many (a lattice), None: the general path answers.
    """
    n_t, n_src = len(tgt), len(src)
    kq = min(kk + spare, n_src)
    if workers is None:
        workers = threads.workers()
    dist, idx = tree.query(tgt, k=kq, workers=workers)
    dist = dist.reshape(n_t, -1)
    idx = idx.reshape(n_t, -1)
    radius = dist[:, kk - 1] * 1.0001 + 1e-300
    if not (np.all(np.isfinite(radius)) and np.all(radius > 0)):
        return None
    r_in = radius * (1 - 1e-12)
    inside = dist < r_in[:, None]
    over = np.flatnonzero(inside[:, -1]) if kq < n_src else np.zeros(0, np.int64)
    if len(over) > max(16, n_t // 100):
        return None
    tid = np.asarray(target_ids) if exclude_self else None
    if exclude_self:
        inside &= idx != tid[:, None]
    dtype = np.int32 if n_src < 2**31 - 1 else np.int64  # sorting int32 is faster
    cols2d = np.where(inside, idx, n_src).astype(dtype, copy=False)
    cols2d.sort(axis=1)
    counts = inside.sum(axis=1)
    extra = []
    if len(over):
        for i, lst in zip(over, tree.query_ball_point(tgt[over], r_in[over])):
            lst = np.sort(np.asarray(lst, dtype=dtype))
            extra.append(lst[lst != tid[i]] if exclude_self else lst)
        counts[over] = [len(e) for e in extra]
    indptr = np.zeros(n_t + 1, np.int64)
    np.cumsum(counts, out=indptr[1:])
    if not len(over):
        cols = cols2d[cols2d < n_src]  # row-major: each list in source order, rows in target order
    else:
        keep = np.ones(n_t, bool)
        keep[over] = False
        c = counts[keep]
        valid = cols2d < n_src
        valid[over] = False
        cols = np.empty(int(indptr[-1]), dtype)
        dest = np.repeat(indptr[:-1][keep] - (np.cumsum(c) - c), c) + np.arange(int(c.sum()))
        cols[dest] = cols2d[valid]
        for i, e in zip(over, extra):
            cols[indptr[i]:indptr[i + 1]] = e
    offsets = np.take(src, cols, axis=0)
    offsets -= np.repeat(tgt, counts, axis=0)
    return Neighborhood(indptr, cols.astype(np.int64, copy=False), offsets, np.zeros(len(cols), np.int8),
                        radius, n_src)


class KNearest:
    """The k-nearest lists of any subset of targets, on demand (one tree, built once).

    ``lists(ids)`` is the :class:`Neighborhood` of targets ``ids`` (in that order), the same
    lists as ``find_neighbors(sources, targets, k=k).subset(ids)`` without the mirror: a
    fit can then search chunk by chunk on its worker threads and never hold the lists,
    offsets and distances of all targets at once (at 10⁵ points ~150 MB of fresh memory,
    whose first touch alone costs up to 0.2 s). Thread-safe: ``cKDTree.query`` only reads.

    Parameters
    ----------
    sources : (N, d) source points
    targets : (M, d) target points; default the sources (each target then excludes itself)
    k : neighbours per target
    """

    def __init__(self, sources: np.ndarray, targets: np.ndarray | None = None, k: int = 1):
        self.sources = check_points(sources, "sources")
        self.exclude_self = targets is None
        self.targets = self.sources if targets is None else check_points(targets, "targets")
        if self.targets.shape[1] != self.sources.shape[1]:
            raise ValueError(f"targets are {self.targets.shape[1]}-D but sources are {self.sources.shape[1]}-D")
        if int(k) != k or k < 1:
            raise ValueError(f"k must be an integer >= 1, got {k!r}")
        self.k = int(k)
        self.kk = min(self.k + (1 if self.exclude_self else 0), len(self.sources))
        self.tree = cKDTree(self.sources)

    @property
    def n_targets(self) -> int:
        return len(self.targets)

    @property
    def n_sources(self) -> int:
        return len(self.sources)

    @property
    def dim(self) -> int:
        return self.sources.shape[1]

    def lists(self, ids: np.ndarray) -> Neighborhood:
        ids = np.asarray(ids, dtype=np.int64)
        tid = ids if self.exclude_self else None
        nb = _knn_lists(self.sources, self.targets[ids], self.tree, self.kk, self.exclude_self, tid, workers=1)
        if nb is None:  # many ties (a lattice): the general path, a ball query per target
            nb = find_neighbors(self.sources, self.targets[ids], k=self.k, exclude_self=self.exclude_self,
                                target_ids=tid)
        return nb

    subset = lists  # the interface of Neighborhood.subset


def find_neighbors(sources: np.ndarray, targets: np.ndarray | None = None, radius=None,
                   k: int | None = None, box: Box | None = None, mirror: bool = False,
                   exclude_self: bool | None = None, target_ids: np.ndarray | None = None) -> Neighborhood:
    """Neighbours of each target within ``radius`` (or its ``k`` nearest), as flat lists.

    Parameters
    ----------
    sources : (N, d) source points
    targets : (M, d) target points; default the sources themselves
    radius : float or (M,) array, search radius ``re`` of each target (``|x_j − x_i| < re``)
    k : int, instead of a radius: the k nearest sources (the radius of each target is then
        1.0001 × its k-th distance, so weights ``w(r/re)`` of all k stay positive)
    box : the domain; with ``mirror=True`` images of sources across its walls are neighbours too
    exclude_self : drop the target itself from its list (default: True when targets are the sources)
    target_ids : (M,) source index of each target, when targets are a subset of the sources and
        ``exclude_self`` is True (used to refit a few points with a larger radius)

    Returns
    -------
    Neighborhood
    """
    src = check_points(sources, "sources")
    same = targets is None
    tgt = src if same else check_points(targets, "targets")
    if tgt.shape[1] != src.shape[1]:
        raise ValueError(f"targets are {tgt.shape[1]}-D but sources are {src.shape[1]}-D")
    if exclude_self is None:
        exclude_self = same
    if same:
        target_ids = np.arange(len(src))
    elif exclude_self:
        if target_ids is None or len(target_ids) != len(tgt):
            raise ValueError("exclude_self with explicit targets needs target_ids (one source index per target)")
        target_ids = np.asarray(target_ids)
    if mirror:
        _check_inside(box, src, tgt)
    if (radius is None) == (k is None):
        raise ValueError("give exactly one of radius or k")
    if k is not None:
        if k < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        tree0 = cKDTree(src)
        kk = min(k + (1 if exclude_self else 0), len(src))
        if kk < 1:
            raise ValueError("not enough sources for a k-nearest query")
        if not mirror:
            nb = _knn_lists(src, tgt, tree0, kk, exclude_self, target_ids)
            if nb is not None:
                return nb
        dist, _ = tree0.query(tgt, k=kk)
        dist = np.atleast_2d(dist.reshape(len(tgt), -1))
        radius = dist[:, -1] * 1.0001 + 1e-300
    radius = np.broadcast_to(np.asarray(radius, dtype=float), (len(tgt),)).copy()
    if not np.all(np.isfinite(radius)) or np.any(radius <= 0):
        raise ValueError("radius must be finite and > 0 for every target")
    ext = _Extended.of(src, box if mirror else None, float(radius.max()))
    rows, cols, self_free = _pairs(tgt, ext, radius, same)
    if exclude_self and not self_free:
        src_of = cols if ext.idx is None else ext.idx[cols]
        is_self = src_of == target_ids[rows]
        if ext.flip is not None:
            is_self &= ext.flip[cols] == 0
        keep = ~is_self
        rows, cols = rows[keep], cols[keep]
    return _lists(tgt, ext, rows, cols, radius, len(src))


def _check_inside(box: Box | None, src: np.ndarray, tgt: np.ndarray) -> None:
    """Mirror images need a box of the points' dimension with every point inside it (an
    image of a point outside the box lands inside it: the lists would be garbage)."""
    if box is None:
        raise ValueError("mirror=True needs a box")
    dim = src.shape[1]
    if box.dim != dim:
        raise ValueError(f"the box is {box.dim}-D but the points are {dim}-D")
    span = float(np.max(np.asarray(box.hi) - np.asarray(box.lo)))
    for what, p in (("sources", src), ("targets", tgt)):
        out = ~box.contains(p, tol=1e-12 * span)
        if out.any():
            i = int(np.flatnonzero(out)[0])
            raise ValueError(f"{int(out.sum())} {what} lie outside the box {list(box.lo)}..{list(box.hi)} "
                             f"(mirror images need every point inside); first: point {i} at {p[i].tolist()}")


@dataclass(frozen=True)
class _Extended:
    """The sources and their mirror images within ``reach`` of the walls: positions, the
    real source of each (None: no images) and its flip mask."""

    pos: np.ndarray
    n_real: int
    idx: np.ndarray | None = None
    flip: np.ndarray | None = None

    @classmethod
    def of(cls, src: np.ndarray, box: Box | None, reach: float) -> "_Extended":
        if box is None:
            return cls(src, len(src))
        ipos, iidx, iflip = box.images(src, reach)
        return cls(np.concatenate([src, ipos]), len(src), np.concatenate([np.arange(len(src)), iidx]),
                   np.concatenate([np.zeros(len(src), np.int8), iflip]))


def _pairs(tgt: np.ndarray, ext: _Extended, radius: np.ndarray, same: bool):
    """``(rows, cols, self_free)``: every (target, extended source) pair closer than the
    target's radius, sorted by target then source; ``self_free`` when no pair can be a
    target with itself."""
    n_t, n_ext = len(tgt), len(ext.pos)
    if not (np.all(radius == radius[0]) and (same or 4 * n_t >= n_ext)):
        tree = cKDTree(ext.pos)
        lists = tree.query_ball_point(tgt, radius * (1 - 1e-12))
        counts = np.fromiter((len(l) for l in lists), dtype=np.int64, count=n_t)
        rows = np.repeat(np.arange(n_t), counts)
        cols = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.int64, count=int(counts.sum()))
        return rows, cols, False
    # one radius and many targets: all pairs within it (fast, in C), then oriented from
    # target to neighbour (a few targets, e.g. refits of enlarged points, query a tree instead)
    r0 = radius[0] * (1 - 1e-12)
    if same:
        pairs = cKDTree(ext.pos).query_pairs(r0, output_type="ndarray")
        a, b = pairs[:, 0], pairs[:, 1]
        n_real = ext.n_real
        # a < b always; real-real pairs go both ways, real-image pairs from the real point
        if n_ext == n_real:
            key = np.concatenate([a * n_ext + b, b * n_ext + a])
        else:
            rr = b < n_real
            ri = (a < n_real) & ~rr
            key = np.concatenate([a[rr] * n_ext + b[rr], b[rr] * n_ext + a[rr], a[ri] * n_ext + b[ri]])
        del pairs, a, b
    else:
        # target-source pairs only, from two trees (one tree of both would also list every
        # pair of targets: on a fine lattice of targets, most of the pairs)
        pairs = cKDTree(tgt).sparse_distance_matrix(cKDTree(ext.pos), r0, output_type="ndarray")
        key = pairs["i"] * n_ext + pairs["j"]
        del pairs
    # one sort of (target, source) keys groups the lists by target, each in source order
    # (deterministic whatever order the tree reports the pairs in)
    key.sort()
    rows = key // n_ext
    cols = key - rows * n_ext
    # query_pairs never pairs a point with itself; an image is not the point
    return rows, cols, same


def _lists(tgt: np.ndarray, ext: _Extended, rows, cols, radius, n_src: int) -> Neighborhood:
    """The flat lists of the pairs ``(rows, cols)`` (sorted by row)."""
    n_t = len(tgt)
    counts = np.bincount(rows, minlength=n_t)
    # rows are sorted: the target of every entry is a repeat of the targets
    offsets = np.take(ext.pos, cols, axis=0)
    offsets -= np.repeat(tgt, counts, axis=0)
    indptr = np.zeros(n_t + 1, np.int64)
    np.cumsum(counts, out=indptr[1:])
    if ext.idx is None:
        indices = cols.astype(np.int64, copy=False)
        flips = np.zeros(len(cols), np.int8)
    else:
        indices = ext.idx[cols].astype(np.int64, copy=False)
        flips = ext.flip[cols]
    return Neighborhood(indptr, indices, offsets, flips, radius, n_src)
