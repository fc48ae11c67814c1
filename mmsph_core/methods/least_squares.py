"""The least-squares family: ``lsq`` (values) and ``mado`` (values and gradients), built by
:func:`mmsph_core.lsq.fit` from :class:`LeastSquaresSettings`."""
from __future__ import annotations

from dataclasses import dataclass

from ..basis import parse_target
from ..lsq.options import LeastSquaresSettings
from .base import AXES, Method

__all__ = ["LeastSquaresSettings", "LeastSquares"]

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
