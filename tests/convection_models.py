"""Models of the convection problem for the tests, built the way the scene builds them."""
from __future__ import annotations

from mmsph_core.convection import GridModel, ParticleModel, Reset
from mmsph_core.lsq import Fallback, FitOptions, Radius
from mmsph_core.methods import BuildSettings, get_method


def settings(radius: float, order: int = 5, h: float | None = None, cond_max: float = 1e10, **kw) -> BuildSettings:
    return BuildSettings(order=order, neighbors=Radius(radius), h=h, fallback=Fallback(cond_max=cond_max),
                         options=FitOptions(exact_cond=False), **kw)


def grid_model(method: str, n: int, peclet: float, radius: float, order: int = 5, fd_order: int = 4) -> GridModel:
    return GridModel(get_method(method), n, peclet, settings(radius, order, fd_order=fd_order))


def particle_model(method: str, points, peclet: float, radius: float, h: float | None = None, order: int = 5,
                   moving: bool = True, remesh_every: float = 0.0, cond_max: float = 1e10, **kw) -> ParticleModel:
    """A particle model; ``remesh_every > 0`` resets it onto its initial cloud at that interval."""
    regulariser = kw.pop("regulariser", Reset(every=remesh_every, radius=radius) if remesh_every > 0 else None)
    return ParticleModel(get_method(method), points, peclet, settings(radius, order, h, cond_max), moving=moving,
                         regulariser=regulariser, **kw)
