"""Experiment specs: TOML file -> validated, frozen :class:`Spec` -> its sweep points.

A spec file (read with :mod:`tomllib`; nothing in it is ever evaluated)::

    name = "fig1a"                  # names the output folder
    scene = "derivatives"
    description = "Paper Fig. 1a: error vs particle count at fixed h"
    [sweep]                         # every list is one dimension, named as its key
    method = ["lsq", "mado"]
    n = [5, 10, 20, 40, 80, 160, 320]
    [params]                        # fixed parameters; any may be listed under [sweep]
    function = "sinsin"
    targets = ["fxx", "lap"]

The fixed parameters are a ``[params]`` table: TOML does not allow ``scene`` to be both
the scene name and a table, so ``[scene]`` cannot hold them.

Every key of ``[sweep]`` and ``[params]`` must be a parameter the scene declares; the
loader checks types, choices and values, fills defaults, and any problem is a
:class:`SpecError` naming the file, the key and what is allowed.
"""
from __future__ import annotations

import difflib
import hashlib
import itertools
import math
import re
import tomllib
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

from pipeline.points import SweepPoint, canonical_json, case_hash, case_id
from pipeline.scene import Param, Scene
from pipeline.spec_values import SpecError, coerce, copy_value, first_duplicate, short, written

__all__ = ["SpecError", "Spec", "SweepPoint", "load_spec", "parse_spec", "spec_from_dict",
           "case_id", "case_hash", "canonical_json", "MAX_CASES"]

MAX_CASES = 1_000_000
TOP_LEVEL = {
    "name": "the run name (letters, digits, '_', '-', '.'; names the output folder)",
    "scene": "the scene name",
    "description": "free text",
    "sweep": "a table of lists, one dimension per key",
    "params": "a table of fixed scene parameters",
}
_NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]{0,99}$")


@dataclass(frozen=True)
class Spec:
    """A validated experiment spec.

    Attributes:
        name: run name; default output folder ``results/runs/<name>/``.
        scene: registered scene name.
        description: free text.
        sweep: ``{key: tuple of values}`` in spec order; each key is one dimension.
        fixed: every non-swept parameter, resolved (given in ``[params]`` or default).
        path: the spec file, or None for specs parsed from text.
        text: the TOML text (stored in outputs).
        sha256: sha256 of the text (UTF-8).
    """

    name: str
    scene: str
    description: str
    sweep: dict[str, tuple]
    fixed: dict[str, Any]
    path: str | None = None
    text: str = ""
    sha256: str = ""
    _scene: Scene | None = field(default=None, repr=False, compare=False)

    @property
    def scene_obj(self) -> Scene:
        """The scene the spec was handed when it was read (:func:`spec_from_dict`)."""
        if self._scene is None:
            raise ValueError(f"spec {self.name!r} was built without its scene: build it with Spec(..., "
                             f"_scene=scene) or read it with parse_spec/load_spec")
        return self._scene

    @property
    def params(self) -> dict[str, Any]:
        """Alias of :attr:`fixed`: the ``[params]`` table with defaults filled."""
        return self.fixed

    @property
    def dims(self) -> tuple[str, ...]:
        return tuple(self.sweep)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(v) for v in self.sweep.values())

    @property
    def n_cases(self) -> int:
        return math.prod(self.shape)

    @property
    def given(self) -> set[str]:
        """The keys the spec's text writes out (``[params]`` and ``[sweep]``), not taken from
        the scene's defaults."""
        try:
            data = tomllib.loads(self.text) if self.text else {}
        except tomllib.TOMLDecodeError:  # pragma: no cover - a loaded spec parsed already
            data = {}
        return set(data.get("params", {})) | set(data.get("sweep", {})) | set(self.sweep)

    def values(self, key: str) -> tuple:
        """All values ``key`` takes in this spec: the swept list or ``(fixed value,)``."""
        if key in self.sweep:
            return self.sweep[key]
        return (self.fixed[key],)

    def iter_cases(self) -> Iterator[SweepPoint]:
        """The sweep's points in cartesian-product order (last swept key fastest)."""
        keys = self.dims
        for index in itertools.product(*(range(n) for n in self.shape)):
            coords = {k: self.sweep[k][i] for k, i in zip(keys, index)}
            params = {**self.fixed, **coords}
            params = {k: params[k] for k in self.scene_obj.params}  # declaration order
            yield SweepPoint(case_id(self.scene, params), index, coords, params, self.scene)

    def cases(self) -> list[SweepPoint]:
        return list(self.iter_cases())


# ----------------------------------------------------------------------------- loading
def load_spec(path: str | Path) -> Spec:
    """Read and validate a spec file. Raises :class:`SpecError` only."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise SpecError("file not found", path=path) from None
    except IsADirectoryError:
        raise SpecError("is a directory, not a spec file", path=path) from None
    except OSError as e:
        raise SpecError(f"cannot read the file ({e.strerror or e})", path=path) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise SpecError(f"not UTF-8 text ({e.reason} at byte {e.start})", path=path) from None
    return parse_spec(text, path=str(path))


def parse_spec(text: str, path: str | None = None) -> Spec:
    """Parse and validate TOML text. Raises :class:`SpecError` only."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        hint = ""
        if re.search(r"^\s*\[\s*scene\s*\]", text, re.M):
            hint = (" Fixed parameters go under [params]: TOML does not allow `scene` to "
                    "be both the scene name and a [scene] table.")
        raise SpecError(f"TOML syntax error: {e}.{hint}", path=path) from None
    except (ValueError, RecursionError) as e:
        raise SpecError(f"TOML syntax error: {e}", path=path) from None
    return spec_from_dict(data, path=path, text=text)


def _suggest(key: str, allowed: list[str]) -> str:
    close = difflib.get_close_matches(key, allowed, n=1)
    return f" Did you mean {close[0]!r}?" if close else ""


def spec_from_dict(data: Any, path: str | None = None, text: str = "", scenes: Mapping[str, Scene] | None = None
                   ) -> Spec:
    """Validate a parsed TOML document; the spec is handed its scene, looked up in
    ``scenes`` (default: the registry, :data:`pipeline.registry.SCENES`). Raises
    :class:`SpecError` only."""
    if scenes is None:
        from pipeline.registry import SCENES as scenes

    def err(msg: str, key: str | None = None) -> SpecError:
        return SpecError(msg, path=path, key=key)

    if not isinstance(data, dict):
        raise err("the document must be a TOML table")
    _check_top_level(data, scenes, err)
    name = data.get("name")
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise err(f"{'missing' if name is None else 'bad value ' + short(name)}; "
                  f"allowed: {TOP_LEVEL['name']}, at most 100 characters", key="name")
    scene = _scene_of(data.get("scene"), scenes, err)
    description = data.get("description", "")
    if not isinstance(description, str):
        raise err(f"must be a string, got {short(description)}", key="description")
    sweep_in = data.get("sweep", {})
    if not isinstance(sweep_in, dict):
        raise err("must be a table ([sweep]) of lists", key="sweep")
    fixed_in = data.get("params", {})
    if not isinstance(fixed_in, dict):
        raise err("must be a table ([params]) of fixed parameter values", key="params")
    sweep = _swept(sweep_in, scene, err, path)
    fixed = _fixed(fixed_in, sweep, scene, err, path)
    n_cases = math.prod(len(v) for v in sweep.values())
    if n_cases > MAX_CASES:
        raise err(f"the sweep has {n_cases} cases; at most {MAX_CASES} are allowed",
                  key="sweep")
    spec = Spec(name=name, scene=scene.name, description=description, sweep=sweep,
                fixed=fixed, path=None if path is None else str(path), text=text,
                sha256=hashlib.sha256(text.encode()).hexdigest(), _scene=scene)
    _check_cases(spec, scene, err)
    return spec


def _check_top_level(data: dict, scenes: Mapping[str, Scene], err) -> None:
    for k in data:
        if k not in TOP_LEVEL:
            hint = ""
            if isinstance(k, str) and any(k in s.params for s in scenes.values()):
                hint = " Scene parameters go under [sweep] or [params]."
            raise err(f"unknown top-level key. Allowed: {', '.join(TOP_LEVEL)}."
                      f"{_suggest(str(k), list(TOP_LEVEL))}{hint}", key=str(k))


def _scene_of(scene_name: Any, scenes: Mapping[str, Scene], err) -> Scene:
    """The scene a spec names (a ``[scene]`` table, a misspelt or missing name refused)."""
    choices = ", ".join(repr(s) for s in sorted(scenes)) or "(none registered)"
    if isinstance(scene_name, dict):
        named = [v for k, v in scene_name.items() if k in ("name", "scene") and v in scenes]
        keys = [k for k in scene_name if k not in ("name", "scene")]
        raise err(f"this spec has a [scene] table and no scene name. It needs the line "
                  f'scene = "{named[0] if named else "<name>"}" at the top (before any table; '
                  f"registered scenes: {choices}) and the fixed parameters in a [params] "
                  f"table{' (here: ' + ', '.join(keys) + ')' if keys else ''}: rename "
                  "[scene] to [params]. TOML does not allow `scene` to be both the scene "
                  "name and a table.", key="scene")
    if not isinstance(scene_name, str) or scene_name not in scenes:
        what = "missing" if scene_name is None else f"unknown scene {short(scene_name)}"
        close = difflib.get_close_matches(scene_name, sorted(scenes), n=1) if isinstance(scene_name, str) else []
        hint = f"; did you mean {close[0]!r}?" if close else ";"
        raise err(f"{what}{hint} allowed: {choices}", key="scene")
    return scenes[scene_name]


def _param(scene: Scene, k, key: str, err) -> Param:
    p = scene.params.get(k)
    if p is None:
        declared = list(scene.params)
        raise err(f"not a parameter of scene {scene.name!r}. Allowed: "
                  f"{', '.join(declared)}.{_suggest(str(k), declared)}", key=key)
    return p


def _swept(sweep_in: dict, scene: Scene, err, path) -> dict[str, tuple]:
    """The ``[sweep]`` lists, each value checked, none empty or repeated."""
    sweep: dict[str, tuple] = {}
    for k, values in sweep_in.items():
        key = f"sweep.{k}"
        p = _param(scene, k, key, err)
        if not p.sweepable:
            raise err(f"{k!r} cannot be swept ({p.doc or 'list-valued'}); give it under "
                      f"[params] as {p.allowed()}", key=key)
        if not isinstance(values, list):
            raise err(f"must be a list of values, e.g. {k} = [{short(values)}]; "
                      f"each value {p.allowed()}", key=key)
        if not values:
            raise err(f"empty list; give at least one value, {p.allowed()}", key=key)
        out = [coerce(p, v, f"{key}[{i}]", path, scene) for i, v in enumerate(values)]
        dup = first_duplicate(out)
        if dup is not None:
            raise err(f"value {short(dup)} is listed twice; each value of a sweep list "
                      f"must be distinct", key=key)
        sweep[k] = tuple(out)
    return sweep


def _fixed(fixed_in: dict, sweep: dict, scene: Scene, err, path) -> dict[str, Any]:
    """The ``[params]`` values checked, and the defaults of everything not given, in the
    scene's declaration order."""
    fixed: dict[str, Any] = {}
    for k, v in fixed_in.items():
        key = f"params.{k}"
        p = _param(scene, k, key, err)
        if k in sweep:
            raise err(f"{k!r} is given both under [sweep] and [params]; keep one", key=key)
        fixed[k] = coerce(p, v, key, path, scene)
    for k, p in scene.params.items():
        if k in sweep or k in fixed:
            continue
        if p.required:
            raise err(f"required parameter of scene {scene.name!r} is missing; give it "
                      f"under [params] or [sweep]: {p.allowed()}"
                      f"{' (' + p.doc + ')' if p.doc else ''}", key=f"params.{k}")
        fixed[k] = copy_value(p.default)
    return {k: fixed[k] for k in scene.params if k in fixed}


def _check_cases(spec: Spec, scene: Scene, err) -> None:
    """Every case's combination of values, as the scene judges it."""
    for case in spec.iter_cases():
        try:
            problem = scene.check_case(dict(case.params))
        except Exception as e:  # a scene check must not crash the loader
            problem = f"the scene's consistency check failed ({type(e).__name__}: {e})"
        if problem:
            keys = ", ".join(f"{k}={written(v)}" for k, v in case.coords.items())
            raise err(f"impossible combination{' at ' + keys if keys else ''}: {problem}",
                      key="sweep" if case.coords else "params")


def drop_unavailable(spec: Spec) -> tuple[Spec, list[str]]:
    """``spec`` without the swept values the scene cannot run on this machine, and why.

    A value is unavailable when :meth:`Scene.unavailable_value` names a reason (e.g. an
    optional peer package that is not installed): its cases are skipped, with a message,
    instead of failing. Raises :class:`SpecError` if a fixed parameter, or every value of
    a swept key, is unavailable (nothing could run).
    """
    scene = spec.scene_obj
    notes: list[str] = []
    sweep: dict[str, tuple] = {}
    for key, values in spec.sweep.items():
        keep = []
        for v in values:
            why = scene.unavailable_value(key, v)
            if why:
                notes.append(f"skipping the cases with {key} = {written(v)}: {why}")
            else:
                keep.append(v)
        if not keep:
            raise SpecError(f"no value of {key!r} can run here: {'; '.join(notes)}", path=spec.path, key=key)
        sweep[key] = tuple(keep)
    for key, v in spec.fixed.items():
        why = scene.unavailable_value(key, v)
        if why:
            raise SpecError(f"{key} = {written(v)} cannot run here: {why}", path=spec.path, key=key)
    if not notes:
        return spec, notes
    return dataclasses.replace(spec, sweep=sweep), notes
