"""The summary of a sweep: every case's summary part in one Dataset, one dimension per swept key.

:func:`assemble_summary` combines the parts (:func:`pipeline.cases.summary_part` of each
stored case) with ``xr.combine_nested`` along the swept keys in spec order, so
``ds.sel(method="mado", n=80)`` works, labels the coordinates from the scene's parameter
table and records the provenance (the spec's text and hash, the version, the commit).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from pipeline.provenance import git_commit, mmx_version, utc_now
from pipeline.scene import Scene
from pipeline.spec import Spec

__all__ = ["assemble_summary"]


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
