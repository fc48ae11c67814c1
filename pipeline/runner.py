"""Run a sweep: order the cases, reuse or compute each one, assemble ``summary.nc``.

:func:`run_case` is the unit of work: a top-level, picklable function of plain data
(scene name, parameter dict) returning an :class:`xarray.Dataset`, so cases can later be
shipped to Dask workers unchanged.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import xarray as xr

from pipeline.provenance import git_commit, mmx_version, utc_now
from pipeline.scene import Scene
from pipeline.scenes import SCENES
from pipeline.spec import Case, Spec
from pipeline.store import (case_attrs, case_path, ensure_writable, read_case,
                            remove_stale_tmp, write_atomic)

__all__ = ["SceneError", "run_case", "order_cases", "summary_part", "assemble_summary",
           "run_sweep", "SweepResult", "default_out"]

_CACHES: dict[str, dict] = {}


class SceneError(RuntimeError):
    """A scene returned something the pipeline cannot store (a bug in the scene)."""


def run_case(scene_name: str, case: dict[str, Any]) -> xr.Dataset:
    """Compute one case: ``SCENES[scene_name].run(case, cache)`` plus metadata.

    The result carries CF ``units``/``long_name`` on every variable (from the scene's
    table or :data:`pipeline.variables.VARIABLES`) and the case attributes
    (:func:`pipeline.store.case_attrs`) identifying it. ``cache`` is a per-process dict
    per scene.
    """
    scene = SCENES[scene_name]
    params = dict(case)
    ds = scene.run(dict(params), _CACHES.setdefault(scene_name, {}))
    if not isinstance(ds, xr.Dataset):
        raise SceneError(f"scene {scene_name!r}: run() returned {type(ds).__name__}, "
                         "not an xarray.Dataset")
    clash = [d for d in [*ds.dims, *ds.variables] if d in scene.params]
    if clash:
        raise SceneError(f"scene {scene_name!r}: result uses parameter name(s) "
                         f"{sorted(set(map(str, clash)))} as dims/variables")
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
    ds.attrs = case_attrs(scene_name, params, scene.version)
    return ds


def order_cases(spec: Spec, cases: list[Case]) -> list[Case]:
    """Stable order in which cases with equal swept ``share_keys`` values are consecutive."""
    keys = [k for k in spec.scene_obj.share_keys if k in spec.sweep]
    pos = {k: spec.dims.index(k) for k in keys}
    return sorted(cases, key=lambda c: tuple(c.index[pos[k]] for k in keys))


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


def _coord_attrs(scene: Scene, key: str) -> dict[str, str]:
    p = scene.params[key]
    attrs = {"long_name": p.doc or key}
    if p.units:
        attrs["units"] = p.units
    return attrs


def _json_attr(obj: Any) -> str:
    return json.dumps(obj, sort_keys=False)


def assemble_summary(spec: Spec, parts: dict[tuple[int, ...], xr.Dataset]) -> xr.Dataset:
    """Combine per-case summary parts into one Dataset, one dimension per swept key in
    spec order, so ``ds.sel(method="mado", n=80)`` works."""
    scene = spec.scene_obj
    keys = list(spec.dims)
    if not keys:
        ds = parts[()]
    else:
        def nest(prefix: tuple[int, ...]) -> Any:
            depth = len(prefix)
            if depth == len(keys):
                part = parts[prefix]
                return part.expand_dims({k: [spec.sweep[k][i]] for k, i in zip(keys, prefix)})
            return [nest(prefix + (i,)) for i in range(len(spec.sweep[keys[depth]]))]

        ds = xr.combine_nested(nest(()), concat_dim=keys, data_vars="all", coords="different",
                               compat="equals", join="outer", combine_attrs="drop_conflicts")
        ds = ds.transpose(*keys, ...)
        for k in keys:
            ds[k].attrs = _coord_attrs(scene, k)
    ds.attrs = {
        "title": spec.name,
        "description": spec.description,
        "scene": spec.scene,
        "scene_version": str(scene.version),
        "conventions": scene.conventions,
        "spec": spec.text,
        "spec_path": str(Path(spec.path).resolve()) if spec.path else "",
        "spec_sha256": spec.sha256,
        "swept_keys": _json_attr(keys),
        "fixed_params": _json_attr(spec.fixed),
        "n_cases": np.int64(spec.n_cases),
        "mmx_version": mmx_version(),
        "git_commit": git_commit(),
        "date": utc_now(),
    }
    return ds


def default_out(spec: Spec) -> Path:
    """Default run folder ``results/runs/<name>/`` (relative to the working directory)."""
    return Path("results") / "runs" / spec.name


@dataclass
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes:
        summary: the assembled summary (as written to ``summary_path``).
        out_dir, summary_path: where it was written.
        computed, reused: case ids computed in this call / taken from existing files.
        messages: notes such as recomputed corrupted files.
    """

    summary: xr.Dataset
    out_dir: Path
    summary_path: Path
    computed: list[str] = field(default_factory=list)
    reused: list[str] = field(default_factory=list)
    messages: list[str] = field(default_factory=list)


ProgressFn = Callable[[int, int, Case, bool], None]
"""``progress(done, total, case, reused)``; called once with ``done=0`` before the first case."""


def run_sweep(spec: Spec, out: str | Path | None = None, *,
              progress: ProgressFn | None = None,
              log: Callable[[str], None] | None = None) -> SweepResult:
    """Run every case of ``spec`` not already stored under ``out`` and write the summary.

    Each finished case is written atomically to ``out/cases/<case_id>.nc`` so an
    interrupted sweep resumes where it stopped; stored cases are reused only if their
    recorded parameters and scene version match (else, or if unreadable, recomputed with
    a message). The summary is always assembled from the stored case files, so a resumed
    sweep gives the same summary as an uninterrupted one.

    Raises :class:`pipeline.store.OutputError` if ``out`` cannot be written.
    """
    scene = spec.scene_obj
    out_dir = Path(out) if out is not None else default_out(spec)
    ensure_writable(out_dir)
    cases_dir = ensure_writable(out_dir / "cases")
    messages: list[str] = []

    def note(msg: str) -> None:
        messages.append(msg)
        if log:
            log(msg)

    for p in remove_stale_tmp(cases_dir):
        note(f"removed unfinished temporary file {p}")

    cases = order_cases(spec, spec.cases())
    if progress:
        progress(0, len(cases), cases[0], False)
    parts: dict[tuple[int, ...], xr.Dataset] = {}
    computed, reused = [], []
    for i, case in enumerate(cases):
        path = case_path(out_dir, case)
        got = read_case(path, case, scene.version)
        if got.dataset is None:
            if got.reason:
                note(got.reason)
            write_atomic(run_case(spec.scene, case.params), path)
            got = read_case(path, case, scene.version)
            if got.dataset is None:  # pragma: no cover - the file was just written
                raise SceneError(f"cannot read back {path}: {got.reason}")
            computed.append(case.id)
            was_reused = False
        else:
            reused.append(case.id)
            was_reused = True
        parts[case.index] = summary_part(got.dataset, scene)
        if progress:
            progress(i + 1, len(cases), case, was_reused)

    summary = assemble_summary(spec, parts)
    summary_path = write_atomic(summary, out_dir / "summary.nc")
    return SweepResult(summary, out_dir, summary_path, computed, reused, messages)
