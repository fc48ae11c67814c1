"""What a spec's error says about a value that is not a choice (pipeline.spec_hints): the
paper's Table-1 names, a scene's own hint, the did-you-mean."""
from __future__ import annotations

import pytest

from pipeline.registry import SCENES
from pipeline.spec import SpecError, parse_spec

from support.specs import _replace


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
