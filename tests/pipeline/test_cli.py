"""The ``mmx`` application and its small commands (pipeline.cli): help, ``validate``, bad and
random specs, ``--version``, and what importing the CLI loads. On the toy scene of
conftest.py."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from support.cli import mmx
from support.specs import BAD_SPECS
from support.toy import TOY_SPEC


# ------------------------------------------------------------------ help and validate
@pytest.mark.parametrize("cmd", ["sweep", "validate", "plot", "check", "table", "scenes"])
def test_each_command_has_help(cmd):
    res = mmx(cmd, "--help")
    assert res.exit_code == 0 and "Usage" in res.output


def test_validate_prints_case_count_and_warnings(tmp_path):
    spec = tmp_path / "w.toml"
    spec.write_text(TOY_SPEC + 'tags = ["u", "v"]\n')
    res = mmx("validate", spec)
    assert res.exit_code == 0, res.output
    assert "8 cases" in res.output
    assert "warning: times cannot give v: err_v will be NaN" in res.output
    assert list(tmp_path.iterdir()) == [spec]  # nothing written


@pytest.mark.parametrize("case", sorted(BAD_SPECS), ids=sorted(BAD_SPECS))
@pytest.mark.parametrize("cmd", ["validate", "sweep"])
def test_bad_spec_exits_2_names_key_writes_nothing(cmd, case, tmp_path):
    text, key, _ = BAD_SPECS[case]
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    out = tmp_path / "out"
    res = mmx(cmd, spec, *(["--out", out] if cmd == "sweep" else []))
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output
    assert str(spec) in res.output
    if key is not None:
        assert f"'{key}'" in res.output
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_missing_spec_file_exits_2(tmp_path):
    res = mmx("validate", tmp_path / "nope.toml")
    assert res.exit_code == 2 and "file not found" in res.output and "Traceback" not in res.output


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(v)


CELL = st.one_of(st.integers(-2**63, 2**63 - 1), st.floats(), st.booleans(), st.text(max_size=5),
                 st.sampled_from(["plus", "times", "u", "toy"]))
TABLE = st.dictionaries(st.sampled_from(["method", "a", "b", "tags", "q"]),
                        st.one_of(CELL, st.lists(CELL, max_size=3)), max_size=4)


@settings(max_examples=40, deadline=None)
@given(name=st.one_of(st.just("ok"), CELL), scene=st.one_of(st.just("toy"), CELL),
       sweep_t=TABLE, params_t=TABLE)
def test_random_specs_via_cli_exit_0_or_2_without_traceback(name, scene, sweep_t, params_t):
    import tempfile

    lines = [f"name = {_toml_value(name)}", f"scene = {_toml_value(scene)}", "[sweep]"]
    lines += [f"{k} = {_toml_value(v)}" for k, v in sweep_t.items()]
    lines += ["[params]"] + [f"{k} = {_toml_value(v)}" for k, v in params_t.items()]
    with tempfile.TemporaryDirectory() as d:
        spec = Path(d) / "r.toml"
        spec.write_text("\n".join(lines) + "\n")
        res = mmx("validate", spec)
    assert res.exit_code in (0, 2), res.output
    assert "Traceback" not in res.output
    if res.exit_code == 2:
        assert "invalid spec" in res.output


# ------------------------------------------------------------------ version and scenes
def test_version_prints_mmx_and_the_package_version():
    from pipeline.provenance import mmx_version

    res = mmx("--version")
    assert res.exit_code == 0, res.output
    assert res.output == f"mmx {mmx_version()}\n"


HEAVY = ("xarray", "netCDF4", "dask", "distributed", "matplotlib", "pandas", "scipy", "numba",
         "pipeline.registry", "pipeline.store")


def test_help_and_version_import_neither_xarray_nor_the_scenes():
    """`mmx --help` and `mmx --version` take a fraction of a second: importing the CLI, and
    running either, loads none of the heavy modules; `import pipeline` before xarray still
    gives ds.mmx once xarray is imported."""
    import subprocess
    import sys

    program = f"""
import sys
import pipeline.cli
from typer.testing import CliRunner
after_import = sorted(m for m in {HEAVY!r} if m in sys.modules)
for args in (["--version"], ["--help"], ["sweep", "--help"], ["table", "--help"]):
    assert CliRunner().invoke(pipeline.cli.app, args).exit_code == 0, args
after_help = sorted(m for m in {HEAVY!r} if m in sys.modules)
import xarray as xr
print(after_import, after_help, hasattr(xr.Dataset, "mmx"))
"""
    root = Path(__file__).resolve().parents[2]
    res = subprocess.run([sys.executable, "-c", program], cwd=root, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["[]", "[]", "True"], res.stdout
