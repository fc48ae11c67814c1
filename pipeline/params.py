"""The parameters every scene shares, declared once, and the settings of a method's build.

A scene takes a shared parameter with :func:`shared` (or, in a typed part,
:func:`pipeline.options.from_param` of ``SHARED[name]``), changing only what differs in
that scene (its default, its bounds, the methods it offers), so the name, type, units and
meaning of ``method``, ``n``, ``h``, ``noise``, ``order``, ``seed``, ``support``,
``weight``, ``kernel``, ``fallback``, ``solver`` and ``stabilise`` are the same everywhere.

:class:`Resolution` is how finely a scene asks a method to discretise (order, spacing,
smoothing length, support, weight, kernel, the least-squares policy); each scene's part
makes one from its own options, and :meth:`Resolution.settings` turns it into the
settings of a method's family (:attr:`Method.settings_type
<mmsph_core.methods.Method.settings_type>`): a method of a new family registers how in
:data:`SETTINGS_MAKERS`.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

from mmsph_core.lsq import FALLBACKS, Fallback, FitOptions, Nearest, Radius
from mmsph_core.lsq import SOLVERS as LSQ_SOLVERS
from mmsph_core.methods import GridSettings, LeastSquaresSettings, Method, SPHSettings
from mmsph_core.walls import Mirror
from mmsph_core.weights import KERNELS, WEIGHTS
from pipeline.scene import Param, at_least, between, greater_than

__all__ = ["SHARED", "shared", "Resolution", "SETTINGS_MAKERS"]

SHARED: dict[str, Param] = {p.name: p for p in (
    Param("method", str, default="lsq", doc="derivative operator (Table 1)"),
    Param("n", int, default=40, check=at_least(2), doc="particles (grid nodes) per side", units="1"),
    Param("h", float, default=1.3, check=greater_than(0), doc="smoothing length in particle spacings", units="1"),
    Param("noise", float, default=0.2, check=between(0.0, 0.5), doc="jitter amplitude as a fraction of the spacing",
          units="1"),
    Param("order", int, default=5, check=at_least(1), doc="Taylor order p of the least-squares fits", units="1"),
    Param("seed", int, default=0, check=at_least(0), doc="random seed of the jitter", units="1"),
    Param("support", float, default=3.0, check=greater_than(0), doc="least-squares support radius re / (h dx)",
          units="1"),
    Param("weight", str, default="quadratic", choices=tuple(WEIGHTS), doc="least-squares weight function"),
    Param("kernel", str, default="cubic", choices=tuple(KERNELS), doc="classic SPH kernel"),
    Param("fallback", str, default="enlarge", choices=FALLBACKS,
          doc="what to do with ill-conditioned neighbourhoods: enlarge their radius, or stop with an error"),
    Param("solver", str, default="qr", choices=LSQ_SOLVERS, doc="least-squares solver"),
    Param("stabilise", bool, default=False, choices=(False, True),
          doc="apply the own-block sector test of mmsph_core.stabilise: least-squares stencils whose diffusion "
              "block has an eigenvalue outside the left 45 degree sector are refitted with a larger radius"),
)}


def shared(name: str, **changes) -> Param:
    """The shared parameter ``name``, with a scene's own ``default``, ``check``, ``choices``
    or ``doc`` where they differ."""
    return replace(SHARED[name], **changes)


@dataclass(frozen=True)
class Resolution:
    """How finely a case asks a method to discretise.

    Attributes:
        order: Taylor order p of the least-squares fits (fd: its stencil order from it).
        dx: the particle spacing (1/n).
        h: smoothing length in spacings.
        support: least-squares support radius in smoothing lengths (``re = support · h · dx``).
        weight: least-squares weight function.
        kernel: classic SPH kernel (support ``2 h dx``).
        k: > 0: the ``k`` nearest neighbours instead of the radius ``re``.
        cond_max: the largest accepted condition number of a least-squares system.
        fallback: ``enlarge`` (grow the radius of an ill-conditioned system) or ``error``.
        solver: the least-squares solver (``qr`` or ``cholesky``).
        exact_cond: exact condition numbers (else a power-iteration estimate).
        n: lattice nodes per side (grid methods).
        fd_order: the fd stencil order (None: from ``order``).
    """

    order: int
    dx: float
    h: float
    support: float = 3.0
    weight: str = "quadratic"
    kernel: str = "cubic"
    k: int = 0
    cond_max: float = 1e10
    fallback: str = "enlarge"
    solver: str = "qr"
    exact_cond: bool = True
    n: int | None = None
    fd_order: int | None = None

    @property
    def radius(self) -> float:
        """The least-squares support radius ``re = support · h · dx`` (absolute)."""
        return self.support * self.h * self.dx

    def least_squares(self, boundary: Mirror | None = None) -> LeastSquaresSettings:
        """The least-squares settings: the ``k`` nearest neighbours when ``k > 0``, else the
        radius ``re``; the weight, fallback, solver."""
        neighbors = Nearest(self.k) if self.k else Radius(self.radius)
        return LeastSquaresSettings(order=self.order, neighbors=neighbors, weight=self.weight,
                                    fallback=Fallback(self.fallback, cond_max=self.cond_max),
                                    options=FitOptions(solver=self.solver, exact_cond=self.exact_cond),
                                    boundary=boundary)

    def sph(self, boundary: Mirror | None = None) -> SPHSettings:
        """Classic SPH's settings: the smoothing length ``h · dx`` and the kernel."""
        return SPHSettings(h=self.h * self.dx, kernel=self.kernel, boundary=boundary)

    def grid(self, boundary: Mirror | None = None) -> GridSettings:
        """The lattice methods' settings: nodes per side, order, fd stencil order."""
        return GridSettings(n=self.n, order=self.order, fd_order=self.fd_order, boundary=boundary)

    def settings(self, method: Method, boundary: Mirror | None = None):
        """The settings of ``method``'s family (:data:`SETTINGS_MAKERS`)."""
        try:
            make = SETTINGS_MAKERS[method.settings_type]
        except KeyError:
            raise ValueError(f"method {method.name!r} builds from {method.settings_type.__name__}, which no scene "
                             f"knows how to make: register a maker in pipeline.params.SETTINGS_MAKERS") from None
        return make(self, boundary)

    def with_(self, **changes) -> "Resolution":
        return replace(self, **changes)


#: how a :class:`Resolution` becomes the settings of each family, by settings type
SETTINGS_MAKERS: dict[type, Callable[[Resolution, Mirror | None], object]] = {
    LeastSquaresSettings: Resolution.least_squares,
    SPHSettings: Resolution.sph,
    GridSettings: Resolution.grid,
}
