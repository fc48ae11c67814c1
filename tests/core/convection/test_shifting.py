"""Particle shifting with a Taylor correction, the adaptive trigger, the passive label."""
from __future__ import annotations

import numpy as np
import pytest

from convection_models import particle_model
from mmsph_core.convection import Shift, initial_points
from mmsph_core.convection.flow import advect
from mmsph_core.convection.materials import exact_label, initial_label, label_error
from mmsph_core.convection.regularise import SHIFT_CORRECTIONS, MomentFit
from mmsph_core.convection.shifting import Fickian, fickian_shift, min_spacing, taylor_correct
from mmsph_core.integrators import integrator
from mmsph_core.linsolve import JacobiGMRES
from mmsph_core.lsq import LeastSquaresSettings, Radius
from mmsph_core.march import Steps, simulate
from pipeline.cases import run_case
from test_convection import _case, _spec

N_SIDE = 16
DX = 1.0 / N_SIDE
RADIUS = 3 * 1.3 * DX
FITS = LeastSquaresSettings(order=5, neighbors=Radius(RADIUS))  # the Taylor correction's fits


def _quad(p):
    x, z = p[:, 0], p[:, 1]
    f = 0.3 + 1.2 * x - 0.7 * z + 0.5 * x * x - 1.1 * x * z + 0.8 * z * z
    return f, 1.2 + x - 1.1 * z, -0.7 - 1.1 * x + 1.6 * z


def _lin(p):
    x, z = p[:, 0], p[:, 1]
    return 0.3 + 1.2 * x - 0.7 * z, np.full_like(x, 1.2), np.full_like(x, -0.7)


def _shifted_cloud():
    """A jittered cloud, strained a little by the flow, and its Fickian shift."""
    p, _ = advect(initial_points(N_SIDE, 0.3, 7), 0.0, 1.0 / (np.pi * 100.0), 100.0)
    delta = fickian_shift(p, 1.3 * DX, DX, cap=0.25, sweeps=3)
    return p, delta


def test_fickian_shift_is_capped_stays_in_the_box_and_evens_the_cloud():
    p, delta = _shifted_cloud()
    assert np.max(np.linalg.norm(delta, axis=1)) <= 0.25 * DX * (1 + 1e-12)
    q = p + delta
    assert np.all((q >= 0) & (q <= 1))
    assert min_spacing(q) > min_spacing(p)
    # a regular lattice is an equilibrium: no shift (wall images included)
    assert np.max(np.abs(fickian_shift(initial_points(N_SIDE, 0.0, 0), 1.3 * DX, DX))) < 1e-14


@pytest.mark.parametrize("taylor_order,poly", [(2, _quad), (1, _lin)])
def test_mado_taylor_correction_is_exact_on_polynomials_of_its_degree(taylor_order, poly):
    p, delta = _shifted_cloud()
    assert np.max(np.linalg.norm(delta, axis=1)) > 0.1 * DX  # a real shift
    y = np.concatenate(poly(p))
    out = taylor_correct(p, y, delta, 3, FITS, taylor_order=taylor_order).reshape(3, -1)
    want = poly(p + delta)
    for k in range(3 if taylor_order == 2 else 1):  # order 1 keeps the gradients (exact: constant)
        np.testing.assert_allclose(out[k], want[k], rtol=0, atol=1e-10)
    if taylor_order == 1:
        np.testing.assert_allclose(out[1:], np.array(want[1:]), rtol=0, atol=1e-12)


def test_mado_second_order_correction_is_not_exact_on_cubics():
    """The test above can fail: on a cubic the correction leaves the δ³ term."""
    p, delta = _shifted_cloud()
    f = p[:, 0] ** 3
    y = np.concatenate([f, 3 * p[:, 0] ** 2, np.zeros(len(p))])
    out = taylor_correct(p, y, delta, 3, FITS)[: len(p)]
    err = np.abs(out - (p[:, 0] + delta[:, 0]) ** 3)
    np.testing.assert_allclose(err, np.abs(delta[:, 0]) ** 3, rtol=1e-6, atol=1e-12)  # exactly δ³
    assert err.max() > 1e-6


@pytest.mark.parametrize("taylor_order,poly", [(2, _quad), (1, _lin)])
def test_value_only_taylor_correction_is_exact_on_polynomials_of_its_degree(taylor_order, poly):
    p, delta = _shifted_cloud()
    T = poly(p)[0]
    out = taylor_correct(p, T, delta, 1, FITS, taylor_order=taylor_order)
    np.testing.assert_allclose(out, poly(p + delta)[0], rtol=0, atol=1e-10)
    if taylor_order == 1:  # and not on quadratics
        out = taylor_correct(p, _quad(p)[0], delta, 1, FITS, taylor_order=1)
        assert np.max(np.abs(out - _quad(p + delta)[0])) > 1e-6


def test_exact_label_at_time_zero_is_the_initial_label():
    p = initial_points(16, 0.2, 3)
    np.testing.assert_array_equal(exact_label(p, 0.0, 100.0), initial_label(p))
    lab = initial_label(p)
    assert 0.3 < lab.mean() < 0.7
    assert label_error(p, lab, 0.0, 100.0) == 0.0


def _label_run(**kw):
    # the paper's h = 1.3 (45 neighbours): the purely Lagrangian run survives to t = 0.01
    # there; at mado's default 0.7 it blows up before
    return run_case("convection", _case(method="mado", n=12, peclet=100.0, output_times=[0.005, 0.01], label=True,
                                        h=1.3, **kw))


def test_lagrangian_run_carries_the_label_exactly():
    ds = _label_run(remesh=0.0)
    assert int(ds.blew_up) == 0 and int(ds.n_remesh) == 0
    # the carried label is the initial one; only the trajectory error (~1e-7) could misclassify
    assert np.all(ds.label_error.values <= 1.0 / 144 + 1e-12), ds.label_error.values
    assert np.all(ds.label_error.values == 0.0)


def test_reset_smears_the_label_and_shift_keeps_it_better():
    reset = _label_run(regularise="reset")
    shift = _label_run(regularise="shift")
    assert int(reset.n_remesh) > 0 and int(shift.n_remesh) == int(reset.n_remesh)
    assert int(reset.blew_up) == 0 and int(shift.blew_up) == 0
    assert reset.label_error.values[-1] > 0.01, reset.label_error.values
    assert np.all(shift.label_error.values < reset.label_error.values), (shift.label_error.values,
                                                                          reset.label_error.values)
    assert float(shift.max_shift) > 0.05


def test_a_vanishing_shift_is_the_lagrangian_run_bdf2_history_carried():
    """Shift with a negligible coefficient: the hook, the Taylor correction and the BDF2
    history carried over it give the purely Lagrangian run (to the tiny shift)."""
    pts = initial_points(8, 0.1, 0)
    out = {}
    shift = Shift(every=0.002, radius=3 * 1.3 / 8, law=Fickian(coef=1e-9, h=1.3 / 8))
    for name, regulariser in (("lagr", None), ("shift", shift)):
        run = particle_model("mado", pts, 100.0, radius=3 * 1.3 / 8, h=1.3 / 8, order=5, cond_max=1e6,
                             regulariser=regulariser)
        res = []
        simulate(run.model, integrator("bdf2", JacobiGMRES()), Steps(5e-4), [0.006],
                 lambda w, y: res.append(y.copy()), run.course)
        out[name] = (res[-1], regulariser.n_applied if regulariser is not None else 0)
    assert out["shift"][1] == 3 and out["lagr"][1] == 0
    np.testing.assert_allclose(out["shift"][0], out["lagr"][0], rtol=0, atol=1e-6)


def test_min_distance_trigger_fires_without_an_interval():
    ds = run_case("convection", _case(method="lsq", n=12, peclet=100.0, output_times=[0.01], remesh=0.0,
                                      regularise="shift", regularise_min_distance=0.5))
    assert int(ds.n_remesh) > 0 and int(ds.n_triggered) == int(ds.n_remesh)
    none = run_case("convection", _case(method="lsq", n=12, peclet=100.0, output_times=[0.01], remesh=0.0,
                                        label=True))  # the label only adds the cloud outputs
    assert int(none.n_remesh) == 0 and float(ds.min_spacing[-1]) > float(none.min_spacing[-1])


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


def test_none_is_purely_lagrangian_and_refuses_a_trigger():
    from pipeline.spec import SpecError

    with pytest.raises(SpecError, match="regularise = 'none'.*regularise_min_distance = 0"):
        _spec('regularise = "none"\nregularise_min_distance = 0.3')
    a = run_case("convection", _case(method="mado", n=8, peclet=100.0, output_times=[0.004], regularise="none", h=1.3))
    b = run_case("convection", _case(method="mado", n=8, peclet=100.0, output_times=[0.004], remesh=0.0, h=1.3))
    assert int(a.n_remesh) == int(b.n_remesh) == 0
    np.testing.assert_array_equal(a["T"].values, b["T"].values)


# outputs of this case (remesh 0.5, reset, no label; the defaults of h, integrator and
# remesh schedule before they were chosen by measurement) before shifting was added (commit 8e019c8)
_BEFORE = {"mado": {"err_T": [0.0035477834747006712, 0.0338939591147753],
                    "nu_top": [1.7336277315853073, 3.323740033094401], "T_sum": 63.85324996367996, "n_remesh": 4},
           "lsq": {"err_T": [0.00511336605095638, 0.04000302549681037],
                   "nu_top": [1.7244979260818432, 3.3477673947015063], "T_sum": 63.84245289093979, "n_remesh": 4}}


@pytest.mark.parametrize("method", ["mado", "lsq"])
def test_old_default_outputs_are_unchanged(method):
    ds = run_case("convection", _case(method=method, n=8, peclet=100.0, output_times=[0.004, 0.008], dt=5e-4, h=1.3,
                                      integrator="bdf2", remesh_sync=False, linear_solver="iterative",
                                      noise=0.1))
    want = _BEFORE[method]
    np.testing.assert_allclose(ds.err_T.values, want["err_T"], rtol=1e-12)
    np.testing.assert_allclose(ds.nu_top.values, want["nu_top"], rtol=1e-12)
    np.testing.assert_allclose(float(np.sum(ds["T"].values)), want["T_sum"], rtol=1e-13)
    assert int(ds.n_remesh) == want["n_remesh"]
    # a reset run without a label has the columns it had before (the stored tables' columns)
    assert not {"n_triggered", "max_shift", "label_error", "min_spacing"} & set(ds.data_vars)
    lab = run_case("convection", _case(method=method, n=8, peclet=100.0, output_times=[0.004], dt=5e-4,
                                       noise=0.1, label=True))
    assert {"n_triggered", "max_shift", "label_error", "min_spacing"} <= set(lab.data_vars)
    assert int(lab.n_triggered) == 0 and np.isfinite(lab.label_error.values).all()


@pytest.mark.parametrize("correction", ["taylor", "fit"])
@pytest.mark.parametrize("method", ["mado", "lsq"])
def test_model_shift_keeps_the_conduction_profile_with_mirror_walls(method, correction):
    """T = 1 − z satisfies the wall parities: both corrections are exact on it, at the walls too."""
    p, delta = _shifted_cloud()
    shift = Shift(every=1.0, radius=RADIUS, law=Fickian(h=1.3 * DX), correction=SHIFT_CORRECTIONS[correction]())
    run = particle_model(method, p, 100.0, radius=RADIUS, h=1.3 * DX, order=5, cond_max=1e6, regulariser=shift)
    y = run.model.initial_state(run.start)
    out = shift.moved(p, y, delta)
    q = p + delta
    want = 1.0 - q[:, 1]
    np.testing.assert_allclose(out[: len(p)], want, rtol=0, atol=1e-10)
    if method == "mado":
        np.testing.assert_allclose(out[len(p):], np.concatenate([np.zeros(len(p)), -np.ones(len(p))]), atol=1e-10)
    with pytest.raises(ValueError, match="allowed: taylor, fit"):
        Shift(correction="smooth")


def test_no_blow_up_warning_when_the_quality_trigger_regularises():
    from pipeline.registry import SCENES

    scene = SCENES["convection"]
    assert any("blow-up" in w for w in scene.warnings(_spec('remesh = 0.0\nstabilise = false')))
    # classic SPH does not blow up without remeshing (its stored runs reach the end)
    assert not any("blow-up" in w for w in scene.warnings(_spec('remesh = 0.0\nmethod = "sph"')))
    assert not any("blow-up" in w for w in scene.warnings(_spec("remesh = 0.0")))  # mado: the sector test
    assert not any("blow-up" in w for w in scene.warnings(_spec('remesh = 0.0\nregularise = "shift"\n'
                                                                 'regularise_min_distance = 0.3')))


def test_a_sweep_mixing_label_on_and_off_has_one_summary(tmp_path):
    """Cases without the label have no label outputs; the summary still combines them (NaN there)."""
    from pipeline.runner import run_sweep
    from pipeline.spec import parse_spec

    spec = parse_spec('name = "mix"\nscene = "convection"\n[sweep]\nlabel = [false, true]\n'
                      '[params]\nmethod = "lsq"\nn = 8\noutput_times = [0.002]\ndt = 5e-4\n')
    run_sweep(spec, tmp_path / "mix")
    import xarray as xr
    ds = xr.open_dataset(tmp_path / "mix" / "summary.nc")
    lab = ds["label_error"]
    assert np.isnan(lab.sel(label=False).values).all() and np.isfinite(lab.sel(label=True).values).all()


def _quintic(p):
    x, z = p[:, 0], p[:, 1]
    f = 0.2 + x - 0.4 * z + 0.7 * x**3 * z**2 - 1.3 * x * z**4 + 0.5 * x**5
    fx = 1 + 2.1 * x**2 * z**2 - 1.3 * z**4 + 2.5 * x**4
    fz = -0.4 + 1.4 * x**3 * z - 5.2 * x * z**3
    return f, fx, fz


@pytest.mark.parametrize("scale", [1.0, 1.3 / 0.7])
def test_reset_interpolation_is_exact_on_polynomials_of_its_order_at_any_support(scale):
    """The reset's value+gradient fit of order 5 reproduces a quintic (and its gradient) on
    the lattice from a strained cloud, with the operators' support and with a wider one
    (``remesh_radius``); targets farther than the support from the walls (the mirror
    images make a polynomial that ignores the boundary conditions inexact there)."""
    n, dx = 16, 1.0 / 16
    radius = 3 * 0.7 * dx
    src, _ = advect(initial_points(n, 0.0, 0), 0.0, 0.5 / (np.pi * 100.0), 100.0)
    y = np.concatenate(_quintic(src))
    dst = initial_points(n, 0.0, 0)
    got = MomentFit(3, 5)(src, y, dst, radius=scale * radius, cond_max=1e5).reshape(3, -1)
    inner = np.all((dst > 1.6 * scale * radius) & (dst < 1 - 1.6 * scale * radius), axis=1)
    assert inner.sum() >= 16
    for g, e in zip(got, _quintic(dst)):
        np.testing.assert_allclose(g[inner], e[inner], rtol=0, atol=1e-9)


def test_remesh_h_zero_is_the_operators_support_and_a_wider_one_changes_the_run():
    base = _case(method="mado", n=10, peclet=100.0, output_times=[0.006], dt=8e-4, integrator="esdirk4")
    a = run_case("convection", base)
    b = run_case("convection", {**base, "remesh_h": 0.7})  # mado's default h, written out
    c = run_case("convection", {**base, "remesh_h": 1.3})
    assert int(a.n_remesh) > 0
    np.testing.assert_array_equal(a["T"].values, b["T"].values)
    assert np.max(np.abs(c["T"].values - a["T"].values)) > 1e-8


def test_remesh_h_on_a_case_that_does_not_reset_is_a_warning():
    from pipeline.spec import parse_spec
    from pipeline.scenes.convection import Convection

    spec = parse_spec('name = "x"\nscene = "convection"\n[sweep]\nmoving = [true, false]\n[params]\nremesh_h = 1.3\n')
    assert any("remesh_h is used only" in w for w in Convection().warnings(spec))
    spec = parse_spec('name = "x"\nscene = "convection"\n[params]\nremesh_h = 1.3\n')
    assert not any("remesh_h" in w for w in Convection().warnings(spec))
