"""What a steady solver is given besides the points: the material and the options.

* :class:`MaterialPair` — the conductivity of the two materials and the level function that
  tells them apart (sampled where a solver needs it: at the points, at a grid's markers);
* :class:`SteadyOptions` — the numerical choices, each solver reading what it needs; the
  defaults are the measured choices of each method (``None``: the method's own default,
  :data:`~mmsph_core.inclusion.registry.SOLVERS`).
"""
from __future__ import annotations

import numbers
from dataclasses import dataclass, replace

import numpy as np

__all__ = ["MaterialPair", "SteadyOptions"]


def _positive(name: str, v, allow_none: bool = True):
    if v is None and allow_none:
        return
    if not isinstance(v, numbers.Real) or isinstance(v, bool) or not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} = {v!r}: must be a finite number > 0")


@dataclass(frozen=True)
class MaterialPair:
    """Two materials: ``κ_0`` where the level function is negative, ``κ_1`` elsewhere.

    Parameters
    ----------
    level : callable ``(M, d) points → (M,)`` level values (for a circle, its signed distance)
    kappa : ``(κ_0, κ_1)``, both finite and > 0
    """

    level: object
    kappa: tuple[float, float]

    def __post_init__(self):
        if not callable(self.level):
            raise ValueError(f"level must be a callable points -> level values, got {type(self.level).__name__}")
        k = tuple(self.kappa) if isinstance(self.kappa, (tuple, list, np.ndarray)) else ()
        if len(k) != 2:
            raise ValueError(f"kappa = {self.kappa!r}: give the two conductivities (κ inside, κ outside)")
        for i, v in enumerate(k):
            _positive(f"conductivity κ_{i}", v, allow_none=False)
        object.__setattr__(self, "kappa", (float(k[0]), float(k[1])))

    def sample(self, points) -> np.ndarray:
        """The level values at ``points``, checked finite and one per point."""
        pts = np.asarray(points, dtype=float)
        phi = np.asarray(self.level(pts), dtype=float)
        if phi.shape != (len(pts),):
            raise ValueError(f"the level function gave shape {phi.shape} for {len(pts)} points")
        if not np.all(np.isfinite(phi)):
            raise ValueError("the level function is not finite at every point")
        return phi

    def conductivity(self, phi) -> np.ndarray:
        """``κ_0`` where ``φ < 0``, ``κ_1`` elsewhere."""
        return np.where(np.asarray(phi) < 0, self.kappa[0], self.kappa[1])


@dataclass(frozen=True)
class SteadyOptions:
    """Numerical choices of the steady solvers (``None``: the method's measured default).

    Attributes
    ----------
    order : Taylor order of the least-squares fits (lsq, mado; the fitted rows of ido)
    node_order : Taylor order of the one-sided stencils anchored at the interface nodes
        (and at the wall nodes that carry an unknown)
    h : smoothing length in spacings (SPH: ``h·dx``; least squares: support ``support·h·dx``)
    support : least-squares support radius in units of ``h·dx``
    one_sided : radius factor of the stencils anchored at interface and wall nodes
    slave_band : points with ``|φ| < slave_band·dx`` are slaved to the interface
    weight : least-squares weight function
    cond_max : largest accepted stencil condition number
    markers : marker samples per cell and axis (fd)
    kernel : SPH kernel
    sector : refit stencils far from the interface whose own block leaves the left sector
    conditioning : estimate κ₁ of the assembled matrix (costs about one more solve)
    """

    order: int | None = None
    node_order: int | None = None
    h: float | None = None
    support: float | None = None
    one_sided: float | None = None
    slave_band: float | None = None
    weight: str = "quadratic"
    cond_max: float = 1e10
    markers: int = 16
    kernel: str = "cubic"
    sector: bool = True
    conditioning: bool = True

    def __post_init__(self):
        for name in ("order", "node_order"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1):
                raise ValueError(f"{name} = {v!r}: must be a whole number >= 1")
        for name in ("h", "support", "one_sided"):
            _positive(name, getattr(self, name))
        if self.slave_band is not None and not (np.isfinite(self.slave_band) and self.slave_band >= 0):
            raise ValueError(f"slave_band = {self.slave_band!r}: must be a finite number >= 0 (spacings)")
        if not isinstance(self.markers, (int, np.integer)) or self.markers < 1:
            raise ValueError(f"markers = {self.markers!r}: must be a whole number >= 1")

    def with_defaults(self, **defaults) -> "SteadyOptions":
        """These options with every ``None`` replaced by ``defaults``."""
        return replace(self, **{k: v for k, v in defaults.items() if getattr(self, k) is None})
