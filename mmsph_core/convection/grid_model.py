"""Column A of Table 1: a lattice method (``fd``, ``ido``) on the grid, Eulerian, mirror walls.

The method builds its operators through the registry (:meth:`Method.build
<mmsph_core.methods.Method.build>` with the mirror walls of T) and the right-hand side is
the Eulerian form of :mod:`.rhs`, generic over the method's moments (fd: ``T``; ido: ``T,
T_x, T_z, T_xz``). The operator is constant: built once.
"""
from __future__ import annotations

import time

import numpy as np

from ..methods import BuildSettings, Method
from ..points import lattice
from .base import ConvectionModel
from .problem import MIRROR_T
from .rhs import rhs_targets, semi_discrete

__all__ = ["GridModel"]


class GridModel(ConvectionModel):
    """A lattice method on the cell-centred grid of ``n`` nodes per side.

    Parameters
    ----------
    method : a registered lattice method (``method.lattice``)
    n : nodes per side
    peclet : U of eq 39
    settings : the build settings (order, ``fd_order``; ``neighbors``: the radius of the
        least-squares fit of the Nusselt numbers); the walls are always :data:`MIRROR_T`
    """

    moving = False
    n_searches = 0  # grid stencils need no neighbour search

    def __init__(self, method: Method, n: int, peclet: float, settings: BuildSettings):
        if not method.lattice:
            raise ValueError(f"{method.name} does not run on the lattice; a grid model takes a lattice method")
        super().__init__(method, peclet, settings.with_(boundary=MIRROR_T, n=n))
        self.n = n
        self._x = lattice(n, 2)
        self._M = None
        self._op = None

    def positions(self, t):
        return self._x

    def operator(self, t):
        if self._M is not None:
            return self._M
        t0 = time.perf_counter()
        op = self.method.build(self._x, rhs_targets(self.method, moving=False), self.settings)
        rhs = semi_discrete(op, self.method, self._x, self.U, moving=False)
        self._op = op
        self.timings["weights"] += time.perf_counter() - t0
        self.n_refits += 1
        self._M = (rhs.A.tocsr(), rhs.c)
        return self._M

    def laplacian(self, t, y) -> np.ndarray:
        self.operator(t)
        return self._op["lap"](y)
