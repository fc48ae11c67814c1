"""Classic SPH conduction: Brookshaw's Laplacian with a pairwise conductivity.

With particle volumes ``V = dx²``, kernel ``W`` of smoothing length ``h`` (support ``2h``)
and ``F_ij = −W'(r_ij)/r_ij > 0`` (so ``x_ji·∇_i W_ij / r² = F_ij``, eq 36):

    (∇·κ∇T)_i ≈ 2 Σ_j V κ_ij (T_j − T_i) F_ij,

with ``κ_ij = 2κ_iκ_j/(κ_i + κ_j)`` (``harmonic``; Cleary & Monaghan 1999 write
``4κ_iκ_j/(κ_i + κ_j)`` inside a sum without the factor 2) or ``(κ_i + κ_j)/2`` (``none``),
``κ_i`` the conductivity at the particle. Walls: mirror particles across the walls (and
through the corners); the image of ``j`` carries ``2 g(x_f) − T_j`` with ``x_f`` the midpoint
of ``j`` and its image (the foot on the wall, or the corner), the odd reflection about the
wall data, exact for a linear field. On the lattice the sum is exact for a linear field;
on irregular points it is not even that (eq 36 is of order 0 there; docs/method.md).

The heat through the top wall is the exchange with the images across it: ``−Σ_i V`` times
the terms of the sum whose segment from ``x_i`` to the image crosses ``z = 1`` in ``[0, 1]``.
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from ..interface.means import arithmetic_mean, harmonic_mean
from ..neighbors import find_neighbors
from ..operator import FitError
from ..walls import Box
from ..weights import kernel as get_kernel
from .exact import WallData
from .options import MaterialPair, SteadyOptions
from .registry import register_solver
from .steady import SteadyResult, solve_system

__all__ = ["solve_sph", "sph_system"]


def _crosses_top(xi, xj_img) -> np.ndarray:
    """Whether the segment from ``xi`` to the image crosses ``z = 1`` at ``0 ≤ x ≤ 1``."""
    zi, zj = xi[:, 1], xj_img[:, 1]
    up = (zi < 1.0) & (zj > 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (1.0 - zi) / (zj - zi)
    x = xi[:, 0] + s * (xj_img[:, 0] - xi[:, 0])
    return up & (x >= 0.0) & (x <= 1.0)


def sph_system(points, kappa, walls: WallData, h: float, kernel: str, mean):
    """``A T + c = 0`` of the SPH conduction sums (module docstring) and the top-wall heat
    as ``heat(T)``."""
    N = len(points)
    V = 1.0 / N
    K = get_kernel(kernel)
    nb = find_neighbors(points, radius=K.support * h, box=Box.unit(2), mirror=True)
    counts = nb.counts()
    if np.any(counts == 0):
        i = int(np.flatnonzero(counts == 0)[0])
        raise FitError(f"SPH: particle {i} at {points[i].tolist()} has no neighbour within 2h = {K.support * h:.4g}")
    rows, cols, off = nb.rows(), nb.indices, nb.offsets
    r = np.linalg.norm(off, axis=1)
    F = -K.dr(r, h, 2) / r
    w = 2.0 * V * mean(kappa[rows], kappa[cols]) * F
    image = nb.flips != 0
    sign = np.where(image, -1.0, 1.0)
    xi = points[rows]
    x_img = xi + off
    foot = 0.5 * (points[cols] + x_img)
    g = np.zeros(len(rows))
    if image.any():
        g[image] = np.asarray(walls.value(foot[image]), dtype=float)
        if not np.all(np.isfinite(g)):
            raise ValueError("the wall data are not finite at every mirror foot")
    A = sp.csr_matrix((w * sign, (rows, cols)), shape=(N, N)) - sp.diags(np.bincount(rows, weights=w, minlength=N))
    c = np.bincount(rows, weights=w * 2.0 * g * image, minlength=N)
    top = _crosses_top(xi, x_img) & image

    def heat(T):
        """The heat leaving through the top wall for the temperatures ``T``."""
        Tj = np.where(image, 2.0 * g - T[cols], T[cols])
        return float(-V * np.sum((w * (Tj - T[rows]))[top]))

    return A.tocsr(), c, heat, counts


@register_solver("sph", ("harmonic", "none"), h=1.3)
def solve_sph(points, material: MaterialPair, walls: WallData, dx: float, interface: str,
              options: SteadyOptions) -> SteadyResult:
    """Classic SPH conduction (module docstring), smoothing length ``h·dx``."""
    t0 = time.perf_counter()
    kappa = material.conductivity(material.sample(points))
    A, c, heat, counts = sph_system(points, kappa, walls, options.h * dx, options.kernel,
                                    harmonic_mean if interface == "harmonic" else arithmetic_mean)
    build = time.perf_counter() - t0
    T, info = solve_system(A, -c, conditioning=options.conditioning)
    diag = {"n_unknowns": len(points), "cond1": info.get("cond1", np.nan), "min_neighbors": int(counts.min())}
    return SteadyResult("sph", interface, points, T, heat(T), A, -c, len(points),
                        {"build": build, "solve": info["solve"]}, diag)
