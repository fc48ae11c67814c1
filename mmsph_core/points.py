"""Point sets: regular lattices and jittered clouds in the unit box.

Conventions (used by every part of mmx):

* The box is ``[lo, hi]^d`` (default the unit box).
* A lattice of ``n`` points per side is *cell-centred*: ``x_i = lo + (i + 1/2) dx`` with
  ``dx = (hi - lo) / n``, so walls sit half a spacing outside the outermost points and
  mirror images across a wall never coincide with a real point.
* Points are ordered C-style over the axis indices with axis 0 slowest:
  ``index = i0 * n**(d-1) + i1 * n**(d-2) + ...``.
"""
from __future__ import annotations

import numpy as np

__all__ = ["lattice", "jitter", "spacing"]


def spacing(n: int, lo: float = 0.0, hi: float = 1.0) -> float:
    """Lattice spacing ``dx = (hi - lo) / n`` of a cell-centred lattice of n points per side."""
    if n < 1:
        raise ValueError(f"n must be >= 1 points per side, got {n}")
    return (hi - lo) / n


def lattice(n: int, dim: int = 2, lo: float = 0.0, hi: float = 1.0) -> np.ndarray:
    """Cell-centred lattice ``x_i = lo + (i + 1/2) dx`` of ``n**dim`` points, shape (N, dim)."""
    if dim not in (1, 2, 3):
        raise ValueError(f"dim must be 1, 2 or 3, got {dim}")
    dx = spacing(n, lo, hi)
    axis = lo + (np.arange(n) + 0.5) * dx
    grids = np.meshgrid(*([axis] * dim), indexing="ij")
    return np.stack([g.ravel() for g in grids], axis=1)


def jitter(points: np.ndarray, noise: float, dx: float, rng: np.random.Generator,
           lo: float = 0.0, hi: float = 1.0) -> np.ndarray:
    """Perturb each coordinate by an independent uniform value in ``[-noise dx, noise dx]``.

    ``noise`` is the jitter amplitude as a fraction of the spacing (paper section 5 leaves
    it open). Points are kept strictly inside the box: a coordinate that would cross a wall
    is reflected back across it, so the cloud stays in ``(lo, hi)^d``.
    """
    if not np.isfinite(noise) or noise < 0:
        raise ValueError(f"noise must be a finite fraction >= 0 of the spacing, got {noise}")
    pts = np.asarray(points, dtype=float)
    out = pts + rng.uniform(-noise * dx, noise * dx, size=pts.shape)
    out = np.where(out < lo, 2 * lo - out, out)
    out = np.where(out > hi, 2 * hi - out, out)
    return out


POINT_SETS = ("jitter", "clustered", "anisotropic", "hole", "lines", "duplicates")


def point_set(kind: str, n: int, noise: float, rng: np.random.Generator) -> np.ndarray:
    """Stress point sets in the unit square (2-D), about n² points, each jittered by ``noise``.

    ``jitter``       the cell-centred lattice (:func:`lattice`), jittered;
    ``clustered``    the lattice mapped by ``x -> x - 0.45 sin(2πx)/(2π)`` per axis: the
                     density varies by a factor (1 + 0.45)/(1 − 0.45) ≈ 2.6 per axis;
    ``anisotropic``  ``2n × n/2`` points: spacing 4:1 between the axes;
    ``hole``         the lattice without the points inside the disc ``|x − c| < 0.2``;
    ``lines``        points on horizontal lines 3 spacings apart, spaced dx along them:
                     near-collinear neighbourhoods for radii below 3 dx;
    ``duplicates``   the lattice plus an exact copy of every 10th point.
    """
    if kind not in POINT_SETS:
        raise ValueError(f"unknown point set {kind!r}; allowed: {POINT_SETS}")
    if n < 2:
        raise ValueError(f"n must be >= 2 points per side, got {n}")
    dx = 1.0 / n
    if kind == "anisotropic":
        nx, ny = 2 * n, max(n // 2, 1)
        gx = (np.arange(nx) + 0.5) / nx
        gy = (np.arange(ny) + 0.5) / ny
        X, Y = np.meshgrid(gx, gy, indexing="ij")
        pts = np.c_[X.ravel(), Y.ravel()]
        spacing_xy = np.array([1.0 / nx, 1.0 / ny])
        out = pts + rng.uniform(-noise, noise, size=pts.shape) * spacing_xy
        return np.clip(out, 1e-12, 1 - 1e-12)
    if kind == "lines":
        ny = max(n // 3, 1)
        gx = (np.arange(n) + 0.5) / n
        gy = (np.arange(ny) + 0.5) / ny
        X, Y = np.meshgrid(gx, gy, indexing="ij")
        pts = np.c_[X.ravel(), Y.ravel()]
        return jitter(pts, noise, dx, rng)
    pts = jitter(lattice(n, 2), noise, dx, rng)
    if kind == "clustered":
        pts = pts - 0.45 * np.sin(2 * np.pi * pts) / (2 * np.pi)
    elif kind == "hole":
        pts = pts[np.linalg.norm(pts - 0.5, axis=1) >= 0.2]
    elif kind == "duplicates":
        pts = np.concatenate([pts, pts[::10]])
    return pts
