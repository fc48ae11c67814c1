"""The unit of work of a sweep: one case computed, checked and labelled.

:func:`run_case` is a top-level, picklable function of plain data (scene name, parameter
dict, and the scene cache its caller keeps) returning an :class:`xarray.Dataset`, so both
executors (:mod:`pipeline.executors`: in this process or on Dask workers) run cases the
same way; :func:`summary_part` is what of a case goes into the summary; :class:`CaseFailure`
is what an executor yields for a case that produced no result. Storing and reusing case
files is the run folder's (:class:`pipeline.folders.RunFolder`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import xarray as xr

from pipeline.points import SweepPoint
from pipeline.registry import SCENES
from pipeline.scene import Scene
from pipeline.store import case_attrs

__all__ = ["SceneError", "run_case", "summary_part", "CaseFailure"]

class SceneError(RuntimeError):
    """A scene returned something the pipeline cannot store (a bug in the scene)."""


def run_case(scene_name: str, case: dict[str, Any], cache: dict | None = None) -> xr.Dataset:
    """Compute one case: ``SCENES[scene_name].run(case, cache)`` plus metadata.

    The result carries CF ``units``/``long_name`` on every variable (from the scene's
    table or :data:`pipeline.variables.VARIABLES`) and the case attributes
    (:func:`pipeline.store.case_attrs`) identifying it. ``cache``: what consecutive cases
    of the scene may share (the executor keeps one per scene; None: nothing shared).
    """
    if scene_name not in SCENES:
        raise SceneError(f"scene {scene_name!r} is not registered in this process "
                         f"(registered: {', '.join(sorted(SCENES)) or 'none'}); a Dask "
                         "worker needs mmx installed and the same MMX_EXTRA_SCENES as the "
                         "client")
    scene = SCENES[scene_name]
    try:
        typed = scene.case(case)
    except KeyError as e:
        raise SceneError(e.args[0]) from None
    ds = scene.run(typed, {} if cache is None else cache)
    if not isinstance(ds, xr.Dataset):
        raise SceneError(f"scene {scene_name!r}: run() returned {type(ds).__name__}, "
                         "not an xarray.Dataset")
    clash = [d for d in [*ds.dims, *ds.variables] if d in scene.params]
    if clash:
        names = sorted(set(map(str, clash)))
        raise SceneError(f"scene {scene_name!r}: result uses the parameter name{'s' if len(names) > 1 else ''} "
                         f"{names} as dims/variables")
    ds = ds.copy()
    for name, var in ds.variables.items():
        meta = scene.meta(str(name))
        if meta is None:
            if name in ds.data_vars:
                raise SceneError(
                    f"scene {scene_name!r}: variable {name!r} has no metadata; declare "
                    "it in the scene's `variables` or in pipeline.variables.VARIABLES")
            continue
        var.attrs.setdefault("units", meta.units)
        var.attrs.setdefault("long_name", meta.long_name)
    # the scene's own attributes (e.g. a blow-up diagnostic) stay; the identifying ones win
    ds.attrs = {**ds.attrs, **case_attrs(scene_name, dict(case), scene.version)}
    return ds


def summary_part(ds: xr.Dataset, scene: Scene) -> xr.Dataset:
    """The variables of a case result that go into the summary: those whose dims are a
    subset of ``scene.summary_dims`` (scalars always)."""
    allowed = set(scene.summary_dims)
    keep = [v for v in ds.data_vars if set(ds[v].dims) <= allowed]
    part = ds[keep]
    drop = [c for c in part.coords if not set(part[c].dims) <= allowed]
    part = part.drop_vars(drop).drop_encoding()
    part.attrs = {}
    return part


@dataclass
class CaseFailure:
    """A case of a distributed sweep that produced no result.

    Attributes:
        case: the case.
        error: ``"ExceptionType: message"`` (one line).
        where: innermost frame of the worker's traceback (``file:line in function``), if known.
    """

    case: SweepPoint
    error: str
    where: str = ""

    def describe(self) -> str:
        loc = f" (at {self.where})" if self.where else ""
        return f"case {self.case.id} ({self.case.label()}): {self.error}{loc}"


