"""The parameters every scene shares, declared once, and the build settings they make.

A scene takes a shared parameter with :func:`shared`, changing only what differs in that
scene (its default, its bounds, the methods it offers), so the name, type, units and
meaning of ``method``, ``n``, ``h``, ``noise``, ``order``, ``seed``, ``support``,
``weight`` and ``kernel`` are the same everywhere. :func:`build_settings` turns a case
into the :class:`~mmsph_core.methods.BuildSettings` every method builds from.
"""
from __future__ import annotations

from dataclasses import replace

from mmsph_core.lsq import Fallback, FitOptions, Nearest, Radius
from mmsph_core.methods import BuildSettings
from mmsph_core.walls import Mirror
from mmsph_core.weights import KERNELS, WEIGHTS
from pipeline.scene import Param, at_least, between, greater_than

__all__ = ["SHARED", "shared", "build_settings"]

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
)}


def shared(name: str, **changes) -> Param:
    """The shared parameter ``name``, with a scene's own ``default``, ``check``, ``choices``
    or ``doc`` where they differ."""
    return replace(SHARED[name], **changes)


def build_settings(case, dx: float, *, h: float | None = None, boundary: Mirror | None = None,
                   exact_cond: bool = True) -> BuildSettings:
    """What a case asks of its method's build: order, the neighbours (the ``k`` nearest when a
    case has ``k > 0``, else the radius ``re = support · h · dx``), weight, fallback and its
    condition limit, the least-squares solver, the SPH smoothing length ``h · dx`` and kernel,
    the lattice size, the FD order and the walls. ``h`` (in spacings) defaults to the case's."""
    h = case["h"] if h is None else h
    k = case.get("k", 0)
    neighbors = Nearest(k) if k else Radius(case["support"] * h * dx)
    fallback = Fallback(case.get("fallback", "enlarge"), cond_max=case.get("cond_max", 1e10))
    return BuildSettings(order=case["order"], neighbors=neighbors, weight=case["weight"], fallback=fallback,
                         options=FitOptions(solver=case.get("solver", "qr"), exact_cond=exact_cond),
                         h=h * dx, kernel=case["kernel"], n=case["n"], fd_order=case.get("fd_order"),
                         boundary=boundary)
