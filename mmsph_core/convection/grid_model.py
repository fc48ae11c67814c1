"""Column A of Table 1: a lattice method (``fd``, ``ido``) on the grid, Eulerian, mirror walls.

The method builds its operators through the registry (:meth:`Method.build
<mmsph_core.methods.Method.build>` with the mirror walls of T) and the right-hand side is
the Eulerian form of :mod:`.rhs` (:mod:`.transport`), generic over the method's moments
(fd: ``T``; ido: ``T, T_x, T_z, T_xz``); in a steady flow the operator is constant, built
once. A material is transported beside T with the method's own operators.
"""
from __future__ import annotations

import numpy as np

from ..methods import GridSettings, LeastSquaresSettings, Method
from ..points import lattice
from .base import ConvectionModel
from .cloud import Cloud
from .problem import MIRROR_T
from .rhs import rhs_targets

__all__ = ["GridModel"]


class GridModel(ConvectionModel):
    """A lattice method on the cell-centred grid of ``n`` nodes per side.

    Parameters
    ----------
    method : a registered lattice method (``method.lattice``)
    n : nodes per side
    flow : the prescribed :class:`~.flow.Flow` (a number U: the steady flow of eq 39)
    settings : the :class:`~mmsph_core.methods.GridSettings` (order, ``fd_order``); the
        walls are always :data:`MIRROR_T`
    measure : the least-squares fits of the Nusselt numbers (order, ``Radius(re)``, weight)
    material : a :class:`~.materials.Material` transported as an Eulerian indicator, or None
    """

    moving = False

    def __init__(self, method: Method, n: int, flow, settings: GridSettings, measure: LeastSquaresSettings,
                 material=None):
        if not method.lattice:
            raise ValueError(f"{method.name} does not run on the lattice; a grid model takes a lattice method")
        super().__init__(method, flow, settings.with_(boundary=MIRROR_T, n=n), measure, material)
        self.n = n

    def start(self, carried=None, cache=None) -> Cloud:
        """The lattice as the cloud at t = 0."""
        return Cloud.initial(lattice(self.n, 2), carried, cache)

    def _fixed_operators(self, cloud: Cloud):
        self.n_refits += 1
        return self.method.build(cloud.x, rhs_targets(self.method, moving=False), self.settings)

    def operator(self, cloud: Cloud):
        return self._eulerian_operator(cloud)

    def laplacian_operator(self, cloud: Cloud):
        self.operator(cloud)
        return self._op

    def laplacian(self, cloud: Cloud, y) -> np.ndarray:
        return self.laplacian_operator(cloud)["lap"](y[: self.n_moments * cloud.n])
