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
