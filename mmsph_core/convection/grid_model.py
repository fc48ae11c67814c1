"""Column A of Table 1: a lattice method (``fd``, ``ido``) on the grid, Eulerian, mirror walls.

The method builds its operators through the registry (:meth:`Method.build
<mmsph_core.methods.Method.build>` with the mirror walls of T) and the right-hand side is
the Eulerian form of :mod:`.rhs` (:mod:`.transport`), generic over the method's moments
(fd: ``T``; ido: ``T, T_x, T_z, T_xz``); in a steady flow the operator is constant, built
once. A material is transported beside T with the method's own operators.
"""
from __future__ import annotations

import numpy as np

from ..methods import BuildSettings, Method
from ..points import lattice
from .base import ConvectionModel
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
    settings : the build settings (order, ``fd_order``; ``neighbors``: the radius of the
        least-squares fit of the Nusselt numbers); the walls are always :data:`MIRROR_T`
    material : a :class:`~.materials.Material` transported as an Eulerian indicator, or None
    """

    moving = False
    n_searches = 0  # grid stencils need no neighbour search

    def __init__(self, method: Method, n: int, flow, settings: BuildSettings, material=None):
        if not method.lattice:
            raise ValueError(f"{method.name} does not run on the lattice; a grid model takes a lattice method")
        super().__init__(method, flow, settings.with_(boundary=MIRROR_T, n=n), material)
        self.n = n
        self._x = lattice(n, 2)

    def positions(self, t):
        return self._x

    def _fixed_operators(self):
        self.n_refits += 1
        return self.method.build(self._x, rhs_targets(self.method, moving=False), self.settings)

    def operator(self, t):
        return self._eulerian_operator(t)

    def laplacian(self, t, y) -> np.ndarray:
        self.operator(t)
        return self._op["lap"](y[: self.n_moments * len(self._x)])
