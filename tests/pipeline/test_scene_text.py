"""The text of ``mmx scenes`` (pipeline.scene_text): plain text, defaults as TOML values."""
from __future__ import annotations

import re

import numpy as np
import pytest

from support.cli import mmx


def test_plain_text_strips_rst_markup():
    from pipeline.cli import plain_text

    assert plain_text("Scene ``x``: see :func:`~pipeline.spec.load_spec`, "
                      ":class:`the spec <pipeline.spec.Spec>` and `y`") == \
        "Scene x: see load_spec, the spec and y"


def test_scenes_list_is_plain_text():
    from pipeline.registry import SCENES

    res = mmx("scenes")
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert [line.split(":")[0] for line in lines] == sorted(SCENES)
    assert "derivatives: accuracy of derivative operators on (jittered) points" in res.output
    assert "`" not in res.output and "Scene " not in res.output


@pytest.mark.parametrize("name", ["derivatives", "convection", "stability", "toy"])
def test_scene_help_gives_defaults_as_toml_values(name):
    import tomllib

    from pipeline.registry import SCENES

    res = mmx("scenes", name)
    assert res.exit_code == 0, res.output
    assert "`" not in res.output
    assert not re.search(r"\b(True|False)\b", res.output)
    params_text = res.output.split("\n", 1)[1]  # below the scene's own description
    assert not re.search(r"'[^'\s]+'", params_text)  # strings in TOML's double quotes
    for p in SCENES[name].params.values():
        if p.required:
            assert f"\n  {p.name} (required)" in res.output
            continue
        m = re.search(rf"^  {re.escape(p.name)} = (.*?)(   \(not sweepable.*)?$", res.output, re.M)
        assert m, (p.name, res.output)
        value = tomllib.loads(f"x = {m.group(1)}")["x"]  # TOML reads back the default
        assert value == p.default and type(value) is type(p.default), (p.name, m.group(1))
        if isinstance(value, list):
            assert [type(v) for v in value] == [type(v) for v in p.default]


def test_scene_help_shows_toml_spelling_of_examples():
    res = mmx("scenes", "derivatives")
    assert '  targets = ["fxx", "lap"]' in res.output
    assert '  method = "lsq"' in res.output and '"fd", "ido", "lsq"' in res.output
    assert "  noise = 0.2\n" in res.output
    res = mmx("scenes", "convection")
    assert "  moving = true\n" in res.output and "  dt = 0.0\n" in res.output and "  dt_tol = 1.5e-05\n" in res.output


def test_scene_help_explains_poly_d():
    from mmsph_core.fields import Polynomial, make_field

    res = mmx("scenes", "derivatives")
    line = next(x for x in res.output.splitlines() if '"poly:D"' in x and "test field" in x)
    assert "total degree D" in line and "exactness" in line and "seed" in line
    f = make_field("poly:3", 2, seed=1)  # what the doc says it is
    assert isinstance(f, Polynomial) and f.alphas.sum(axis=1).max() == 3
    assert f.center == 0.5 and np.all(np.abs(f.coef[f.alphas.sum(axis=1) == 3]) >= 0.5)
