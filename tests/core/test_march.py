"""ESDIRK integrators and the step-size controller (mmsph_core.integrators).

* The tableaux are checked against the conditions, not against a transcription:
  row sums, the ESDIRK structure (explicit first stage, one γ), stiff accuracy, the
  order conditions up to the claimed order (and at least one of the next order failing,
  for the main and the embedded method), stage order 2, and L-stability of
  ``R(z) = 1 + z bᵀ (I − zA)⁻¹ 1``.
* Convergence: halving Δt divides the error by 2^p within 15 % on a stiff diffusion
  matrix (exact solution by expm), on the time-dependent variable-step system of
  test_integrators.py, and on a fixed-grid convection operator.
* The controller (through :func:`mmsph_core.march.simulate`): error roughly
  proportional to ``tol``, output times hit exactly, rejected steps retried.
"""
from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp


from convection_models import grid_model, particle_model
from mmsph_core.convection import initial_points
from mmsph_core.integrators import EMBEDDED, INTEGRATORS
from mmsph_core.march import StepController, Steps, simulate
from test_convection import _spec
from test_integrators import PATTERNS, T_END, Y0, LinearSystem, exact, integrator, steps

ESDIRK_CASES = [("esdirk3", "direct", 3), ("esdirk3", "iterative", 3), ("esdirk4", "direct", 4),
                ("esdirk4", "iterative", 4)]
NAMES = ("esdirk3", "esdirk4")


# ------------------------------------------------------------------ tableaux
def conditions(A, b, c):
    """Order conditions (residuals) by order, for the trees up to order 4."""
    return {
        1: [b.sum() - 1],
        2: [b @ c - 1 / 2],
        3: [b @ c**2 - 1 / 3, b @ A @ c - 1 / 6],
        4: [b @ c**3 - 1 / 4, b @ (c * (A @ c)) - 1 / 8, b @ A @ c**2 - 1 / 12, b @ A @ A @ c - 1 / 24],
    }


def R(cls, z, b=None):
    b = cls.b if b is None else b
    s = len(cls.c)
    return 1 + z * b @ np.linalg.solve(np.eye(s) - z * cls.A, np.ones(s))


def stages(cls, z):
    """Stage values of y' = λy, y0 = 1, z = λΔt: Y_i = (1 + z Σ_{j<i} a_ij Y_j) / (1 − γz)."""
    A = cls.A
    Y = [1.0]
    for i in range(1, len(cls.c)):
        Y.append((1 + z * sum(A[i, j] * Y[j] for j in range(i))) / (1 - A[i, i] * z))
    return Y


@pytest.mark.parametrize("name", NAMES)
def test_tableau_structure(name):
    cls = INTEGRATORS[name]
    A, b, c, g = cls.A, cls.b, cls.c, cls.gamma
    np.testing.assert_allclose(A.sum(axis=1), c, atol=1e-15)  # row sums = c
    assert np.all(np.triu(A, 1) == 0) and np.all(A[0] == 0)  # explicit first stage
    np.testing.assert_array_equal(np.diag(A)[1:], g)  # one γ for every implicit stage
    np.testing.assert_array_equal(A[-1], b)  # stiffly accurate
    assert c[-1] == 1.0
    np.testing.assert_allclose(A @ c, c**2 / 2, atol=1e-15)  # stage order 2 (the [2])
    assert cls.b_hat.sum() == pytest.approx(1, abs=1e-15)


@pytest.mark.parametrize("name", NAMES)
def test_order_conditions(name):
    cls = INTEGRATORS[name]
    p, q = cls.order, cls.embedded_order
    main = conditions(cls.A, cls.b, cls.c)
    emb = conditions(cls.A, cls.b_hat, cls.c)
    for k in range(1, p + 1):
        np.testing.assert_allclose(main[k], 0, atol=1e-15, err_msg=f"order {k}")
    for k in range(1, q + 1):
        np.testing.assert_allclose(emb[k], 0, atol=1e-15, err_msg=f"embedded order {k}")
    assert np.max(np.abs(emb[q + 1])) > 1e-4  # the embedded method is of order q exactly
    if p + 1 in main:
        assert np.max(np.abs(main[p + 1])) > 1e-4


def test_esdirk3_coefficients_follow_from_gamma_and_c3():
    """Derived independently: γ is the root in (1/3, 1/2) of 6γ³ − 18γ² + 9γ − 1 (R(∞) = 0),
    c3 = 3/5, stage order 2 fixes a32, the three quadrature conditions fix b1..b3 (b4 = γ)."""
    cls = INTEGRATORS["esdirk3"]
    roots = np.roots([6, -18, 9, -1]).real
    g = roots[(roots > 1 / 3) & (roots < 1 / 2)][0]
    assert cls.gamma == pytest.approx(g, rel=1e-12)
    c = np.array([0, 2 * g, 0.6, 1.0])
    a32 = (c[2] ** 2 / 2 - g * c[2]) / c[1]
    assert cls.A[2, 1] == pytest.approx(a32, rel=1e-11)
    assert cls.A[2, 0] == pytest.approx(c[2] - a32 - g, rel=1e-11)
    V = np.vstack([c[:3] ** k for k in range(3)])
    rhs = np.array([1, 1 / 2, 1 / 3]) - g * c[3] ** np.arange(3)
    np.testing.assert_allclose(cls.b[:3], np.linalg.solve(V, rhs), rtol=1e-11)


@pytest.mark.parametrize("name", NAMES)
def test_L_stability(name):
    cls = INTEGRATORS[name]
    for z in (-1e2, -1e3, -1e4):
        assert abs(R(cls, z)) < 100 / abs(z)  # R(z) ~ 1/z
        # stiffly accurate: R(z) is the last stage value, Y = (I − zA)⁻¹ 1
        assert R(cls, z) == pytest.approx(stages(cls, z)[-1], rel=1e-6, abs=1e-12)
    # R(∞) = 0: the stage recursion (free of the cancellation in 1 + z bᵀ(...)) at huge z
    assert abs(stages(cls, -1e14)[-1]) < 1e-12
    ys = np.r_[0.0, np.logspace(-3, 5, 800)]
    amp = np.array([abs(R(cls, 1j * y)) for y in ys])
    assert amp.max() <= 1 + 1e-12
    # the poles 1/γ lie in the right half-plane, so |R| ≤ 1 on the imaginary axis gives
    # A-stability; sample the left half-plane too
    rng = np.random.default_rng(3)
    z = -np.abs(rng.lognormal(0, 3, 500)) + 1j * rng.normal(0, 1, 500) * rng.lognormal(0, 3, 500)
    assert max(abs(R(cls, zz)) for zz in z) <= 1 + 1e-12
    # the embedded method is A-stable on the sample too (the estimator stays bounded)
    assert max(abs(R(cls, 1j * y, cls.b_hat)) for y in ys) <= 1 + 1e-12


# ------------------------------------------------------------------ convergence
class Fixed:
    def __init__(self, M, c):
        self.M, self.c = sp.csr_matrix(M), np.asarray(c, dtype=float)

    def operator(self, at):  # an integrator asks with a time, the time loop with where the state lives
        return self.M, self.c

    # enough of the model protocol for simulate()
    def __init_state__(self, y0):
        self.y0 = y0

    def initial_state(self, where):
        return self.y0.copy()

    def check_finite(self, where, y):
        assert np.all(np.isfinite(y))


def diffusion(n=20):
    """Second-difference Laplacian on (0, 1), Dirichlet: eigenvalues −π² … −4(n+1)² ≈ −1760."""
    h = 1 / (n + 1)
    x = np.arange(1, n + 1) * h
    D = sp.diags([np.ones(n - 1), -2 * np.ones(n), np.ones(n - 1)], [-1, 0, 1]) / h**2
    sys_ = Fixed(D, np.ones(n))
    sys_.__init_state__(np.sin(np.pi * x) + 3 * x * (1 - x))
    return sys_


def expm_solution(sys_, t):
    M = sys_.M.toarray()
    shift = np.linalg.solve(M, sys_.c)
    return sla.expm(M * t) @ (sys_.y0 + shift) - shift


def fixed_step_errors(name, sys_, T, Ns, solver="direct"):
    ref = expm_solution(sys_, T)
    errs = []
    for N in Ns:
        st = integrator(name, solver, rtol=1e-13)
        y, t = sys_.y0.copy(), 0.0
        for i in range(N):
            y = st.step(sys_, t, T / N, y)
            t += T / N
        errs.append(np.max(np.abs(y - ref)))
    errs = np.array(errs)
    return np.log2(errs[:-1] / errs[1:]), errs


@pytest.mark.parametrize("name", NAMES)
def test_order_on_stiff_diffusion(name):
    p = INTEGRATORS[name].order
    orders, errs = fixed_step_errors(name, diffusion(), 0.1, (5, 10, 20, 40, 80))
    assert np.all(np.abs(orders - p) <= 0.15 * p), (orders, errs)


@pytest.mark.parametrize("pattern", sorted(PATTERNS))
@pytest.mark.parametrize("name,solver,order", ESDIRK_CASES)
def test_order_on_variable_steps_time_dependent(name, solver, order, pattern):
    """The system of test_integrators.py: M(t), c(t) both time dependent, steps varying."""
    errs = []
    for n in (20, 40, 80, 160):
        st = integrator(name, solver, rtol=1e-14)
        y, t = Y0.copy(), 0.0
        for dt in steps(pattern, n // len(PATTERNS[pattern])):
            y = st.step(LinearSystem(), t, dt, y)
            t += dt
        errs.append(np.max(np.abs(y - exact(T_END))))
    errs = np.array(errs)
    orders = np.log2(errs[:-1] / errs[1:])
    assert np.all(np.abs(orders - order) <= 0.15 * order), (orders, errs)


@pytest.mark.parametrize("name", NAMES)
def test_order_on_fixed_grid_convection_operator(name):
    """The Eulerian fd operator of the convection scene (n = 8, U = 20): constant M, c."""
    assert_nominal_order(name, grid_model("fd", 8, 20.0, radius=0.3), 0.02, (4, 8, 16, 32))


def assert_nominal_order(name, run, T, Ns):
    """The observed order of ``name`` on the constant operator of ``run``'s model (against
    expm) is its nominal order within 15 % at every halving of the step."""
    M, c = run.model.operator(run.start)
    sys_ = Fixed(M, c)
    sys_.__init_state__(run.model.initial_state(run.start))
    p = INTEGRATORS[name].order
    orders, errs = fixed_step_errors(name, sys_, T, Ns)
    assert np.all(np.abs(orders - p) <= 0.15 * p), (orders, errs)


def test_one_lu_serves_every_stage_of_a_constant_operator():
    sys_ = diffusion()
    st = integrator("esdirk4")
    y = sys_.y0
    for i in range(5):
        y = st.step(sys_, 0.01 * i, 0.01, y)
    assert st.solver.stats.n_solves == 5 * 5  # five implicit stages per step
    assert st.solver.stats.n_factorisations == 1  # one γΔt, one constant operator: one LU
    # FSAL: the explicit first stage reuses k_s of the previous step, so the operator is
    # asked for once more per step than there are implicit stages only on the first step
    assert st.n_stage_evals == 1 + 5 * 5


# ------------------------------------------------------------------ the automatic step
@pytest.mark.parametrize("tol", [1e-4, 1e-5, 1e-6])
def test_auto_steps_takes_the_fewest_power_of_two_steps_whose_first_interval_meets_the_tolerance(tol):
    """k is the fewest of 1, 2, 4, ... whose first interval has an embedded error norm <= 1
    (half as many steps miss it), and the norm returned is that of k steps; the returned
    model and integrator are those of the accepted march."""
    from mmsph_core.march import Course, auto_steps, first_interval_error

    built = []

    def build(dt):
        sys_ = diffusion()
        stepper = integrator("esdirk4")
        built.append((sys_, stepper, Course()))
        return built[-1]

    interval = 0.05
    k, norm, accepted = auto_steps(build, interval, tol)

    def norm_of(k_):
        sys_, st, course = build(interval / k_)
        return first_interval_error(sys_, st, interval, k_, tol, course=course)

    assert 2 <= k < 64 and k & (k - 1) == 0, k
    assert norm == pytest.approx(norm_of(k), rel=1e-12) and norm <= 1.0
    assert norm_of(k // 2) > 1.0, (k, norm_of(k // 2))
    assert accepted is built[int(np.log2(k))]  # the march that was accepted


# ------------------------------------------------------------------ controller
def adaptive_run(name, sys_, times, tol, dt0):
    got = []
    y_out = []
    stats = simulate(sys_, integrator(name), Steps(dt0, tol=tol), times,
                     lambda at, y: (got.append(at.t), y_out.append(y.copy())))
    return got, y_out, stats


@pytest.mark.parametrize("name", NAMES)
def test_controller_meets_tolerance_and_hits_output_times(name):
    sys_ = diffusion()
    times = [0.013, 0.05, 0.1]
    refs = [expm_solution(sys_, t) for t in times]
    errs, nsteps = [], []
    tols = (1e-5, 1e-6, 1e-7, 1e-8)
    for tol in tols:
        got, ys, stats = adaptive_run(name, sys_, times, tol, dt0=0.05)
        assert got == times  # exactly, not approximately
        # the global error in the controller's norm, RMS(e / (tol (1 + |y|))): O(1) if met
        errs.append(max(np.sqrt(np.mean(((y - r) / (1 + np.abs(r))) ** 2)) / tol for y, r in zip(ys, refs)))
        nsteps.append(stats["accepted"])
    ratio = np.array(errs)
    # the tolerance is met (global error within 3 tol: local errors add up) and the error
    # follows tol (the ratio varies by less than a factor 10 over 3 decades)
    assert np.all(ratio < 3) and ratio.max() / ratio.min() < 10, ratio
    assert np.all(np.diff(nsteps) > 0), nsteps  # tighter tolerance, more steps


def test_rejected_steps_are_retried_and_still_meet_the_tolerance():
    """A first step far too long for the stiff transient is rejected and retried."""
    sys_ = diffusion()
    sys_.y0 = sys_.y0 + np.random.default_rng(0).normal(0, 1, len(sys_.y0))  # rough start: fast transient
    got, ys, stats = adaptive_run("esdirk3", sys_, [0.05], 1e-6, dt0=0.05)
    assert stats["rejected"] >= 1
    assert got == [0.05]
    assert np.max(np.abs(ys[0] - expm_solution(sys_, 0.05))) < 3e-6


def test_controller_rules():
    ctl = StepController(1e-6, order=2)
    ok, h = ctl.judge(0.5, 1.0)
    assert ok and 1.0 < h <= 5.0
    ok, h = ctl.judge(4.0, 1.0)  # rejected: shrink, at least by 0.9 and at most by 0.2
    assert not ok and 0.2 <= h < 0.9
    ok, h = ctl.judge(1e-8, 1.0)  # accepted right after a rejection: no growth
    assert ok and h <= 1.0
    ok, h = ctl.judge(np.inf, 1.0)  # a blown-up trial step: the smallest factor
    assert not ok and h == pytest.approx(0.2)
    ok, h = ctl.judge(1e-12, 1.0)
    ok, h = ctl.judge(1e-12, 1.0)
    assert ok and h == pytest.approx(5.0)  # growth capped
    assert (ctl.n_accepted, ctl.n_rejected) == (4, 2)
    with pytest.raises(RuntimeError, match="dt_min"):
        StepController(1e-6, dt_min=1e-3).judge(10.0, 1e-3)
    e = np.array([1e-6, -1e-6])
    assert ctl.norm(e, np.zeros(2), np.zeros(2)) == pytest.approx(1.0)  # atol = rtol = tol
    assert ctl.norm(e, np.array([1.0, 1.0]), np.zeros(2)) == pytest.approx(0.5)


def test_adaptive_needs_an_embedded_integrator():
    sys_ = diffusion()
    assert set(EMBEDDED) == {"esdirk3", "esdirk4"}
    with pytest.raises(ValueError, match="esdirk3"):
        simulate(sys_, integrator("bdf2"), Steps(1e-3, tol=1e-5), [0.01], lambda at, y: None)
    # tol 0: fixed steps for every integrator, as before
    for name in INTEGRATORS:
        got = []
        stats = simulate(sys_, integrator(name), Steps(1e-4 if name == "rk2" else 1e-3, tol=0.0), [0.01],
                         lambda at, y: got.append(at.t))
        assert got == [0.01] and stats["steps"] == (100 if name == "rk2" else 10)


# ------------------------------------------------------------------ the convection scene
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


@pytest.mark.parametrize("integ,tol", [("esdirk3", 0.0), ("esdirk3", 1e-6), ("be", 0.0)])
def test_moving_remeshed_run_with_one_step_methods(integ, tol, monkeypatch):
    """IDO-SPH, moving, remeshed 4 times: one-step methods carry no history over a
    remeshing (be crashed there before); the result agrees with bdf2's to its time error."""
    from pipeline.cases import run_case
    from test_convection import _case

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


def test_remesh_sync_makes_the_remesh_schedule_independent_of_dt():
    """Interval 1.59e-3 (remesh = 0.5 at U = 100): without sync the remeshings happen at
    whole steps past the interval (every 4 steps of 5e-4, 7 of 2.5e-4); with sync at
    k · interval for every dt."""
    interval = 0.5 / (np.pi * 100.0)
    seen = {}
    for sync in (False, True):
        for dt in (5e-4, 2.5e-4):
            run = particle_model("lsq", initial_points(8, 0, 0), 100.0, radius=3.9 / 8, h=1.3 / 8, order=3,
                                 remesh_every=interval)
            times = []
            reg = run.regulariser
            orig = reg.apply

            def apply(cloud, y, history=None, previous=None, orig=orig, times=times):
                times.append(cloud.t)
                return orig(cloud, y, history, previous)

            reg.apply = apply
            out = []
            simulate(run.model, integrator("esdirk3", "iterative"), Steps(dt, sync=sync), [0.004, 0.008],
                     lambda at, y: out.append(at.t), run.course)
            assert out == [0.004, 0.008]
            seen[sync, dt] = np.array(times)
    np.testing.assert_allclose(seen[True, 5e-4], interval * np.arange(1, 6), rtol=1e-12)
    np.testing.assert_array_equal(seen[True, 5e-4], seen[True, 2.5e-4])
    np.testing.assert_allclose(seen[False, 5e-4], 2e-3 * np.arange(1, 5), rtol=1e-12)
    np.testing.assert_allclose(seen[False, 2.5e-4], 1.75e-3 * np.arange(1, 5), rtol=1e-12)


def test_a_retried_step_reuses_its_first_stage():
    """After a rejection the step restarts from the same (t, y): k_1 is not recomputed
    (on moving particles that would be a refit at a time the model has left)."""
    sys_ = diffusion()
    st = integrator("esdirk3")
    y0 = sys_.y0
    st.step(sys_, 0.0, 0.01, y0)
    n = st.n_stage_evals
    y_short = st.step(sys_, 0.0, 0.005, y0)  # the retry, shorter
    assert st.n_stage_evals == n + 3  # three implicit stages, no explicit one
    fresh = integrator("esdirk3").step(sys_, 0.0, 0.005, y0)
    np.testing.assert_allclose(y_short, fresh, rtol=1e-14, atol=1e-14)
