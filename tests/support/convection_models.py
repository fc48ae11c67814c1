"""Models of the convection problem for the tests, built the way the scene builds them:
a model, the cloud it starts on, how the cloud moves and is regularised."""
from __future__ import annotations

from dataclasses import dataclass

from mmsph_core.convection import GridModel, ParticleModel, Reset
from mmsph_core.convection.cloud import Cloud, CloudCache, Mover, PhaseCache, SkinLists, Still
from mmsph_core.convection.flow import Flow
from mmsph_core.convection.regularise import MomentFit
from mmsph_core.lsq import Fallback, FitOptions, Radius
from mmsph_core.march import Course
from mmsph_core.methods import GridSettings, LeastSquaresSettings, SPHSettings, get_method


def settings(radius: float, order: int = 5, cond_max: float = 1e10, **kw) -> LeastSquaresSettings:
    return LeastSquaresSettings(order=order, neighbors=Radius(radius), fallback=Fallback(cond_max=cond_max),
                                options=FitOptions(exact_cond=False), **kw)


@dataclass
class Run:
    """A model and its course (start, motion, regulariser)."""

    model: object
    course: Course

    @property
    def start(self) -> Cloud:
        return self.course.start

    @property
    def regulariser(self):
        return self.course.regulariser


def grid_model(method: str, n: int, peclet, radius: float, order: int = 5, fd_order: int = 4,
               material=None) -> Run:
    flow = peclet if isinstance(peclet, Flow) else Flow(peclet)
    model = GridModel(get_method(method), n, flow, GridSettings(order=order, fd_order=fd_order),
                      settings(radius, order), material=material)
    return Run(model, Course(model.start(), Still(), None))


def particle_model(method: str, points, peclet, radius: float, h: float | None = None, order: int = 5,
                   moving: bool = True, remesh_every: float = 0.0, cond_max: float = 1e10, regulariser=None,
                   reuse_phases: bool = True, material=None, stabilise: bool = False, skin: float = 0.0) -> Run:
    """A particle model; ``remesh_every > 0`` resets it onto its initial cloud at that interval."""
    m = get_method(method)
    flow = peclet if isinstance(peclet, Flow) else Flow(peclet)
    measure = settings(radius, order, cond_max)
    build = SPHSettings(h=h) if m.settings_type is SPHSettings else measure
    model = ParticleModel(m, flow, build, measure, moving=moving, material=None if moving else material,
                          stabilise=stabilise)
    mover = Mover(flow)
    if regulariser is None and remesh_every > 0:
        regulariser = Reset(every=remesh_every, radius=radius)
    if regulariser is not None:
        regulariser.fit = MomentFit(model.n_moments, order)
        regulariser.support = radius
        regulariser.mover = mover
    if not moving:
        regulariser = None
    reuse = reuse_phases and regulariser is not None and regulariser.repeats and flow.steady
    cache = CloudCache(PhaseCache(enabled=reuse), SkinLists(skin),
                       cyclic=regulariser is not None and regulariser.every > 0 and flow.steady)
    carried = {"label": material.initial(points)} if (material is not None and moving) else {}
    start = Cloud.initial(points, carried, cache)
    return Run(model, Course(start, mover if moving else Still(), regulariser))
