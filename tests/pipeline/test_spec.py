"""Spec loader: valid specs, every class of bad spec, and property-based robustness."""
from __future__ import annotations

import datetime as dt
import hashlib
import json
import math
import re

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import TOY_SPEC
from pipeline.runner import order_cases
from pipeline.registry import SCENES
from pipeline.spec import Spec, SpecError, canonical_json, case_id, load_spec, parse_spec, spec_from_dict


def test_valid_spec_resolves_defaults_and_cases(toy_spec):
    spec = load_spec(toy_spec)
    assert spec.name == "toyrun" and spec.scene == "toy"
    assert spec.sweep == {"method": ("plus", "times"), "a": (1, 2, 4, 8)}
    assert spec.fixed == {"b": 0.5, "tags": ["u"]}  # tags filled from its default
    assert spec.n_cases == 8
    cases = spec.cases()
    # cartesian product in spec order, last key fastest
    assert [c.coords for c in cases[:3]] == [{"method": "plus", "a": 1},
                                             {"method": "plus", "a": 2},
                                             {"method": "plus", "a": 4}]
    # the case dict is the full resolved parameter set, in declaration order
    assert list(cases[0].params) == ["method", "a", "b", "tags"]
    assert cases[0].params == {"method": "plus", "a": 1, "b": 0.5, "tags": ["u"]}
    assert spec.sha256 == hashlib.sha256(TOY_SPEC.encode()).hexdigest()
    assert spec.values("b") == (0.5,) and spec.values("a") == (1, 2, 4, 8)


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


def test_int_given_for_float_is_same_case():
    s1 = parse_spec(TOY_SPEC.replace("b = 0.5", "b = 2"))
    s2 = parse_spec(TOY_SPEC.replace("b = 0.5", "b = 2.0"))
    assert s1.fixed["b"] == 2.0 and isinstance(s1.fixed["b"], float)
    assert [c.id for c in s1.cases()] == [c.id for c in s2.cases()]


def test_order_cases_groups_share_keys():
    spec = parse_spec(TOY_SPEC)
    ordered = order_cases(spec, spec.cases())
    a_values = [c.params["a"] for c in ordered]
    assert a_values == [1, 1, 2, 2, 4, 4, 8, 8]  # share key a runs consecutively
    assert sorted(c.id for c in ordered) == sorted(c.id for c in spec.cases())


def test_single_case_spec_without_sweep():
    spec = parse_spec('name = "one"\nscene = "toy"\n[params]\na = 3\n')
    assert spec.dims == () and spec.n_cases == 1
    assert spec.cases()[0].params["a"] == 3


# ------------------------------------------------------------------ bad specs, by class
BASE = TOY_SPEC


def _replace(old: str, new: str) -> str:
    assert old in BASE
    return BASE.replace(old, new)


BAD_SPECS = {
    "toml syntax": (_replace("b = 0.5", "b = = 0.5"), None, "TOML syntax"),
    "unknown top-level key": ("colour = 1\n" + BASE, "colour", "Allowed"),
    "unknown sweep key": (_replace("a = [1, 2, 4, 8]", "a = [1]\nc = [1]"), "sweep.c", "Allowed"),
    "unknown params key": (BASE + "methd = 1\n", "params.methd", "Did you mean"),
    "wrong type": (_replace("b = 0.5", 'b = "half"'), "params.b", "a number"),
    "bool for int": (_replace("a = [1, 2, 4, 8]", "a = [1, true]"), "sweep.a[1]", "an integer"),
    "float for int": (_replace("a = [1, 2, 4, 8]", "a = [1.5]"), "sweep.a[0]", "an integer"),
    "unknown choice": (_replace('"times"]', '"divide"]'), "sweep.method[1]", "'plus', 'times'"),
    "impossible value": (_replace("a = [1, 2, 4, 8]", "a = [0, 1]"), "sweep.a[0]", ">= 1"),
    "negative value": (_replace("a = [1, 2, 4, 8]", "a = [-3]"), "sweep.a[0]", ">= 1"),
    "empty sweep list": (_replace("a = [1, 2, 4, 8]", "a = []"), "sweep.a", "empty"),
    "duplicate sweep value": (_replace("a = [1, 2, 4, 8]", "a = [1, 2, 2]"), "sweep.a", "twice"),
    "duplicate int/float": (_replace("b = 0.5", "").replace("a = [1, 2, 4, 8]", "a = [1]\nb = [1, 1.0]"),
                            "sweep.b", "twice"),
    "sweep value not a list": (_replace("a = [1, 2, 4, 8]", "a = 4"), "sweep.a", "list"),
    "non-sweepable swept": (_replace("a = [1, 2, 4, 8]", 'a = [1]\ntags = [["u"]]'), "sweep.tags",
                            "cannot be swept"),
    "swept and fixed": (BASE + "a = 3\n", "params.a", "both"),
    "missing required": (_replace("a = [1, 2, 4, 8]", ""), "params.a", "required"),
    "missing name": (_replace('name = "toyrun"\n', ""), "name", "missing"),
    "bad name": (_replace('name = "toyrun"', 'name = "../evil"'), "name", "letters"),
    "unknown scene": (_replace('scene = "toy"', 'scene = "nope"'), "scene", "'toy'"),
    "scene as table": (_replace("[params]", "[scene]"), None, "[params]"),
    "scene table, no scene name": (_replace('scene = "toy"\n', "").replace("[params]", "[scene]"),
                                   "scene", 'scene = "<name>"'),
    "sweep not a table": ('name = "x"\nscene = "toy"\nsweep = 3\n[params]\na = 1\n', "sweep",
                          "table"),
    "list item bad choice": (BASE + 'tags = ["w"]\n', "params.tags", "'u', 'v'"),
    "list param not a list": (BASE + 'tags = "u"\n', "params.tags", "list"),
    "nan value": (_replace("b = 0.5", "b = nan"), "params.b", "finite"),
    "inf value": (_replace("b = 0.5", "b = -inf"), "params.b", "finite"),
    "impossible combination": (_replace("b = 0.5", "b = -1.0"), "sweep", "needs b >= 0"),
    "date value": (_replace("b = 0.5", "b = 1979-05-27"), "params.b", "a number"),
}


@pytest.mark.parametrize("params, says", [
    ("output_times = [0.2, 0.1]", "must be strictly increasing; allowed: a list of integers or numbers in "
                                  "increasing order, each >= 0 (times at"),
    ("n = true", "got true (a boolean); allowed: an integer >= 4"),
    ('label = "cube"', "unknown choice 'cube'; allowed: one of false, true, 'layer', 'disk'"),
    ("moving = 1", "got 1 (an integer); allowed: true or false"),
])
def test_convection_spec_errors_read_as_sentences_and_spell_booleans_as_toml(params, says):
    """Words were missing ("a list of integers or numbers an increasing list of times"), and
    booleans must read as a spec writes them (true, false), never Python's True, False."""
    with pytest.raises(SpecError) as info:
        parse_spec(f'name = "x"\nscene = "convection"\n[params]\n{params}\n', path="e.toml")
    msg = str(info.value)
    assert says in msg, msg
    assert not re.search(r"\b(True|False)\b", msg), msg


@pytest.mark.parametrize("params, says", [
    ('targets = ["fq"]', "; allowed: a list of strings naming targets such as 'fx'"),
    ('function = "cos"', "unknown function 'cos'; allowed: a string 'sinsin' or 'poly:D' (D a whole number"),
])
def test_derivatives_spec_errors_say_what_is_allowed_once_and_in_words(params, says):
    with pytest.raises(SpecError) as info:
        parse_spec(f'name = "x"\nscene = "derivatives"\n[params]\n{params}\n', path="e.toml")
    msg = str(info.value)
    assert says in msg and msg.count("; allowed:") == 1, msg


def test_a_misspelt_scene_gets_a_did_you_mean_as_mmx_scenes_gives():
    with pytest.raises(SpecError) as info:
        parse_spec('name = "x"\nscene = "convectoin"\n', path="e.toml")
    assert "unknown scene 'convectoin'; did you mean 'convection'? allowed: " in str(info.value)
    with pytest.raises(SpecError) as info:
        parse_spec('name = "x"\nscene = "zzz"\n', path="e.toml")
    assert "did you mean" not in str(info.value)


@pytest.mark.parametrize("case", sorted(BAD_SPECS), ids=sorted(BAD_SPECS))
def test_bad_spec_class_raises_spec_error_naming_key(case, tmp_path):
    text, key, fragment = BAD_SPECS[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SpecError) as info:
        load_spec(path)
    msg = str(info.value)
    assert str(path) in msg
    if key is not None:
        assert f"'{key}'" in msg and info.value.key == key
    if fragment is not None:
        assert fragment in msg
    assert "\n" not in msg  # one paragraph


def test_a_scene_table_without_a_scene_name_says_what_the_spec_needs():
    """The draft's layout, ``[scene]`` with the fixed parameters and no ``scene = ...``."""
    text = 'name = "x"\n[sweep]\nn = [16, 24]\n[scene]\npeclet = 10.0\nmoving = true\n'
    with pytest.raises(SpecError) as info:
        parse_spec(text, path="draft.toml")
    msg = str(info.value)
    assert info.value.key == "scene" and "\n" not in msg
    assert 'scene = "<name>"' in msg and "[params]" in msg and "(here: peclet, moving)" in msg
    assert "unknown scene" not in msg and "{" not in msg  # not the table's repr
    assert all(repr(name) in msg for name in SCENES)  # the registered scenes named
    # a [scene] table that names its scene: the line to write
    with pytest.raises(SpecError, match='scene = "convection"'):
        parse_spec('name = "x"\n[scene]\nname = "convection"\npeclet = 10.0\n')


@pytest.mark.parametrize("scene, value, hint", [
    ("convection", "idosph", 'IDO-SPH is method = "mado" with moving = true'),
    ("convection", "ido-sph", 'IDO-SPH is method = "mado" with moving = true'),
    ("convection", "IDO-SPH", 'IDO-SPH is method = "mado" with moving = true'),
    ("convection", "LSQ-SPH", 'LSQ-SPH is method = "lsq" with moving = true'),
    ("convection", "lsq_fd", 'LSQ-FD is method = "lsq" with moving = false'),
    ("derivatives", "IDO_SPH", "scene 'derivatives' does not move its points"),
    ("convection", "MADO", "Did you mean 'mado'?"),  # another spelling of a choice
    ("convection", "IDO", "Did you mean 'ido'?"),
    ("convection", "madoo", "Did you mean 'mado'?"),
])
def test_an_unknown_method_gets_a_hint(scene, value, hint):
    for where in (f"[sweep]\nmethod = [{value!r}]\n", f"[params]\nmethod = {value!r}\n"):
        with pytest.raises(SpecError) as info:
            parse_spec(f'name = "x"\nscene = "{scene}"\n' + where.replace("'", '"'))
        msg = str(info.value)
        assert f"unknown choice {value!r}" in msg and hint in msg and "\n" not in msg
        if "Table" not in hint and "Did you mean" not in hint:
            assert 'Table 1 in mmx: FD = "fd"' in msg and 'MADO = "mado" on a fixed cloud' in msg


def test_a_scene_may_give_its_own_choice_hint(monkeypatch):
    monkeypatch.setattr(type(SCENES["toy"]), "choice_hint",
                        lambda self, key, value: "toy: minus is plus with b < 0" if value == "minus" else None,
                        raising=False)
    with pytest.raises(SpecError, match="toy: minus is plus with b < 0"):
        parse_spec(_replace('"times"]', '"minus"]'))
    with pytest.raises(SpecError, match="Did you mean 'times'"):  # otherwise the did-you-mean
        parse_spec(_replace('"times"]', '"timse"]'))


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(SpecError, match="file not found"):
        load_spec(tmp_path / "absent.toml")
    with pytest.raises(SpecError, match="directory"):
        load_spec(tmp_path)


def test_non_utf8_file(tmp_path):
    p = tmp_path / "latin.toml"
    p.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(SpecError, match="UTF-8"):
        load_spec(p)


def test_nothing_is_evaluated(tmp_path):
    marker = tmp_path / "pwned"
    text = _replace('name = "toyrun"', f'name = "__import__(\'os\').system(\'touch {marker}\')"')
    with pytest.raises(SpecError):
        parse_spec(text)
    assert not marker.exists()


# ------------------------------------------------------------------ property-based
SCALARS = st.one_of(
    st.integers(), st.floats(), st.booleans(), st.text(max_size=8),
    st.datetimes(), st.dates(), st.times(), st.none(),
    st.sampled_from(["plus", "times", "u", "v", "toy", "toyrun", 1, 2, 0, -1, 0.5]),
)
VALUES = st.recursive(SCALARS, lambda c: st.lists(c, max_size=4)
                      | st.dictionaries(st.text(max_size=6), c, max_size=3), max_leaves=12)
PARAM_KEYS = st.sampled_from(["method", "a", "b", "tags", "zz"]) | st.text(max_size=6)
NEAR_VALID_LISTS = st.lists(st.one_of(st.integers(-3, 10), st.floats(-2, 2),
                                      st.sampled_from(["plus", "times", "x"])), max_size=5)
DOCS = st.fixed_dictionaries({}, optional={
    "name": st.one_of(st.just("ok"), VALUES),
    "scene": st.one_of(st.just("toy"), VALUES),
    "description": VALUES,
    "sweep": st.one_of(st.dictionaries(PARAM_KEYS, st.one_of(NEAR_VALID_LISTS, VALUES), max_size=4),
                       VALUES),
    "params": st.one_of(st.dictionaries(PARAM_KEYS, VALUES, max_size=4), VALUES),
}) | st.dictionaries(st.text(max_size=8), VALUES, max_size=5) | VALUES


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(DOCS)
def test_random_documents_raise_only_spec_error(doc):
    try:
        spec = spec_from_dict(doc, path="random.toml")
    except SpecError as e:
        assert "random.toml" in str(e)
        return
    assert isinstance(spec, Spec)
    for case in spec.cases():  # a valid spec always gives hashable, JSON-able cases
        canonical_json(case.params)
        assert case.params.keys() == SCENES["toy"].params.keys()
        assert all(not (isinstance(v, float) and math.isnan(v)) for v in case.params.values())


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=200))
def test_random_text_raises_only_spec_error(text):
    try:
        parse_spec(text, path="random.toml")
    except SpecError:
        pass


@settings(max_examples=200, deadline=None)
@given(st.integers(0, len(TOY_SPEC)), st.text(max_size=6))
def test_mutated_valid_text_raises_only_spec_error(pos, insert):
    try:
        parse_spec(TOY_SPEC[:pos] + insert + TOY_SPEC[pos:], path="mutated.toml")
    except SpecError:
        pass


def test_hypothesis_strategies_cover_datetime_types():
    # the loader sees TOML's date/time types as wrong types, not crashes
    with pytest.raises(SpecError, match="params.b"):
        spec_from_dict({"name": "x", "scene": "toy", "params": {"a": 1, "b": dt.time(1, 2)}})


def test_a_case_is_frozen_typed_and_complete():
    from pipeline.registry import get_scene
    from pipeline.scene import Case
    scene = get_scene("derivatives")
    case = scene.case({"method": "mado", "n": 8, "h": 1})
    assert isinstance(case, Case) and set(case) == set(scene.params)
    assert case.n == case["n"] == 8 and case["h"] == 1.0 and isinstance(case["h"], float)
    assert isinstance(case["targets"], tuple)  # lists are frozen too
    with pytest.raises(KeyError, match="did you mean 'order'"):
        case["ordr"]
    with pytest.raises(AttributeError, match="frozen"):
        case.n = 9
    with pytest.raises(TypeError, match="frozen"):
        case["n"] = 9
    assert dict({**case, "n": 9})["n"] == 9
    with pytest.raises(KeyError, match="no parameter"):
        scene.case({"method": "mado", "nn": 8})


def test_run_case_refuses_a_parameter_the_scene_does_not_have():
    from pipeline.cases import SceneError, run_case
    with pytest.raises(SceneError, match="no parameter"):
        run_case("derivatives", {"method": "mado", "n": 8, "typo": 1})
