"""A case of the convection scene with a material: the spec errors, the marker-in-cell and
level-function runs across a conductivity jump judged against the finite-element
reference, conductivity = 1 changing nothing, the level function and the indicator."""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.cases import run_case
from support.cases import _case
from support.cli import mmx

SPEC = """name = "jump"
scene = "convection"
[params]
method = "fd"
n = 8
peclet = 10.0
period = 0.04
time_unit = "period"
output_times = [0.5]
{extra}
"""


@pytest.mark.parametrize("extra, fragment", [
    ("conductivity = 10.0", "give label = 'disk' or 'layer'"),
    ('label = "disk"\nconductivity = 0.0', "a finite number > 0"),
    ('label = "disk"\nconductivity = -2.0', "a finite number > 0"),
    ('label = "disk"\nconductivity = inf', "finite"),
    ('label = "disk"\nconductivity = nan', "finite"),
    ('label = "disk"\nconductivity = 10.0\nmethod = "mado"', "purely Lagrangian particles only"),
    ('label = "disk"\nconductivity = 10.0\nmethod = "sph"\nmoving = false', "fixed particles do not carry"),
    ('label = "disk"\nconductivity = 10.0\nmethod = "mado"\nregularise = "reset"', "purely Lagrangian particles only"),
    ('label = "disk"\nconductivity = 10.0\nmethod = "ido"', "no treatment of the jump yet"),
    ('label = "disk"\nconductivity = 10.0\nmarkers = 0\nmaterial_field = "indicator"', "give material_field = 'level'"),
    ('label = "disk"\nmaterial_field = "sharp"', "material_field"),
])
def test_bad_conductivity_is_a_spec_error(extra, fragment, tmp_path):
    text = SPEC.format(extra=extra)
    if "method =" in extra:
        text = text.replace('method = "fd"\n', "", 1)
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    res = mmx("sweep", spec, "--out", tmp_path / "out")
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output and fragment in res.output, res.output
    assert not (tmp_path / "out").exists()


def _jump(n, **kw):
    return run_case("convection", _case(method="fd", n=n, peclet=10.0, period=0.04, time_unit="period",
                                        output_times=[0.5, 1.0], label="disk", conductivity=10.0, reference_h=0.08,
                                        reference_steps=500, **kw))


def test_marker_in_cell_converges_to_the_reference():
    coarse, fine = _jump(8), _jump(16)
    for ds in (coarse, fine):
        assert {"err_nu_top", "err_nu_bot", "nu_ref_bot"} <= set(ds.data_vars)
        assert "err_lapT" not in ds.data_vars  # no reference Laplacian across the jump
        assert int(ds.blew_up) == 0
    # the jump raises the top plate's heat by a quarter at P/2 (the reference: 1.312)
    assert 1.30 < float(fine.nu_ref.values[0]) < 1.32
    # about first order with the jump (measured 1.5e-2 -> 7.5e-3 at P/2, 1.1e-2 -> 7.2e-3 at P)
    assert np.all(fine.err_T.values < 0.75 * coarse.err_T.values), (coarse.err_T.values, fine.err_T.values)
    assert np.all(fine.err_T.values < 0.02)
    # what the jump does: the same run without it is 20 % off the jump's reference at P/2
    flat = run_case("convection", _case(method="fd", n=16, peclet=10.0, period=0.04, time_unit="period",
                                        output_times=[0.5], label="disk"))
    assert abs(float(flat.nu_top.values[0]) / float(fine.nu_ref.values[0]) - 1) > 0.15


def test_the_material_is_judged_on_the_common_lattice():
    ds = _jump(16)
    # marker-in-cell classifies by its nearest marker: its misclassified area is of the
    # order of the marker spacing times the interface's length (measured 1.7e-3 at n = 32)
    assert np.all((ds.area_error.values > 1e-4) & (ds.area_error.values < 1e-2)), ds.area_error.values
    sph = run_case("convection", _case(method="sph", regularise="none", n=16, peclet=10.0, period=0.04,
                                       time_unit="period", output_times=[0.5, 1.0], label="disk", conductivity=10.0,
                                       reference_h=0.08, reference_steps=500))
    # purely Lagrangian particles keep their labels and level values: at P (every particle
    # back home) the level values' interpolant misses 3.1e-4 of the area, the nearest
    # particle's label 1.4e-2
    assert np.all(sph.label_error.values == 0.0)
    assert float(sph.area_error.values[1]) < 1e-3 < float(sph.area_error_nearest.values[1])
    assert np.all(sph.err_T.values < 0.02) and int(sph.blew_up) == 0


def test_lagrangian_mado_across_the_jump():
    ds = run_case("convection", _case(method="mado", regularise="none", n=16, peclet=10.0, period=0.04,
                                      time_unit="period", output_times=[0.5, 1.0], label="disk", conductivity=10.0,
                                      reference_h=0.08, reference_steps=500, steps_per_interval=4))
    assert int(ds.blew_up) == 0
    # every particle measured, the slaved ones filled in from the interface nodes
    assert np.all(np.isfinite(ds["T"].values))
    # measured 6.3e-3 and 4.3e-3 (marker-in-cell at n = 16: 7.4e-3 and 7.1e-3)
    assert np.all(ds.err_T.values < 8e-3), ds.err_T.values
    # the level values' interpolant classifies better than the nearest particle
    assert np.all(ds.area_error.values < ds.area_error_nearest.values)


def test_unit_conductivity_is_the_problem_without_a_jump():
    base = dict(method="fd", n=8, peclet=10.0, period=0.04, time_unit="period", output_times=[0.5], label="disk")
    a = run_case("convection", _case(**base))
    b = run_case("convection", _case(**base, conductivity=1.0, markers=2))
    for v in ("T", "err_T", "nu_top", "err_nu", "label_error"):
        np.testing.assert_array_equal(a[v].values, b[v].values)
    assert "err_nu_top" not in b.data_vars
    np.testing.assert_array_equal(a.area_error.values, b.area_error.values)


def test_fd_with_its_level_function_across_the_jump():
    """markers = 0: fd advects the level function; T as accurate as marker-in-cell's (the
    same finite-volume balance), the material far better placed (measured at n = 16: area
    7.6e-6 against marker-in-cell's 4.2e-3 at P/2, U = 10)."""
    level, mic = _jump(16, markers=0), _jump(16)
    assert int(level.blew_up) == 0
    np.testing.assert_allclose(level.err_T.values, mic.err_T.values, rtol=0.3)
    assert np.all(level.area_error.values < 0.1 * mic.area_error.values), (level.area_error.values,
                                                                          mic.area_error.values)


def test_the_material_field_is_a_level_function_or_an_indicator():
    """Without a jump both routes run and are judged on the common lattice; fd's level
    function places the disk better than its smoothed indicator at P/2 (U = 100)."""
    base = dict(method="fd", n=16, peclet=100.0, period=0.04, time_unit="period", output_times=[0.5, 1.0],
                label="disk")
    level = run_case("convection", _case(**base))
    indicator = run_case("convection", _case(**base, material_field="indicator"))
    # T does not see the material (to the tolerance of the Krylov solve of the whole state)
    np.testing.assert_allclose(level.err_T.values, indicator.err_T.values, rtol=1e-5)
    assert float(level.area_error.values[0]) < float(indicator.area_error.values[0]), (
        level.area_error.values, indicator.area_error.values)



def test_a_scene_cache_keeps_two_problems_references():
    """The cache of consecutive cases keeps the references of two problems (a check of the
    tables in turn comes back to the one before last), and starts afresh at a third."""
    from pipeline.scenes.convection_case import _reference
    from pipeline.scenes.convection_options import ConvectionCase

    cache = {}
    a = _reference(ConvectionCase.of(_case(peclet=10.0, period=0.04)), cache)
    b = _reference(ConvectionCase.of(_case(peclet=100.0, period=0.04)), cache)
    assert _reference(ConvectionCase.of(_case(peclet=10.0, period=0.04)), cache) is a
    assert _reference(ConvectionCase.of(_case(peclet=100.0, period=0.04)), cache) is b
    _reference(ConvectionCase.of(_case(peclet=100.0, period=0.08)), cache)
    assert len(cache) == 1 and _reference(ConvectionCase.of(_case(peclet=10.0, period=0.04)), cache) is not a
