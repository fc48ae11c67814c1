"""fd with the material as an advected level function: the grid's own way of carrying two
materials of different conductivity, beside marker-in-cell (:mod:`.markers`).

T lives on the cell-centred grid as in marker-in-cell, and the diffusion is the same
finite-volume balance (:func:`mmsph_core.inclusion.finite_volume.fv_system`: harmonic
face means, T on the plates, no flux through the side walls). What differs is where the
material comes from:

* the material's smooth level function (:meth:`~.materials.Material.level_moments`,
  negative inside) is advected on the grid by the method's own operators, pure advection
  with one-sided closures at the walls (:mod:`.transport`). The velocity has a fixed shape
  times ``a(t)``, so in the pseudo-time ``s(t) = ∫₀ᵗ a`` (:meth:`~.flow.Flow.pseudo_time`)
  the semi-discrete transport ``dφ/ds = A φ + c`` is autonomous: it is integrated by
  classic RK4 on the fixed pseudo-time grid ``s_k = k δ``, ``δ = dx / (2U)``, and a
  partial step from the grid point below. φ(t) then depends on t alone, not on the steps
  that asked for it, and returns exactly to its start where s does (t = P);
* the method's interpolant of φ, the tensor product of 1-D cubic Lagrange interpolants
  on the 4 nearest nodes (as centred as the walls allow; fd's 4th order), is sampled at
  ``m × m`` sub-cell centres of each cell, and the cell's conductivity is the harmonic mean
  over its samples (κ = k where φ < 0): marker-in-cell's rule, with samples fixed in the
  cell and classified by the level function instead of markers carried by the flow;
* the material at a grid point is the sign of φ there; at other points the sign of the
  interpolant.
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from ..points import lattice
from .flow import Flow
from .markers import MarkerModel
from .materials import Material
from .rhs import rhs_targets, semi_discrete

__all__ = ["cubic_interpolation", "LevelCells", "LevelGridModel"]


def _lagrange_weights(x0: np.ndarray, nodes: np.ndarray) -> np.ndarray:
    """The (M, s) weights of the Lagrange interpolants on ``nodes`` (M, s) at ``x0`` (M,):
    :func:`~mmsph_core.grid.fd.fd_weights` with ``m = 0`` for many points at once, the
    same recurrence in the same order (so bit for bit the same weights)."""
    M, s = nodes.shape
    C = np.zeros((M, s))
    C[:, 0] = 1.0
    prod_old, d_old = 1.0, nodes[:, 0] - x0
    for i in range(1, s):
        prod_new, d_new = 1.0, nodes[:, i] - x0
        for j in range(i):
            diff = nodes[:, i] - nodes[:, j]
            prod_new = prod_new * diff
            if j == i - 1:
                C[:, i] = -prod_old * d_old * C[:, i - 1] / prod_new
            C[:, j] = d_new * C[:, j] / diff
        prod_old, d_old = prod_new, d_new
    return C


def _cubic_stencils(n: int, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(first node (M,), weights (M, 4))`` of the 1-D cubic interpolant at ``x``."""
    if n < 4:
        raise ValueError(f"a cubic interpolant needs at least 4 nodes per side, got {n}")
    xi = np.asarray(x, float).ravel() * n - 0.5  # in node units
    start = np.clip(np.floor(xi).astype(int) - 1, 0, n - 4)
    nodes = start[:, None] + np.arange(4)
    return start, _lagrange_weights(xi, nodes.astype(float))


def cubic_interpolation(n: int, x: np.ndarray) -> sp.csr_matrix:
    """The (len(x), n) matrix of the 1-D cubic Lagrange interpolant on the cell-centred
    nodes ``(i + ½)/n`` at the positions ``x`` in [0, 1]: the 4 nearest nodes, as centred as
    the walls allow (exact for cubics)."""
    start, w = _cubic_stencils(n, x)
    M = len(start)
    cols = start[:, None] + np.arange(4)
    return sp.csr_matrix((w.ravel(), cols.ravel(), np.arange(0, 4 * M + 1, 4)), shape=(M, n))


def _interpolation(n: int, points: np.ndarray) -> sp.csr_matrix:
    """The (len(points), n²) matrix of the tensor-product cubic interpolant at 2-D points:
    row r is Σ_{i,j} wx[r, i] wz[r, j] φ[i n + j] (C order: x slowest), i then j."""
    sx, wx = _cubic_stencils(n, points[:, 0])
    sz, wz = _cubic_stencils(n, points[:, 1])
    M, four = len(sx), np.arange(4)
    cols = (sx[:, None, None] + four[None, :, None]) * n + (sz[:, None, None] + four[None, None, :])
    vals = wx[:, :, None] * wz[:, None, :]
    return sp.csr_matrix((vals.ravel(), cols.ravel(), np.arange(0, 16 * M + 1, 16)), shape=(M, n * n))


class LevelCells:
    """The level function advected on the grid and the cell conductivities it gives (the
    same interface as :class:`~.markers.MarkerCells`).

    Parameters
    ----------
    method : the lattice method whose operators advect φ (values: fd)
    settings : its :class:`~mmsph_core.methods.GridSettings` (the walls become one-sided)
    n : cells per side
    flow : the :class:`~.flow.Flow`
    material : the :class:`~.materials.Material`, of conductivity ``kappa`` (1 outside)
    kappa : its conductivity
    samples : sub-cell samples per cell side
    """

    def __init__(self, method, settings, n: int, flow: Flow, material: Material, kappa: float, samples: int = 4):
        if method.n_moments(2) != 1:
            raise ValueError(f"LevelCells samples an interpolant of values; {method.name!r} carries moments")
        if not isinstance(samples, (int, np.integer)) or isinstance(samples, bool) or samples < 1:
            raise ValueError(f"samples per cell side must be a whole number >= 1, got {samples!r}")
        self.n, self.kappa, self.flow, self.m = int(n), float(kappa), flow, int(samples)
        pts = lattice(self.n, 2)
        op = method.build(pts, rhs_targets(method, moving=False, diffusion=False), settings.with_(boundary=None))
        adv = semi_discrete(op, method, pts, Flow(flow.peclet), 0.0, moving=False, diffusion=False)
        self._A, self._c = adv.A.tocsr(), adv.c
        self._grid = {0: material.level_moments(pts)["f"]}  # φ at the pseudo-times k δ
        self.delta = 0.5 / (self.n * flow.peclet) if flow.peclet > 0 else np.inf
        self._samples = _interpolation(self.n, lattice(self.n * self.m, 2))
        self.n_empty = 0  # every cell has its samples (the interface of MarkerCells)
        self.seconds = 0.0
        self._cells: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    def _rate(self, phi):
        return self._A @ phi + self._c

    def _rk4(self, phi, h):
        k1 = self._rate(phi)
        k2 = self._rate(phi + 0.5 * h * k1)
        k3 = self._rate(phi + 0.5 * h * k2)
        k4 = self._rate(phi + h * k3)
        return phi + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)

    def level(self, t: float) -> np.ndarray:
        """φ at the grid's nodes at time t (module docstring)."""
        s = self.flow.pseudo_time(float(t))
        if not np.isfinite(self.delta) or abs(s) < 1e-12 * self.delta:  # s(P) = (P/π) sin π: rounding
            return self._grid[0]
        k = int(np.floor(s / self.delta))
        step = 1 if k >= 0 else -1
        last = max((j for j in self._grid if (j <= k if step > 0 else j >= k) and j * step >= 0), key=abs)
        for j in range(last, k, step):
            self._grid[j + step] = self._rk4(self._grid[j], step * self.delta)
        rest = s - k * self.delta
        return self._grid[k] if rest == 0.0 else self._rk4(self._grid[k], rest)

    def cells(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(κ_c, label_c)`` of the cells (n, n) at time t (the latest two times kept)."""
        t = float(t)
        if t in self._cells:
            return self._cells[t]
        t0 = time.perf_counter()
        phi = self.level(t)
        n, m = self.n, self.m
        inside = (self._samples @ phi < 0).reshape(n, m, n, m)
        count_in = inside.sum(axis=(1, 3)).astype(float)
        inv = count_in / self.kappa + (m * m - count_in)
        kc = (m * m) / inv
        label = (phi < 0).astype(float)
        if len(self._cells) >= 2:
            self._cells.pop(next(iter(self._cells)))
        self._cells[t] = out = (kc, label)
        self.seconds += time.perf_counter() - t0
        return out

    def classify(self, points: np.ndarray, t: float) -> np.ndarray:
        """The material at ``points`` at time t: the sign of the cubic interpolant of φ."""
        return (_interpolation(self.n, np.asarray(points, float)) @ self.level(t) < 0).astype(float)


class LevelGridModel(MarkerModel):
    """fd with the material as its advected level function (module docstring): the
    marker-in-cell model with :class:`LevelCells` in place of the markers.

    Parameters
    ----------
    method, n, flow, settings, measure, material, kappa : as :class:`~.markers.MarkerModel`
    samples : sub-cell samples per cell side of the cells' harmonic conductivities
    """

    def _cells(self, material: Material, kappa: float, samples: int):
        return LevelCells(self.method, self.settings, self.n, self.flow, material, kappa, samples)
