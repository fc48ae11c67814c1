"""Marker-in-cell: the geodynamics baseline for two materials of different conductivity.

T lives on the cell-centred grid of n × n cells; the material lives on passive markers,
``m × m`` per cell at the sub-cell centres at t = 0, each keeping its initial material
(:meth:`~.materials.Material.initial`) while the flow carries it (classic RK4,
:meth:`~.flow.Flow.advect`, from the markers' last time to the next one asked for). What a
marker-in-cell code (ASPECT's particles, LaMEM, Underworld) does:

* the conductivity of a cell is the harmonic mean over the markers in it,
  ``κ_c = count / Σ 1/κ(marker)``; a cell no marker is in takes the conductivity of the
  nearest marker (counted in :attr:`MarkerCells.n_empty`);
* the diffusion is the cell-centred finite-volume balance with the harmonic mean of the
  two cells on each face (:func:`mmsph_core.inclusion.finite_volume.fv_system`), T given
  on the plates (the face at z = 0 and 1), no flux through the side walls;
* the advection is the grid method's own (fd's central stencils of ``fd_order``).

The material at a grid point, for the label error, is the majority of its cell's markers.
"""
from __future__ import annotations

import time

import numpy as np
from scipy.spatial import cKDTree

from ..interface.means import harmonic_mean
from ..linsolve import SolverTraits
from ..inclusion.exact import WallData
from ..inclusion.finite_volume import fv_system
from ..operator import Affine
from .cloud import Cloud
from .flow import Flow
from .grid_model import GridModel
from .materials import Material
from .rhs import rhs_targets, semi_discrete

__all__ = ["MarkerCells", "MarkerModel", "marker_in_cell"]

#: T on the plates, no flux through the side walls (the convection problem's walls)
PLATES = WallData(value=lambda p: 1.0 - np.asarray(p)[:, 1], gradient=lambda p: np.tile([0.0, -1.0], (len(p), 1)))
SIDES = (0, 1)  # the walls x = 0 and x = 1 of fv_system's order


def marker_in_cell(method) -> bool:
    """Whether ``method`` can carry T in a marker-in-cell run: a lattice method of values alone (fd)."""
    return method.lattice and method.n_moments(2) == 1


class MarkerCells:
    """Passive markers of a material and the cell conductivities they give.

    Parameters
    ----------
    material : the :class:`~.materials.Material`, of conductivity ``kappa`` (1 outside)
    kappa : its conductivity
    n : cells per side
    markers : markers per cell side at t = 0
    flow : the :class:`~.flow.Flow` that carries them
    """

    def __init__(self, material: Material, kappa: float, n: int, markers: int, flow: Flow):
        if not isinstance(markers, (int, np.integer)) or isinstance(markers, bool) or markers < 1:
            raise ValueError(f"markers per cell side must be a whole number >= 1, got {markers!r}")
        self.n, self.kappa, self.flow = int(n), float(kappa), flow
        sub = (np.arange(n * markers) + 0.5) / (n * markers)
        X, Z = np.meshgrid(sub, sub, indexing="ij")
        self.x = np.c_[X.ravel(), Z.ravel()]
        self.label = material.initial(self.x)
        self._inv = np.where(self.label == 1, 1.0 / self.kappa, 1.0)
        self.t = 0.0
        self.n_empty = 0
        self.seconds = 0.0
        self._cells: dict[float, tuple[np.ndarray, np.ndarray]] = {}

    def _move(self, t: float) -> None:
        if t != self.t:
            self.x, _ = self.flow.advect(self.x, self.t, t)
            self.t = t

    def cells(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(κ_c, label_c)`` of the cells (n, n) at time t (the latest two times kept)."""
        t = float(t)
        if t in self._cells:
            return self._cells[t]
        t0 = time.perf_counter()
        self._move(t)
        n = self.n
        ij = np.clip((self.x * n).astype(int), 0, n - 1)
        cell = ij[:, 0] * n + ij[:, 1]
        count = np.bincount(cell, minlength=n * n).astype(float)
        inv = np.bincount(cell, weights=self._inv, minlength=n * n)
        inside = np.bincount(cell, weights=self.label, minlength=n * n)
        kc = np.empty(n * n)
        full = count > 0
        kc[full] = count[full] / inv[full]
        empty = np.flatnonzero(~full)
        label = (inside > 0.5 * count).astype(float)
        if len(empty):
            self.n_empty = max(self.n_empty, len(empty))
            centres = (np.c_[empty // n, empty % n] + 0.5) / n
            _, nearest = cKDTree(self.x).query(centres)
            kc[empty] = 1.0 / self._inv[nearest]
            label[empty] = self.label[nearest]
        if len(self._cells) >= 2:
            self._cells.pop(next(iter(self._cells)))
        self._cells[t] = out = (kc.reshape(n, n), label)
        self.seconds += time.perf_counter() - t0
        return out

    def classify(self, points: np.ndarray, t: float) -> np.ndarray:
        """The material at ``points`` at time t: the nearest marker's."""
        self._move(float(t))
        return self.label[cKDTree(self.x).query(points)[1]]


class MarkerModel(GridModel):
    """``fd`` with the material on markers (module docstring): ``dT/dt = ∇·(κ∇T) − a(t) u·∇T``.

    Parameters
    ----------
    method : the fd method
    n : cells per side
    flow, settings, measure : as :class:`~.grid_model.GridModel`
    material : the :class:`~.materials.Material` of conductivity ``kappa``
    kappa : its conductivity (> 0)
    markers : markers per cell side at t = 0
    """

    def __init__(self, method, n: int, flow, settings, measure, material: Material, kappa: float, markers: int = 4):
        if not marker_in_cell(method):
            raise ValueError(f"marker-in-cell carries T as values on the grid (fd), not with {method.name!r}")
        super().__init__(method, n, flow, settings, measure, material=None)
        self.material = material
        self.kappa = float(kappa)
        self.markers = self._cells(material, self.kappa, markers)
        self._advection = None
        self._recent: dict[float, tuple] = {}

    def _cells(self, material: Material, kappa: float, markers: int):
        """Where the cells' conductivities come from: the markers."""
        return MarkerCells(material, kappa, self.n, markers, self.flow)

    def traits(self, cloud: Cloud | None = None, steps_per_cycle: int = 0):
        return SolverTraits(constant=False)  # the cells' conductivities move with the markers

    @property
    def transports_material(self) -> bool:
        return False

    def _advection_operator(self, cloud: Cloud) -> Affine:
        if self._advection is None:
            t0 = time.perf_counter()
            op = self.method.build(cloud.x, rhs_targets(self.method, moving=False, diffusion=False), self.settings)
            self._op = op
            self._advection = semi_discrete(op, self.method, cloud.x, Flow(self.flow.peclet), 0.0, moving=False,
                                            diffusion=False)
            self.n_refits += 1
            self.timings["weights"] += time.perf_counter() - t0
        return self._advection

    def diffusion(self, t: float):
        """``(D, d)``: ``∇·(κ∇T) ≈ D T + d`` on the grid at time t."""
        kc, _ = self.markers.cells(t)
        A, c, _ = fv_system(kc, PLATES, harmonic_mean, insulated=SIDES)
        scale = float(self.n) ** 2
        return A * scale, c * scale

    def operator(self, cloud: Cloud):
        t = float(cloud.t)
        if t not in self._recent:
            adv = self._advection_operator(cloud)
            D, d = self.diffusion(t)
            a = self.flow.amplitude(t)
            M = (D + adv.A * a).tocsr()
            if len(self._recent) >= 2:
                self._recent.pop(next(iter(self._recent)))
            self._recent[t] = (M, d + adv.c * a)
        return self._recent[t]

    def laplacian(self, cloud: Cloud, y) -> np.ndarray:
        """``∇·(κ∇T)`` on the grid (the diffusion the model steps with)."""
        D, d = self.diffusion(cloud.t)
        return D @ y[: cloud.n] + d

    def material_label(self, cloud: Cloud, y) -> np.ndarray:
        """The majority material of each cell's markers."""
        return self.markers.cells(cloud.t)[1]

    def classify(self, cloud: Cloud, y, points, nearest: bool = False) -> np.ndarray:
        """The material at other ``points`` (:meth:`MarkerCells.classify`)."""
        return self.markers.classify(points, cloud.t)
