"""The convection scene's options (pipeline.scenes.convection_options): the integrators and
linear solvers offered are the registries', unknown or impossible values refused with what is
allowed, and the choices the parts make (the integrator of a given or automatic step)."""
from __future__ import annotations

import pytest

from mmsph_core.convection import Shift
from mmsph_core.integrators import INTEGRATORS
from mmsph_core.linsolve import SOLVERS

from support.cases import _spec


def test_scene_lists_the_integrators_and_rejects_unknown_ones():
    from pipeline.spec import SpecError

    with pytest.raises(SpecError) as info:
        _spec('integrator = "rk4"')
    msg = str(info.value)
    assert "params.integrator" in msg and all(f"'{k}'" in msg for k in INTEGRATORS)
    with pytest.raises(SpecError, match="esdirk3, esdirk4"):
        _spec('integrator = "bdf2"\ntol = 1e-5')  # adaptive steps need an error estimate
    spec = _spec('integrator = "esdirk4"\ntol = 1e-5')
    assert [c.params["integrator"] for c in spec.cases()] == ["esdirk4"]
    # chosen by measurement: esdirk4 with the automatic step (dt = 0), esdirk3 with a given dt
    assert _spec("").fixed["integrator"] == "auto" and _spec("").fixed["dt"] == 0.0 and _spec("").fixed["tol"] == 0.0
    from pipeline.registry import SCENES
    from pipeline.scenes.convection_options import ConvectionCase

    def chosen(spec):
        return ConvectionCase.of(SCENES["convection"].case(spec.fixed)).steps.integrator_class.name

    assert chosen(_spec("")) == "esdirk4" and chosen(_spec("dt = 1e-3")) == "esdirk3"
    assert _spec("").fixed["remesh_sync"] is True


def test_mado_below_order_3_is_a_spec_error():
    from pipeline.spec import SpecError, parse_spec
    with pytest.raises(SpecError, match="needs order >= 3"):
        parse_spec('name = "x"\nscene = "convection"\n[sweep]\nmethod = ["lsq", "mado"]\n[params]\norder = 2\n')


def test_unknown_regularisation_is_refused_listing_the_allowed_ones():
    from pipeline.spec import SpecError

    with pytest.raises(SpecError) as info:
        _spec('regularise = "remesh"')
    msg = str(info.value)
    assert "params.regularise" in msg and "'reset'" in msg and "'shift'" in msg
    with pytest.raises(ValueError, match="allowed: fickian, repulsion"):
        Shift(law="move")
    with pytest.raises(SpecError, match="params.shift_law.*'fickian', 'repulsion'"):
        _spec('regularise = "shift"\nshift_law = "move"')
    fixed = _spec("").fixed
    assert fixed["regularise"] == "reset" and fixed["regularise_min_distance"] == 0.0 and fixed["label"] is False
    assert "'none'" in msg


def test_the_specs_linear_solver_choices_are_the_solver_registry():
    from pipeline.registry import SCENES

    assert SCENES["convection"].params["linear_solver"].choices == tuple(SOLVERS)
    assert SCENES["convection"].params["linear_solver"].default == "auto" and "auto" in SOLVERS
