"""The least-squares family: ``lsq`` (values) and ``mado`` (values and gradients), built by
:func:`mmsph_core.lsq.fit` from :class:`LeastSquaresSettings`."""
from __future__ import annotations

import numbers
from dataclasses import dataclass, replace

import numpy as np

from ..basis import parse_target
from ..lsq.options import Fallback, FitOptions, Nearest, Radius
from ..neighbors import Neighborhood, find_neighbors
from ..walls import Mirror
from .base import AXES, Method

__all__ = ["LeastSquaresSettings", "LeastSquares"]

_NEIGHBORS = "Radius(re), Nearest(k), a precomputed Neighborhood or None"


@dataclass(frozen=True)
class LeastSquaresSettings:
    """What a least-squares build is given, typed.

    Attributes:
        order: Taylor order p of the fits (lsq ≥ 1, mado ≥ 2).
        neighbors: how neighbours are found: :class:`~mmsph_core.lsq.Radius` (absolute
            support radius ``re``, scalar or per point), :class:`~mmsph_core.lsq.Nearest`
            (the k nearest) or a precomputed :class:`~mmsph_core.neighbors.Neighborhood`
            to reuse. A bare number is refused: it could be a radius or a count.
        weight: the weight function (:data:`mmsph_core.weights.WEIGHTS`).
        fallback: what happens to ill-conditioned systems (:class:`~mmsph_core.lsq.Fallback`:
            enlarge or raise, and ``cond_max``).
        options: how a fit is computed (:class:`~mmsph_core.lsq.FitOptions`: solver,
            threads, compiled kernels, exact condition numbers).
        boundary: mirror walls (:class:`~mmsph_core.walls.Mirror`), or None: one-sided
            neighbourhoods.
        only: fit just the stencils of these points (anchored, with a ``Radius``), every
            other row zero (a refit of a few stencils); None: all.
    """

    order: int = 5
    neighbors: Radius | Nearest | Neighborhood | None = None
    weight: str = "quadratic"
    fallback: Fallback = Fallback()
    options: FitOptions = FitOptions()
    boundary: Mirror | None = None
    only: np.ndarray | None = None

    def __post_init__(self):
        nb = self.neighbors
        if isinstance(nb, numbers.Real) and not isinstance(nb, bool):
            raise ValueError(f"LeastSquaresSettings(neighbors={nb!r}): a bare number could be a radius or a count; "
                             f"say which: Radius({nb!r}) (absolute support radius) or Nearest({nb!r}) (that many "
                             f"nearest points)")
        if not (nb is None or isinstance(nb, (Radius, Nearest, Neighborhood))):
            raise ValueError(f"LeastSquaresSettings(neighbors={nb!r}): allowed are {_NEIGHBORS}")
        for name, kind in (("fallback", Fallback), ("options", FitOptions)):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"LeastSquaresSettings({name}={getattr(self, name)!r}): must be a {kind.__name__}")
        if self.boundary is not None and not isinstance(self.boundary, Mirror):
            raise ValueError(f"LeastSquaresSettings(boundary={self.boundary!r}): must be a Mirror or None")

    def with_(self, **changes) -> "LeastSquaresSettings":
        return replace(self, **changes)

    @property
    def radius(self) -> float:
        """The (largest) absolute support radius of a ``Radius`` or precomputed neighbourhood."""
        nb = self.neighbors
        if isinstance(nb, Radius):
            return float(np.max(nb.value))
        if isinstance(nb, Neighborhood):
            return float(np.max(nb.radius))
        raise ValueError(f"the support radius needs neighbors=Radius(re) or a Neighborhood, got {nb!r}")

    def neighborhood(self, points: np.ndarray) -> Neighborhood:
        """The neighbour lists these settings ask for on ``points`` (searched unless given)."""
        nb = self.neighbors
        if isinstance(nb, Neighborhood):
            return nb
        if isinstance(nb, Nearest):
            return find_neighbors(points, k=nb.k)
        if isinstance(nb, Radius):
            return find_neighbors(points, radius=nb.value)
        raise ValueError(f"no neighbours given: LeastSquaresSettings(neighbors=...) takes {_NEIGHBORS}")


@dataclass(frozen=True)
class LeastSquares(Method):
    """Weighted least squares on the points (``fit``): value sampling (``lsq``) or value
    and gradient sampling (``mado``)."""

    sampling: str = "value"
    uses_neighbors: bool = True
    _builds_moments = True
    settings_type = LeastSquaresSettings

    def moments(self, dim):
        if self.sampling == "value":
            return ("f",)
        return ("f",) + tuple("f" + AXES[k] for k in range(dim))

    def _why_not(self, target, key, dim, order):
        deg = max(sum(a) for a, _ in key)
        if deg > order:
            return f"{self.name} of order {order} gives derivatives up to order {order}; {target} needs {deg}"
        return None

    def expected_order(self, target, dim, order):
        try:
            deg = max(sum(a) for a in parse_target(target, dim))
        except ValueError:
            return None
        return float(order + 1 - deg)

    def warm_up(self, dim, order):
        from ..lsq import compile_kernels

        return compile_kernels()

    def _build(self, points, targets, s):
        from ..lsq import fit

        if s.neighbors is None:
            raise ValueError(f"{self.name} needs neighbours: LeastSquaresSettings(neighbors=Radius(re) or Nearest(k))")
        return fit(points, targets, s.order, self.sampling, neighbors=s.neighbors, weight=s.weight,
                   boundary=s.boundary, fallback=s.fallback, options=s.options, method=self.name, only=s.only)
