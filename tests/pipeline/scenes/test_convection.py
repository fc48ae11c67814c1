"""Scene ``convection`` (pipeline.scenes.convection) through ``run_case``: runs on moving
particles are sound and converge, blow-ups stop with a diagnostic, phases and neighbour lists
are reused, the label is carried, regularisation and its triggers, the defaults' outputs, and
the scene's warnings and tolerances."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core.convection import initial_points
from mmsph_core.march import StepController
from pipeline.cases import run_case
from pipeline.check import _compare
from pipeline.registry import SCENES
from pipeline.spec import SpecError, parse_spec

from support.cases import _case, _spec


@pytest.mark.parametrize("method", ["sph", "lsq", "mado"])
def test_moving_particles_run_is_sound(method):
    ds = run_case("convection", _case(method=method, n=12, peclet=100.0, output_times=[0.004, 0.008], dt=5e-4,
                                      noise=0.1))
    assert int(ds.blew_up) == 0 and int(ds.n_clipped) == 0
    for v in ("T", "lapT", "nu_top", "nu_bot", "err_T"):
        assert np.all(np.isfinite(ds[v].values)), v
    # jittered start breaks the exact symmetry; it must still hold to discretisation error
    assert np.all(np.abs(ds.nu_top - ds.nu_bot) < 0.05 * ds.nu_ref)
    assert np.all(np.abs(ds.mean_T - 0.5) < 0.02)
    assert np.all(ds.err_T < 0.05)
    assert np.all((ds.px >= 0) & (ds.px <= 1) & (ds.pz >= 0) & (ds.pz <= 1))


def test_mado_moving_converges():
    """IDO-SPH on moving (remeshed) particles: T, ∇²T and Nu converge at 3rd order or
    better in n (measured 3.2, 3.9, 4.9 at n = 12 → 24, t = 0.004).

    With ESDIRK3 the time error at dt = 2.5e-4 is far below the spatial one; with BDF2 it
    is not: err_T stays at BDF2's time-step floor, about 1e-4, at both n (measured 1.02e-4
    and 1.06e-4), which is what this test asserted before ESDIRK3 existed.
    """
    errs = {}
    for n in (12, 24):
        ds = run_case("convection", _case(method="mado", n=n, peclet=100.0, output_times=[0.004], dt=2.5e-4,
                                          integrator="esdirk3"))
        errs[n] = (float(ds.err_T[0]), float(ds.err_lapT[0]), float(ds.err_nu[0]))
    for k in range(3):
        assert np.log2(errs[12][k] / errs[24][k]) > 2.5, (k, errs)


def test_blow_up_is_stopped_with_a_diagnostic_and_earlier_outputs_kept():
    # explicit Heun far above its stability limit (dt ~ 1e3 x dx^2)
    ds = run_case("convection", _case(method="lsq", n=12, peclet=10.0, moving=False, integrator="rk2", dt=2e-2,
                                      output_times=[0.0, 0.5]))
    assert int(ds.blew_up) == 1
    assert np.isfinite(float(ds.t_blowup)) and 0 < float(ds.t_blowup) <= 0.5
    assert "particle" in ds.attrs["diagnostic"] and "neighbours" in ds.attrs["diagnostic"]
    assert np.isfinite(ds.err_T.values[0]) and np.isnan(ds.err_T.values[1])


def test_phase_reuse_is_bit_identical_and_saves_builds():
    base = _case(method="mado", n=10, peclet=100.0, output_times=[0.005, 0.012], dt=2.5e-4,
                 linear_solver="iterative")  # auto would pick the LU for the reused run only
    a = run_case("convection", {**base, "reuse": False})
    b = run_case("convection", {**base, "reuse": True})
    for v in ("px", "pz"):  # the cloud repeats bit for bit
        np.testing.assert_array_equal(a[v].values, b[v].values)
    # the solves agree to rounding: a kept I − γΔt M serves steps whose γΔt differs in its last bits
    for v in ("T", "lapT", "Tx", "Tz", "nu_top", "err_T"):
        np.testing.assert_allclose(a[v].values, b[v].values, rtol=1e-12, atol=1e-12)
    assert int(b.n_reused) > 0 and int(b.n_refits) < int(a.n_refits)


def test_every_phase_is_built_once_over_many_remesh_cycles():
    # remesh every 0.5/(pi U) = 1.59e-3 with dt = 2.5e-4: 7 steps per cycle, 8.6 cycles up to 0.015;
    # positions advance by rounded phase times, so every cycle repeats the first bit for bit
    c = run_case("convection", _case(method="lsq", n=10, peclet=100.0, output_times=[0.015], dt=2.5e-4,
                                     integrator="bdf2", remesh_sync=False))
    assert int(c.n_remesh) == 8
    assert int(c.n_refits) == 7, int(c.n_refits)
    assert int(c.n_reused) >= 7 * 7
    # the defaults (esdirk3, steps ending on the remesh times): 7 steps a cycle, 3 operator
    # times a step (the explicit first stage reuses the last one), 9 full cycles; the
    # 3 steps from the last remeshing to t = 0.015 are new phases, and t = 0 is one
    c = run_case("convection", _case(method="lsq", n=10, peclet=100.0, output_times=[0.015], dt=2.5e-4))
    assert int(c.n_remesh) == 9 and int(c.n_steps) == 9 * 7 + 3
    assert int(c.n_refits) == 3 * 7 + 3 * 3 + 1, int(c.n_refits)
    assert int(c.n_reused) >= 8 * 3 * 7


def test_skin_reuses_neighbour_lists_without_changing_the_result():
    base = _case(method="lsq", n=10, peclet=100.0, output_times=[0.01], dt=2.5e-4, reuse=False)
    a = run_case("convection", base)
    b = run_case("convection", {**base, "skin": 2.0})
    assert int(b.n_searches) < int(b.n_refits) == int(a.n_refits) == int(a.n_searches)
    np.testing.assert_allclose(b.T.values, a.T.values, rtol=0, atol=1e-12)


def test_direct_and_iterative_solvers_agree_on_a_moving_cloud():
    """linear_solver = direct (LU of every repeated phase operator kept) against the
    default GMRES (relative residual 1e-9) on a reset IDO-SPH run."""
    base = _case(method="mado", n=10, peclet=100.0, output_times=[0.005, 0.012], dt=5e-4)
    a = run_case("convection", {**base, "linear_solver": "direct"})
    b = run_case("convection", {**base, "linear_solver": "iterative"})
    assert int(a.n_remesh) == int(b.n_remesh) > 0
    np.testing.assert_allclose(a["T"].values, b["T"].values, rtol=0, atol=1e-8)
    np.testing.assert_allclose(a.err_T.values, b.err_T.values, rtol=1e-5)


@pytest.mark.parametrize("kw,h", [(dict(method="mado"), 0.7), (dict(method="mado", moving=False), 0.7),
                                  (dict(method="mado", regularise="shift"), 1.3),
                                  (dict(method="mado", remesh=0.0), 1.0),
                                  (dict(method="mado", remesh=0.0, stabilise=False), 1.3),
                                  (dict(method="lsq", regularise="none"), 1.3), (dict(method="lsq"), 1.3),
                                  (dict(method="sph"), 1.3), (dict(method="mado", h=1.1), 1.1)])
def test_h_zero_is_the_methods_measured_support_and_the_case_records_it(kw, h):
    ds = run_case("convection", _case(n=8, peclet=100.0, output_times=[0.001], dt=5e-4, **kw))
    assert ds.attrs["h_used"] == h


def _warnings(text):
    from pipeline.spec import parse_spec

    spec = parse_spec(f'name = "w"\nscene = "convection"\n{text}\n')
    return SCENES["convection"].warnings(spec)


def test_a_parameter_that_applies_to_some_method_of_the_spec_does_not_warn():
    """The natural comparison (ido and mado, moving = true, regularise = "none") printed two
    warnings on every run: grid methods do not move, nothing to regularise. A fixed value
    that applies to some case of the spec is no warning; one that applies to none, or a
    swept one that makes a grid method run the same case twice, still is."""
    both = '[sweep]\nmethod = ["ido", "mado"]\n[params]\n'
    assert _warnings(both + 'moving = true\nregularise = "none"\nnoise = 0.2') == []
    only_grid = _warnings('[params]\nmethod = "ido"\nmoving = true\nregularise = "none"\nnoise = 0.2')
    assert [w.split(":")[0] for w in only_grid] == [
        "fd and ido run on the regular lattice", "fd and ido are Eulerian on the grid",
        "regularise applies to moving particles only"]
    twice = _warnings('[sweep]\nmethod = ["ido", "mado"]\nregularise = ["none", "reset"]\nnoise = [0.0, 0.2]\n')
    assert [w.split(":")[0] for w in twice] == ["fd and ido run on the regular lattice",
                                                "regularise applies to moving particles only"]


def test_the_blow_up_warning_is_for_least_squares_without_the_sector_test_only():
    """Classic SPH on purely Lagrangian particles was warned to blow up; the stored tables
    show it reaching the end (materials: every reversing run to t = P; fig2_3: t = 0.3 in the
    steady flow). Least squares without the sector test do blow up (t = 0.006 at U = 100)."""
    from pathlib import Path

    from pipeline.spec import load_spec

    root = Path(__file__).resolve().parents[3]
    for name in ("materials", "fig2_3"):
        spec = load_spec(root / "experiments" / f"{name}.toml")
        assert not any("blow-up" in w for w in SCENES["convection"].warnings(spec)), name
    assert not any("blow-up" in w for w in _warnings('[params]\nmethod = "sph"\nregularise = "none"'))
    off = _warnings('[params]\nmethod = "mado"\nregularise = "none"\nstabilise = false')
    assert any("expect a blow-up" in w for w in off), off
    assert not any("blow-up" in w for w in _warnings('[params]\nmethod = "mado"\nregularise = "none"'))


def test_the_automatic_steps_accepted_probe_is_rewound_and_its_builds_reused():
    """dt = 0 marches the first interval to choose k; the accepted probe's model runs the
    case from its start, keeping the reset cloud's operators of that interval (in the
    cloud's cache): the run builds what the same case with k given builds, and gives its
    results."""
    from pipeline.scenes.convection_case import resolve_dt
    from pipeline.scenes.convection_options import ConvectionCase

    kw = dict(method="mado", n=8, peclet=100.0, output_times=[0.002, 0.004])
    auto = run_case("convection", _case(**kw))
    k = int(auto.steps_per_interval_used)
    given = run_case("convection", _case(**kw, steps_per_interval=k))
    assert int(auto.n_refits) == int(given.n_refits) and int(auto.n_steps) == int(given.n_steps), (
        int(auto.n_refits), int(given.n_refits))
    np.testing.assert_allclose(auto["T"].values, given["T"].values, rtol=0, atol=1e-9)
    dt, k2, norm, run = resolve_dt(ConvectionCase.of(SCENES["convection"].case(_case(**kw))))
    assert k2 == k and run.course.start.t == 0.0 and run.course.start.phase == 0.0
    np.testing.assert_array_equal(run.course.start.x, initial_points(8, 0.0, 0))
    assert run.model.n_refits > 0 and len(run.cache.phases._items) > 0  # what the probe built is kept


@pytest.mark.parametrize("integ,tol", [("esdirk3", 0.0), ("esdirk3", 1e-6), ("be", 0.0)])
def test_moving_remeshed_run_with_one_step_methods(integ, tol, monkeypatch):
    """IDO-SPH, moving, remeshed 4 times: one-step methods carry no history over a
    remeshing (be crashed there before); the result agrees with bdf2's to its time error."""
    from pipeline.cases import run_case

    kw = dict(method="mado", n=8, peclet=100.0, output_times=[0.004, 0.008], dt=5e-4, h=1.3, remesh_sync=False)
    ref = run_case("convection", _case(**kw, integrator="bdf2"))
    decided = []  # the controller's verdicts, step by step
    judge = StepController.judge

    def judged(self, err, dt):
        ok, new = judge(self, err, dt)
        decided.append(ok)
        return ok, new

    monkeypatch.setattr(StepController, "judge", judged)
    ds = run_case("convection", _case(**kw, integrator=integ, tol=tol))
    assert int(ds.blew_up) == 0 and int(ds.n_remesh) == int(ref.n_remesh) == 4
    if tol > 0:
        # the controller chose the steps (not the 16 fixed steps of dt; measured 44, one
        # rejected), which made the run more accurate than bdf2 at dt (measured err_T 6.6e-3
        # against 3.4e-2 at t = 0.008)
        assert int(ds.n_steps) > int(ref.n_steps) == 16, (int(ds.n_steps), int(ref.n_steps))
        # the case records what the controller decided: its rejections and its accepted steps
        assert ds.attrs["n_rejected"] == decided.count(False) >= 1, (ds.attrs["n_rejected"], decided)
        assert int(ds.n_steps) == decided.count(True)
        assert np.all(ds.err_T.values < 0.5 * ref.err_T.values), (ds.err_T.values, ref.err_T.values)
    else:
        np.testing.assert_allclose(ds.err_T.values, ref.err_T.values, rtol=0.15)
        assert "n_rejected" not in ds.attrs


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
    """The indicator route: a reset interpolates the 0/1 label and rounds it at ½ (it
    smears), a shift keeps each particle's label; the level route's reset interpolates the
    level values instead and loses less than the label's."""
    reset = _label_run(regularise="reset", material_field="indicator")
    shift = _label_run(regularise="shift", material_field="indicator")
    assert int(reset.n_remesh) > 0 and int(shift.n_remesh) == int(reset.n_remesh)
    assert int(reset.blew_up) == 0 and int(shift.blew_up) == 0
    assert reset.label_error.values[-1] > 0.01, reset.label_error.values
    assert np.all(shift.label_error.values < reset.label_error.values), (shift.label_error.values,
                                                                          reset.label_error.values)
    assert float(shift.max_shift) > 0.05
    level = _label_run(regularise="reset")
    assert level.area_error.values[-1] < reset.area_error.values[-1], (level.area_error.values,
                                                                       reset.area_error.values)


def test_min_distance_trigger_fires_without_an_interval():
    ds = run_case("convection", _case(method="lsq", n=12, peclet=100.0, output_times=[0.01], remesh=0.0,
                                      regularise="shift", regularise_min_distance=0.5))
    assert int(ds.n_remesh) > 0 and int(ds.n_triggered) == int(ds.n_remesh)
    none = run_case("convection", _case(method="lsq", n=12, peclet=100.0, output_times=[0.01], remesh=0.0,
                                        label=True))  # the label only adds the cloud outputs
    assert int(none.n_remesh) == 0 and float(ds.min_spacing[-1]) > float(none.min_spacing[-1])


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


def test_no_blow_up_warning_when_the_quality_trigger_regularises():
    from pipeline.registry import SCENES

    scene = SCENES["convection"]
    assert any("blow-up" in w for w in scene.warnings(_spec('remesh = 0.0\nstabilise = false')))
    # classic SPH does not blow up without remeshing (its stored runs reach the end)
    assert not any("blow-up" in w for w in scene.warnings(_spec('remesh = 0.0\nmethod = "sph"')))
    assert not any("blow-up" in w for w in scene.warnings(_spec("remesh = 0.0")))  # mado: the sector test
    assert not any("blow-up" in w for w in scene.warnings(_spec('remesh = 0.0\nregularise = "shift"\n'
                                                                 'regularise_min_distance = 0.3')))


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


# ------------------------------------------------------------------ the spec
def test_bad_material_inputs_are_refused_or_warned():
    from pipeline.registry import SCENES
    from pipeline.spec import SpecError

    with pytest.raises(SpecError, match="params.period.*>= 0"):
        _spec("period = -0.01")
    with pytest.raises(SpecError, match="params.label.*'disk'"):
        _spec('label = "cube"')
    spec = _spec('method = "ido"\nregularise = "shift"')
    assert any("regularise applies to moving particles only" in w for w in SCENES["convection"].warnings(spec))
    spec = _spec('method = "ido"\nmoving = true')
    assert any("moving = true does not apply" in w and "mado" in w for w in SCENES["convection"].warnings(spec))
    assert not any("moving = true" in w for w in SCENES["convection"].warnings(_spec('method = "ido"')))


def test_the_reversing_reference_is_what_an_independent_solver_gives():
    """The Galerkin reference of the reversing flow against IDO on the grid (n = 16, the
    automatic step), which knows nothing of the Galerkin system: err_T at P/2 and at P is
    IDO's spatial error (measured 1.4e-4 and 1.6e-4, table materials), far below what a
    flow that does not reverse would give."""
    from pipeline.cases import run_case

    ds = run_case("convection", _case(method="ido", n=16, peclet=100.0, period=0.04, time_unit="period",
                                      output_times=[0.5, 1.0]))
    assert int(ds.blew_up) == 0
    assert np.all(ds["err_T"].values < 1e-3), ds["err_T"].values


def test_convection_compares_iteration_counts_within_five_percent_and_nothing_else():
    scene = SCENES["convection"]
    assert scene.ITERATIONS_RTOL == 0.05
    assert scene.tolerance({}, "gmres_iterations") == (0.05, 0.0)
    for column in ("err_T@time=0.5", "err_nu@time=1.0", "label_error@time=0.5", "n_steps", "n_stabilised"):
        assert scene.tolerance({}, column) == (scene.rtol, scene.atol), column
    rtol, atol = scene.tolerance({}, "gmres_iterations")
    assert _compare("58.57037037037037", 58.1037037037037, rtol, atol) is None
    assert _compare("58.57037037037037", 58.57 * 1.06, rtol, atol) is not None


def test_a_krylov_row_compares_its_relative_errors_to_the_solvers_tolerance():
    """A row solved by GMRES (mean iterations > 0) compares err_* and lapT_scatter with an
    absolute floor of 1e-8, ten times the solver's relative residual; a direct row, the
    Nusselt numbers and the areas keep the scene's plain tolerance. The stored and the
    recomputed grid IDO row of materials_n64 (err_T 6.9384e-7 against 6.9404e-7) differ by
    3e-4 relative: within the floor, and not within rtol alone."""
    scene = SCENES["convection"]
    krylov, direct = {"gmres_iterations": "72.3"}, {"gmres_iterations": "0.0"}
    for column in ("err_T@time=0.5", "err_lapT@time=1.0", "lapT_scatter@time=0.5", "err_nu"):
        assert scene.tolerance(krylov, column) == (scene.rtol, 1e-8), column
        assert scene.tolerance(direct, column) == (scene.rtol, scene.atol), column
    for column in ("nu_top@time=0.5", "area_error@time=0.5", "label_error@time=0.5", "mean_T@time=1.0"):
        assert scene.tolerance(krylov, column) == (scene.rtol, scene.atol), column
    assert _compare("6.938409669261033e-07", 6.940396611809475e-07, *scene.tolerance(krylov, "err_T")) is None
    assert _compare("6.938409669261033e-07", 6.940396611809475e-07, *scene.tolerance(direct, "err_T")) is not None
    assert _compare("6.938409669261033e-07", 6.938409669261033e-07 + 2e-8,
                    *scene.tolerance(krylov, "err_T")) is not None


def test_stabilise_auto_is_a_valid_value_and_reaches_the_case():
    """``stabilise`` is a boolean or the word "auto" (the default); a spec may write it."""
    spec = parse_spec('name = "x"\nscene = "convection"\n[params]\nstabilise = "auto"\n', path="e.toml")
    assert [p.params["stabilise"] for p in spec.cases()] == ["auto"]


@pytest.mark.parametrize("word, hint", [("off", "stabilise = false"), ("sector", "stabilise = true"),
                                        ("on", "stabilise = true")])
def test_stabilise_words_of_old_get_the_boolean_to_write(word, hint):
    with pytest.raises(SpecError) as info:
        parse_spec(f'name = "x"\nscene = "convection"\n[params]\nstabilise = "{word}"\n', path="e.toml")
    msg = str(info.value)
    assert f"unknown choice '{word}'" in msg and f"Write {hint}" in msg, msg


def test_stabilise_other_words_get_no_boolean_hint():
    with pytest.raises(SpecError) as info:
        parse_spec('name = "x"\nscene = "convection"\n[params]\nstabilise = "maybe"\n', path="e.toml")
    assert "Write stabilise" not in str(info.value)


def test_side_step_outputs_keep_the_reset_cycle_and_the_error():
    """The automatic step reaches output times inside a step by side steps (output_step =
    auto): a reset cloud then builds its cycle's operators once plus each side step's,
    fewer than when output times cut the cycle's steps, and its errors are those of the
    cut run to the time error (n = 12, U = 10, mado, to t = 0.12 over 7.5 remesh intervals)."""
    kw = dict(method="mado", n=12, peclet=10.0, output_times=[0.05, 0.12])
    side = run_case("convection", _case(**kw))
    cut = run_case("convection", _case(**kw, output_step="cut"))
    assert int(side.n_refits) < int(cut.n_refits), (int(side.n_refits), int(cut.n_refits))
    assert int(side.steps_per_interval_used) == int(cut.steps_per_interval_used)
    np.testing.assert_allclose(side.err_T.values, cut.err_T.values, rtol=0.1)
    np.testing.assert_allclose(side.nu_top.values, cut.nu_top.values, rtol=1e-4)
    given = run_case("convection", _case(**kw, dt=float(side.dt_used), integrator="esdirk4"))  # a given dt: cut
    np.testing.assert_allclose(given.nu_top.values, cut.nu_top.values, rtol=1e-7)  # GMRES to 1e-9


def test_a_grid_case_is_the_same_whatever_its_start_and_regularisation_say():
    """fd and ido run on their lattice: the cloud's start (noise, seed, motion) and the
    regularisation do not decide their result, so their equivalents drop them; a particle
    method's keep them all. The stored materials table bears it out: its fd and ido rows
    agree in every value column across noise and regularise."""
    scene = SCENES["convection"]
    grid = scene.case(_case(method="ido", n=16, noise=0.2, seed=3, regularise="none"))
    same = scene.case(_case(method="ido", n=16))
    assert scene.equivalent(grid) == scene.equivalent(same)
    assert scene.equivalent(grid)["n"] == 16
    particles = scene.case(_case(method="mado", n=16, noise=0.2, seed=3, regularise="none"))
    assert scene.equivalent(particles) == dict(particles)
    assert scene.equivalent(scene.case(_case(method="ido", n=32))) != scene.equivalent(same)
