"""The inclusion scene's options (pipeline/scenes/inclusion_options.py): the core's defaults
taken, not copied, and every impossible request a one-paragraph spec error of ``mmx sweep``
(exit code 2, no traceback, nothing written)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from mmsph_core.inclusion import SOLVERS, SteadyOptions, treatments
from pipeline.registry import SCENES
from pipeline.scenes.inclusion_options import InclusionCase

ROOT = Path(__file__).resolve().parents[3]
SCENE = SCENES["inclusion"]


def _case(**params):
    return InclusionCase.of(SCENE.case(params))


def test_zero_options_are_the_methods_own_and_the_rest_the_cores_defaults():
    core = SteadyOptions()
    for name in ("weight", "kernel", "markers", "cond_max", "sector", "conditioning"):
        assert SCENE.params[name].default == getattr(core, name), name
    opts = _case(method="lsq").method.steady_options()
    assert (opts.order, opts.h, opts.support, opts.one_sided) == (None, None, None, None)
    assert _case(method="lsq", order=3, h=1.1).method.steady_options().order == 3


@pytest.mark.parametrize("method", list(SOLVERS))
def test_auto_is_the_methods_own_treatment(method):
    assert _case(method=method).method.treatment == treatments(method)[0]
    assert _case(method=method, interface="none").method.treatment == "none"
    assert _case(method=method).problem() is None


def test_problems_of_a_case():
    assert "cannot do the interface treatment 'harmonic'; it can do: one-sided, none" in \
        _case(method="lsq", interface="harmonic").problem()
    assert "runs on the cell-centred lattice: it cannot take noise = 0.2" in _case(method="ido", noise=0.2).problem()
    assert "leaves the unit box" in _case(radius=0.3, centre_x=0.25).problem()
    assert _case(method="sph", noise=0.2).problem() is None


# ------------------------------------------------------------------ through the CLI
def _sweep(tmp_path: Path, body: str) -> subprocess.CompletedProcess:
    spec = tmp_path / "bad.toml"
    spec.write_text(f'name = "bad"\nscene = "inclusion"\n{body}\n')
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-m", "pipeline.cli", "sweep", "bad.toml"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=300)


BAD = {
    "k zero": ("[params]\nconductivity = 0.0", "params.conductivity", "value 0.0 is not allowed: must be > 0"),
    "k negative": ("[sweep]\nconductivity = [10.0, -1.0]", "sweep.conductivity[1]",
                   "value -1.0 is not allowed: must be > 0"),
    "k infinite": ("[params]\nconductivity = inf", "params.conductivity", "value inf is not a finite number"),
    "k nan": ("[params]\nconductivity = nan", "params.conductivity", "value nan is not a finite number"),
    "radius zero": ("[params]\nradius = 0.0", "params.radius", "value 0.0 is not allowed: must be > 0"),
    "circle leaves the box": ("[params]\nradius = 0.3\ncentre_x = 0.2", "params",
                              "a circle of radius 0.3 about [0.2, 0.5] leaves the unit box"),
    "circle too big": ("[sweep]\nradius = [0.25, 0.5]", "sweep",
                       "impossible combination at radius=0.5: a circle of radius 0.5 about [0.5, 0.5] leaves"),
    "treatment": ('[params]\nmethod = "mado"\ninterface = "harmonic"', "params",
                  "method 'mado' cannot do the interface treatment 'harmonic'; it can do: one-sided, none"),
    "treatment swept": ('[sweep]\nmethod = ["fd", "lsq"]\ninterface = ["harmonic"]', "sweep",
                        "impossible combination at method='lsq', interface='harmonic': method 'lsq' cannot do the "
                        "interface treatment 'harmonic'; it can do: one-sided, none"),
    "unknown treatment": ('[params]\ninterface = "mirror"', "params.interface",
                          'unknown choice "mirror"; allowed: one of "auto", "harmonic", "none", "one-sided"'),
    "noise on fd": ('[sweep]\nmethod = ["lsq", "fd"]\n[params]\nnoise = 0.2', "sweep",
                    "impossible combination at method='fd': method 'fd' runs on the cell-centred lattice: it cannot "
                    "take noise = 0.2 (give noise = 0, or a meshfree method: lsq, mado, sph)"),
    "noise on ido": ('[sweep]\nnoise = [0.0, 0.1]\n[params]\nmethod = "ido"', "sweep",
                     "method 'ido' runs on the cell-centred lattice: it cannot take noise = 0.1"),
}


@pytest.mark.parametrize("case", sorted(BAD), ids=sorted(BAD))
def test_a_bad_request_is_one_paragraph_exit_2_and_writes_nothing(tmp_path, case):
    body, key, message = BAD[case]
    res = _sweep(tmp_path, body)
    assert res.returncode == 2, (res.stdout, res.stderr)
    assert "Traceback" not in res.stderr + res.stdout
    text = res.stderr.strip()
    assert text.startswith("mmx: error: invalid spec bad.toml: ") and "\n" not in text, text
    assert f"key '{key}'" in text, text
    assert message.replace('"', "'") in text.replace('"', "'"), text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]  # no run folder, no file
