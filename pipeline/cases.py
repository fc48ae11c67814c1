"""The unit of work of a sweep: one case computed, checked and labelled; stored or reused.

:func:`run_case` is a top-level, picklable function of plain data (scene name, parameter
dict) returning an :class:`xarray.Dataset`, so both executors (:mod:`pipeline.executors`:
in this process or on Dask workers) run cases the same way. :func:`stored_case` and
:func:`store_case` are the one rule of reuse (a case file is reused only if its recorded
parameters and scene version match) and of writing (atomic, read back), applied by
:mod:`pipeline.runner` alone; :class:`CaseFailure` is what an executor yields for a case
that produced no result.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import xarray as xr

from pipeline.registry import SCENES
from pipeline.scene import Scene
from pipeline.points import SweepPoint
from pipeline.store import SPEC_ATTR, SPEC_PATH_ATTR, case_attrs, case_path, read_case, write_atomic

__all__ = ["SceneError", "run_case", "summary_part", "stored_case", "store_case", "CaseFailure",
           "drop_cache"]

_CACHES: dict[str, dict] = {}


def drop_cache(scene_name: str) -> None:
    """Forget this process's scene cache (e.g. when a case thread was abandoned)."""
    _CACHES.pop(scene_name, None)


class SceneError(RuntimeError):
    """A scene returned something the pipeline cannot store (a bug in the scene)."""


def run_case(scene_name: str, case: dict[str, Any]) -> xr.Dataset:
    """Compute one case: ``SCENES[scene_name].run(case, cache)`` plus metadata.

    The result carries CF ``units``/``long_name`` on every variable (from the scene's
    table or :data:`pipeline.variables.VARIABLES`) and the case attributes
    (:func:`pipeline.store.case_attrs`) identifying it. ``cache`` is a per-process dict
    per scene.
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
    ds = scene.run(typed, _CACHES.setdefault(scene_name, {}))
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


def stored_case(out_dir: Path, case: SweepPoint, scene: Scene,
                note: Callable[[str], None] | None = None) -> xr.Dataset | None:
    """The stored result of ``case`` under ``out_dir`` if it can be reused, else None
    (the reason a file was not reused, if there is one, goes to ``note``)."""
    got = read_case(case_path(out_dir, case), case, scene.version)
    if got.dataset is None and got.reason and note:
        note(got.reason)
    return got.dataset


def store_case(ds: xr.Dataset, path: Path, case: SweepPoint, scene: Scene,
                spec_name: str, spec_path: str | Path | None = None) -> xr.Dataset:
    """Write a computed case atomically and read it back (the summary is built from files).

    The file also records the spec's name (:data:`pipeline.store.SPEC_ATTR`), which
    :func:`pipeline.folders.check_out_dir` reads, and its file (``SPEC_PATH_ATTR``), which
    tells how to finish an interrupted sweep; they do not take part in reuse."""
    ds = ds.copy()
    ds.attrs[SPEC_ATTR] = spec_name
    if spec_path:
        ds.attrs[SPEC_PATH_ATTR] = str(Path(spec_path).resolve())
    write_atomic(ds, path)
    got = read_case(path, case, scene.version)
    if got.dataset is None:  # pragma: no cover - the file was just written
        raise SceneError(f"cannot read back {path}: {got.reason}")
    return got.dataset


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


