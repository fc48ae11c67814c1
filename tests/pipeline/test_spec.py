"""Spec loader (pipeline.spec): valid specs, every class of bad spec, values that cannot run here
skipped, and property-based robustness."""
from __future__ import annotations

import datetime as dt
import hashlib
import math

import numpy as np
import pytest
import xarray as xr
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline import peers
from pipeline.cli import app
from pipeline.registry import SCENES
from pipeline.spec import Spec, SpecError, canonical_json, load_spec, parse_spec, spec_from_dict

from support.cli import runner
from support.specs import BAD_SPECS, _replace
from support.toy import TOY_SPEC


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


def test_int_given_for_float_is_same_case():
    s1 = parse_spec(TOY_SPEC.replace("b = 0.5", "b = 2"))
    s2 = parse_spec(TOY_SPEC.replace("b = 0.5", "b = 2.0"))
    assert s1.fixed["b"] == 2.0 and isinstance(s1.fixed["b"], float)
    assert [c.id for c in s1.cases()] == [c.id for c in s2.cases()]


def test_single_case_spec_without_sweep():
    spec = parse_spec('name = "one"\nscene = "toy"\n[params]\na = 3\n')
    assert spec.dims == () and spec.n_cases == 1
    assert spec.cases()[0].params["a"] == 3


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


SPEC = """
name = "peer"
scene = "derivatives"
[sweep]
method = {methods}
n = [12, 16]
[params]
noise = 0.2
order = 4
targets = ["fxx", "lap"]
"""


def test_unavailable_peer_is_skipped_with_a_message(tmp_path, monkeypatch):
    monkeypatch.setattr(peers, "have_pycompadre", lambda: False)
    spec = tmp_path / "s.toml"
    spec.write_text(SPEC.format(methods='["lsq", "pycompadre"]'))
    res = runner.invoke(app, ["sweep", str(spec), "--out", str(tmp_path / "run")])
    assert res.exit_code == 0, res.output
    assert "skipping the cases with method = 'pycompadre'" in res.output
    assert "pip install -e '.[peers]'" in res.output
    ds = xr.open_dataset(tmp_path / "run" / "summary.nc")
    assert list(ds["method"].values) == ["lsq"]
    assert np.all(np.isfinite(ds["err_fxx"].values))
    val = runner.invoke(app, ["validate", str(spec)])
    assert val.exit_code == 0 and "will be skipped" in val.output


def test_only_unavailable_values_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setattr(peers, "have_pycompadre", lambda: False)
    spec = tmp_path / "s.toml"
    spec.write_text(SPEC.format(methods='["pycompadre"]'))
    res = runner.invoke(app, ["sweep", str(spec), "--out", str(tmp_path / "run")])
    assert res.exit_code == 2
    assert "method" in res.output and "pycompadre is not installed" in res.output
    assert "Traceback" not in res.output
    assert not (tmp_path / "run").exists()
