"""The points of a sweep and their ids (pipeline.points): the id is a short sha256 of the
canonical JSON, and every parameter of every scene is part of it."""
from __future__ import annotations

import hashlib
import json

import pytest

from pipeline.registry import SCENES
from pipeline.spec import Spec, case_id, load_spec


def test_case_id_is_short_sha256_of_canonical_json(toy_spec):
    case = load_spec(toy_spec).cases()[5]
    payload = json.dumps({"scene": "toy", "params": case.params}, sort_keys=True,
                         separators=(",", ":"))
    assert case.id == hashlib.sha256(payload.encode()).hexdigest()[:16]
    assert case.id == case_id("toy", dict(reversed(list(case.params.items()))))
    other = dict(case.params, b=0.25)
    assert case_id("toy", other) != case.id
    assert len({c.id for c in load_spec(toy_spec).cases()}) == 8


def _another_value(p, current=None):
    """A value of parameter ``p`` other than ``current`` (None: a first value), from its
    type and choices."""
    default = current
    if list in p.types:
        items = list(default or [])
        if p.choices is not None:
            spare = [c for c in p.choices if c not in items]
            return items + spare[:1] if spare else items[:-1]
        item_types = p.item_type if isinstance(p.item_type, tuple) else (p.item_type,)
        if str in item_types:
            return items + ["x" + "".join(map(str, items))]
        return items + [max(items, default=0) + 1]
    if p.choices is not None:
        return next(c for c in p.choices if not (c == default and type(c) is type(default)))
    if bool in p.types and isinstance(default, bool):
        return not default
    if int in p.types:
        return (default or 0) + 1
    if float in p.types:
        return (default or 0.0) + 0.5
    return (default or "") + "x"


def _base_params(scene) -> dict:
    return {k: (_another_value(p) if p.required else p.default) for k, p in scene.params.items()}



@pytest.mark.parametrize("name", sorted(SCENES))
def test_every_parameter_of_every_scene_is_part_of_the_case_id(name):
    """Two cases that differ in one parameter (any: seed, a tolerance, a list) never share
    a case file: the id through the spec's sweep points, and case_id itself, change."""
    scene = SCENES[name]
    base = _base_params(scene)

    def point_id(params):
        spec = Spec(name="ids", scene=name, description="", sweep={}, fixed=params, _scene=scene)
        (point,) = spec.cases()
        return point.id

    ids = {point_id(base)}
    assert ids == {case_id(name, base)}
    for key, p in scene.params.items():
        changed = dict(base, **{key: _another_value(p, base[key])})
        assert changed[key] != base[key] or type(changed[key]) is not type(base[key]), key
        new = point_id(changed)
        assert new not in ids, f"{name}: changing {key} ({base[key]!r} -> {changed[key]!r}) keeps the case id"
        assert case_id(name, changed) == new
        ids.add(new)
