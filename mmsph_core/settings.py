"""What a method's build is given: :class:`BuildSettings`, typed.

Every method of the registry (:mod:`mmsph_core.methods`) builds its operators from one
``BuildSettings`` and reads what it needs: the least-squares methods their order,
neighbours, weight, fallback and fit options; classic SPH its smoothing length and kernel;
the grid methods the lattice size and FD order; all of them the walls.
"""
from __future__ import annotations

import numbers
from dataclasses import dataclass, replace

import numpy as np

from .lsq.options import Fallback, FitOptions, Nearest, Radius
from .neighbors import Neighborhood, find_neighbors
from .walls import Mirror

__all__ = ["BuildSettings"]

_NEIGHBORS = "Radius(re), Nearest(k), a precomputed Neighborhood, a float re (a Radius) or None"


@dataclass(frozen=True)
class BuildSettings:
    """Everything a method may need to build its operators, typed; each method reads what it needs.

    Attributes:
        order: Taylor order p of the least-squares fits (lsq ≥ 1, mado ≥ 2); for ``fd``
            the stencils are 4th order when p ≥ 4 and 2nd order otherwise unless
            ``fd_order`` says; ``ido`` and ``sph`` have no order.
        neighbors: how the least-squares methods find neighbours: :class:`~mmsph_core.lsq.Radius`
            (absolute support radius ``re``, scalar or per point), :class:`~mmsph_core.lsq.Nearest`
            (the k nearest) or a precomputed :class:`~mmsph_core.neighbors.Neighborhood`
            to reuse; a plain float is a Radius (a whole number is refused: a count or a radius?).
        weight: least-squares weight function (:data:`mmsph_core.weights.WEIGHTS`).
        fallback: what happens to ill-conditioned least-squares systems
            (:class:`~mmsph_core.lsq.Fallback`: enlarge or raise, and ``cond_max``).
        options: how a fit is computed (:class:`~mmsph_core.lsq.FitOptions`: solver,
            threads, compiled kernels, exact condition numbers).
        boundary: mirror walls (:class:`~mmsph_core.walls.Mirror`), or None: one-sided
            neighbourhoods, one-sided grid stencils, truncated SPH kernels.
        h: SPH smoothing length (absolute; the kernel support is 2h).
        kernel: SPH kernel.
        n: lattice nodes per axis (grid methods; the points must be that lattice).
        fd_order: order of the FD stencils (2 or 4; None: from ``order``).
        only: least squares: fit just the stencils of these points (anchored, with a
            ``Radius``), every other row zero (a refit of a few stencils); None: all.
    """

    order: int = 5
    neighbors: Radius | Nearest | Neighborhood | None = None
    weight: str = "quadratic"
    fallback: Fallback = Fallback()
    options: FitOptions = FitOptions()
    boundary: Mirror | None = None
    h: float | None = None
    kernel: str = "cubic"
    n: int | None = None
    fd_order: int | None = None
    only: np.ndarray | None = None

    def __post_init__(self):
        nb = self.neighbors
        if isinstance(nb, numbers.Integral) and not isinstance(nb, bool):
            from .lsq.driver import whole_number_neighbors

            raise ValueError(f"BuildSettings: {whole_number_neighbors(nb)}")
        if isinstance(nb, numbers.Real) and not isinstance(nb, bool):
            object.__setattr__(self, "neighbors", Radius(float(nb)))
        elif not (nb is None or isinstance(nb, (Radius, Nearest, Neighborhood))):
            raise ValueError(f"BuildSettings(neighbors={nb!r}): allowed are {_NEIGHBORS}")
        for name, kind in (("fallback", Fallback), ("options", FitOptions)):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"BuildSettings({name}={getattr(self, name)!r}): must be a {kind.__name__}")
        if self.boundary is not None and not isinstance(self.boundary, Mirror):
            raise ValueError(f"BuildSettings(boundary={self.boundary!r}): must be a Mirror or None")

    def with_(self, **changes) -> "BuildSettings":
        return replace(self, **changes)

    def neighborhood(self, points: np.ndarray) -> Neighborhood:
        """The neighbour lists these settings ask for on ``points`` (searched unless given)."""
        nb = self.neighbors
        if isinstance(nb, Neighborhood):
            return nb
        if isinstance(nb, Nearest):
            return find_neighbors(points, k=nb.k)
        if isinstance(nb, Radius):
            return find_neighbors(points, radius=nb.value)
        raise ValueError(f"no neighbours given: BuildSettings(neighbors=...) takes {_NEIGHBORS}")
