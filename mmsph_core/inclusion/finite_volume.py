"""The grid baseline: cell-centred finite volumes with marker-in-cell conductivities.

Cells ``[i dx, (i+1) dx] × [j dx, (j+1) dx]`` with the unknown ``T_ij`` at the centre (the
lattice of :func:`mmsph_core.points.lattice`). The balance of a cell,

    Σ_faces κ_f (T_nb − T_ij) = 0                                   (interior faces)
    + 2 κ_c (g_f − T_ij)                                            (a wall face, g at its centre)

is second order for smooth κ. Treatments of the conductivity:

* ``harmonic`` (the geodynamics standard): the cell conductivity is the harmonic mean over
  ``m × m`` markers at the sub-cell centres, each of the material given by the sign of the
  level function there, ``κ_c = m² / Σ 1/κ(marker)``; a face has the harmonic mean of its
  two cells, ``κ_f = 2 κ_a κ_b / (κ_a + κ_b)``. Exact on a piecewise-linear field across
  an interface on a cell face (normal to an axis), where the face flux is continuous;
* ``none``: the conductivity at the cell centre, faces the arithmetic mean of their cells.

Both are first order across a curved interface (the measured table in the report).
The heat through the top wall is ``Σ_top 2 κ_c (T_ij − g_f)`` (the wall-face fluxes).
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from ..interface.means import arithmetic_mean, harmonic_mean, marker_conductivity
from .exact import WallData
from .options import MaterialPair, SteadyOptions
from .registry import register_solver
from .steady import SteadyResult, solve_system

__all__ = ["solve_fd", "cell_conductivity", "fv_system"]


def cell_conductivity(material: MaterialPair, n: int, interface: str, markers: int) -> np.ndarray:
    """(n, n) conductivity of the cells (``harmonic``: markers; ``none``: the centre)."""
    dx = 1.0 / n
    if interface == "harmonic":
        return marker_conductivity(material, n, markers)
    ax = (np.arange(n) + 0.5) * dx
    X, Z = np.meshgrid(ax, ax, indexing="ij")
    return material.conductivity(material.sample(np.c_[X.ravel(), Z.ravel()])).reshape(n, n)


def _walls(walls: WallData, n: int):
    """Wall-face centres and values of the four walls, as (index slice into the (n, n) cells, g)."""
    ax = (np.arange(n) + 0.5) / n
    faces = (((0, slice(None)), np.c_[np.zeros(n), ax]), ((n - 1, slice(None)), np.c_[np.ones(n), ax]),
             ((slice(None), 0), np.c_[ax, np.zeros(n)]), ((slice(None), n - 1), np.c_[ax, np.ones(n)]))
    out = []
    for where, pts in faces:
        g = np.asarray(walls.value(pts), dtype=float)
        if g.shape != (n,) or not np.all(np.isfinite(g)):
            raise ValueError("the wall data must give a finite value at every wall-face centre")
        out.append((where, g))
    return out


def fv_system(kc: np.ndarray, walls: WallData, mean, insulated=()) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
    """The cell balances ``A T + c = 0`` for cell conductivities ``kc`` (n, n) and the face
    mean ``mean``; also the wall-face coefficients of the top wall (for the heat). The walls
    in ``insulated`` (0: x = 0, 1: x = 1, 2: z = 0, 3: z = 1) pass no heat; the others hold
    the wall data."""
    n = kc.shape[0]
    idx = np.arange(n * n).reshape(n, n)
    diag = np.zeros((n, n))
    rows, cols, vals = [], [], []
    for a, b, kf in ((idx[:-1, :], idx[1:, :], mean(kc[:-1, :], kc[1:, :])),
                     (idx[:, :-1], idx[:, 1:], mean(kc[:, :-1], kc[:, 1:]))):
        rows += [a.ravel(), b.ravel()]
        cols += [b.ravel(), a.ravel()]
        vals += [kf.ravel(), kf.ravel()]
    diag[:-1, :] += mean(kc[:-1, :], kc[1:, :])
    diag[1:, :] += mean(kc[:-1, :], kc[1:, :])
    diag[:, :-1] += mean(kc[:, :-1], kc[:, 1:])
    diag[:, 1:] += mean(kc[:, :-1], kc[:, 1:])
    c = np.zeros((n, n))
    top = None
    for k, (where, g) in enumerate(_walls(walls, n)):
        if k in insulated:
            continue
        kw = 2.0 * kc[where]
        diag[where] += kw
        c[where] += kw * g
        top = (kw, g)                        # the last wall is z = 1
    A = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n * n, n * n))
    A = (A - sp.diags(diag.ravel())).tocsr()
    return A, c.ravel(), np.stack(top)


@register_solver("fd", ("harmonic", "none"), lattice=True)
def solve_fd(points, material: MaterialPair, walls: WallData, dx: float, interface: str,
             options: SteadyOptions) -> SteadyResult:
    """The finite-volume baseline on the lattice (module docstring)."""
    n = int(round(1.0 / dx))
    t0 = time.perf_counter()
    kc = cell_conductivity(material, n, interface, options.markers)
    A, c, (kw, g) = fv_system(kc, walls, harmonic_mean if interface == "harmonic" else arithmetic_mean)
    build = time.perf_counter() - t0
    T, info = solve_system(A, -c, conditioning=options.conditioning)
    heat = float(np.sum(kw * (T.reshape(n, n)[:, n - 1] - g)))
    diag = {"n_unknowns": n * n, "cond1": info.get("cond1", np.nan), "kappa_min": float(kc.min()),
            "kappa_max": float(kc.max())}
    return SteadyResult("fd", interface, points, T, heat, A, -c, n * n, {"build": build, "solve": info["solve"]},
                        diag)
