"""Convection scene: integrators, particle advection, spatial convergence, symmetry, blow-up handling."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from convection_models import grid_model, particle_model
from mmsph_core.convection import Reset, initial_points
from mmsph_core.convection.flow import advect
from mmsph_core.convection.reference import ConvectionReference
from mmsph_core.integrators import INTEGRATORS, integrator
from mmsph_core.linsolve import JacobiGMRES, SparseLU
from mmsph_core.march import Course, SimulationError, Steps, simulate
from pipeline.cases import run_case
from pipeline.registry import SCENES


class _Scalar:
    """dy/dt = λ y + c(t) with y(0) = 1, c = cos t: exact solution known."""

    lam = -3.0

    def operator(self, t):
        return sp.csr_matrix([[self.lam]]), np.array([np.cos(t)])

    def exact(self, t):
        lam = self.lam
        part = (-lam * np.cos(t) + np.sin(t)) / (lam**2 + 1)
        return (1 - (-lam) / (lam**2 + 1)) * np.exp(lam * t) + part


@pytest.mark.parametrize("name,order", [("bdf2", 2), ("be", 1), ("rk2", 2)])
def test_integrator_orders(name, order):
    sysm = _Scalar()
    errs = []
    for k in (40, 80):
        st = integrator(name)
        y, t, dt = np.array([1.0]), 0.0, 1.0 / k
        for _ in range(k):
            y = st.step(sysm, t, dt, y)
            t += dt
        errs.append(abs(y[0] - sysm.exact(1.0)))
    assert abs(np.log2(errs[0] / errs[1]) - order) < 0.2, errs


def test_iterative_solver_matches_direct():
    rng = np.random.default_rng(0)
    A = sp.random(200, 200, density=0.05, random_state=1) - sp.identity(200) * 20
    b = rng.normal(size=200)
    ys = []
    for solver in (SparseLU(), JacobiGMRES(rtol=1e-12)):
        st = integrator("bdf2", solver)

        class S:
            def operator(self, t):
                return A.tocsr(), b

        y = np.zeros(200)
        for i in range(3):
            y = st.step(S(), 0.01 * i, 0.01, y)
        ys.append(y)
    np.testing.assert_allclose(ys[0], ys[1], rtol=1e-9, atol=1e-12)


def test_advection_keeps_particles_on_streamlines_and_in_the_box():
    U = 400.0
    x0 = initial_points(16, 0.3, 1)
    psi = lambda p: np.sin(np.pi * p[:, 0]) * np.sin(np.pi * p[:, 1])  # stream function / (U/π)
    x1, n_out = advect(x0, 0.0, 0.05, U)
    assert n_out == 0
    assert np.all((x1 >= 0) & (x1 <= 1))
    np.testing.assert_allclose(psi(x1), psi(x0), atol=1e-9)
    back, _ = advect(x1, 0.05, 0.0, U)
    np.testing.assert_allclose(back, x0, atol=1e-8)


# ------------------------------------------------------------ spatial convergence (steady state)
def _steady_errors(method, n, U=10.0):
    dx = 1.0 / n
    if method in ("fd", "ido"):
        run = grid_model(method, n, U, radius=3.9 * dx, order=5)
    else:
        run = particle_model(method, initial_points(n, 0.0, 0), U, radius=3.9 * dx, h=1.3 * dx, order=5, moving=False)
    ref = ConvectionReference(U)
    y = run.model.steady_state(run.start)
    pts = run.start.x
    T_ref = ref.evaluate(pts, np.inf, ("T",))["T"]
    err_T = np.sqrt(np.mean((y[: n * n] - T_ref) ** 2) / np.mean(T_ref**2))
    nu_top, nu_bot = run.model.nusselt(run.start, y, 4 * n)
    nu_ref = ref.nusselt(np.inf)[0]
    return err_T, abs(nu_top - nu_ref) / nu_ref, nu_top - nu_bot


@pytest.mark.parametrize("method,min_order", [("fd", 3.8), ("ido", 3.8), ("lsq", 3.7), ("mado", 3.7), ("sph", 1.8)])
def test_semi_discrete_steady_state_converges_to_reference(method, min_order):
    """Every cell of Table 1 (Eulerian form) converges to the Galerkin steady state in T and Nu."""
    e16, nu16, sym16 = _steady_errors(method, 16)
    e32, nu32, sym32 = _steady_errors(method, 32)
    assert np.log2(e16 / e32) >= min_order, (e16, e32)
    assert nu32 < nu16 and nu32 < 5e-3
    assert abs(sym32) < 1e-10  # the lattice keeps the half-turn symmetry: Nu_top = Nu_bot


# ------------------------------------------------------------ the scene through the pipeline
def _spec(extra):
    """A convection spec of n = 8 with the ``[params]`` lines ``extra`` (parsed, checked)."""
    import pipeline.scenes  # noqa: F401  (registers the scenes)
    from pipeline.spec import parse_spec

    return parse_spec(f'name = "x"\nscene = "convection"\n[params]\nn = 8\n{extra}\n')


def _case(**kw):
    scene = SCENES["convection"]
    case = {k: p.default for k, p in scene.params.items()}
    case.update(kw)
    return case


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


def test_simulate_rejects_bad_input():
    run = grid_model("fd", 8, 10.0, radius=0.5)
    for dt in (0.0, -1e-3, np.inf, np.nan):
        with pytest.raises(ValueError, match="dt must be finite and > 0"):
            Steps(dt)
    with pytest.raises(ValueError, match="increasing"):
        simulate(run.model, integrator("bdf2"), Steps(1e-3), [0.1, 0.05], lambda w, y: None, run.course)
    with pytest.raises(ValueError, match="adaptive steps"):
        simulate(run.model, integrator("bdf2"), Steps(1e-3, tol=1e-5), [0.1], lambda w, y: None, run.course)
    assert set(INTEGRATORS) == {"bdf2", "be", "rk2", "esdirk3", "esdirk4"}
    run2 = particle_model("lsq", initial_points(8, 0, 0), 10.0, radius=0.5, h=0.2, moving=False)
    y = run2.model.initial_state(run2.start)
    run2.model.check_finite(run2.start, y)  # a sound state passes
    y[3] = np.nan
    with pytest.raises(SimulationError, match="non-finite state at t = 0: first particle 3"):
        run2.model.check_finite(run2.start, y)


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


def test_bdf2_initial_guess_is_the_quadratic_through_the_last_three_states():
    st = integrator("bdf2", JacobiGMRES())
    f = lambda t: np.array([1 + 2 * t - 3 * t * t, -t * t])  # noqa: E731
    t2, t1, t0, dt = 0.0, 0.3, 0.45, 0.2  # variable steps
    st._prev2, st._prev = (f(t2), t1 - t2), (f(t1), t0 - t1)
    np.testing.assert_allclose(st._guess(f(t0), dt), f(t0 + dt), rtol=1e-13)
    st._prev2 = None  # after a remeshing: linear through two states
    lin = f(t0) + dt / (t0 - t1) * (f(t0) - f(t1))
    np.testing.assert_allclose(st._guess(f(t0), dt), lin, rtol=1e-13)


def test_remesh_interpolation_does_not_amplify():
    # value-sampled order-5 interpolation from a cloud strained for two steps at U = 400 back to
    # the lattice: with the operators' cond limit (1e6) its spectral radius is 2.5 (SPH blew up
    # at t = 0.006); the remeshing's own limit (1e5) enlarges the bad targets
    from mmsph_core import Fallback, fit
    from mmsph_core.convection.problem import MIRROR_T
    n = 16
    x0 = initial_points(n, 0.0, 0)
    x1, _ = advect(x0, 0.0, 5e-4, 400.0)
    reset = Reset(every=1.0, radius=3.9 / n)  # the remeshing's own condition limit (default 1e5)
    rho = {}
    for limit in (1e6, reset.cond_max):
        R = fit(x1, ["f"], 5, "value", neighbors=3.9 / n, boundary=MIRROR_T,
                fallback=Fallback(cond_max=limit), target_points=x0).matrices["f"].toarray()
        rho[limit] = np.abs(np.linalg.eigvals(R)).max()
    assert rho[1e6] > 2
    assert rho[reset.cond_max] < 1 + 1e-6, rho


def test_mado_below_order_3_is_a_spec_error():
    from pipeline.spec import SpecError, parse_spec
    with pytest.raises(SpecError, match="needs order >= 3"):
        parse_spec('name = "x"\nscene = "convection"\n[sweep]\nmethod = ["lsq", "mado"]\n[params]\norder = 2\n')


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

    root = Path(__file__).resolve().parent.parent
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
