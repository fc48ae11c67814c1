"""The time loop (mmsph_core.march): ``simulate``'s checks, the step controller (error roughly
proportional to ``tol``, output times hit exactly, rejected steps retried), the automatic
step, steps that end on the remesh times, and the cloud moved to every stage time."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core.convection import initial_points
from mmsph_core.convection.cloud import Mover
from mmsph_core.convection.flow import Flow
from mmsph_core.integrators import EMBEDDED, INTEGRATORS
from mmsph_core.integrators import integrator as _integrator
from mmsph_core.march import SimulationError, StepController, Steps, simulate

from support.convection_models import grid_model, particle_model
from support.fixed_systems import diffusion, expm_solution
from support.linear_system import NAMES, integrator


def test_simulate_rejects_bad_input():
    run = grid_model("fd", 8, 10.0, radius=0.5)
    for dt in (0.0, -1e-3, np.inf, np.nan):
        with pytest.raises(ValueError, match="dt must be finite and > 0"):
            Steps(dt)
    with pytest.raises(ValueError, match="increasing"):
        simulate(run.model, _integrator("bdf2"), Steps(1e-3), [0.1, 0.05], lambda w, y: None, run.course)
    with pytest.raises(ValueError, match="adaptive steps"):
        simulate(run.model, _integrator("bdf2"), Steps(1e-3, tol=1e-5), [0.1], lambda w, y: None, run.course)
    assert set(INTEGRATORS) == {"bdf2", "be", "rk2", "esdirk3", "esdirk4"}
    run2 = particle_model("lsq", initial_points(8, 0, 0), 10.0, radius=0.5, h=0.2, moving=False)
    y = run2.model.initial_state(run2.start)
    run2.model.check_finite(run2.start, y)  # a sound state passes
    y[3] = np.nan
    with pytest.raises(SimulationError, match="non-finite state at t = 0: first particle 3"):
        run2.model.check_finite(run2.start, y)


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


def test_the_loop_moves_the_cloud_to_every_stage_time_in_the_order_asked():
    """Each step of the time loop moves the cloud to the integrator's stage times first,
    chaining one move after the other in the order the stages ask (ESDIRK4's stage times
    are not increasing: 0.5 before 0.332)."""
    run = particle_model("lsq", initial_points(6, 0.0, 0), 100.0, radius=3 * 1.3 / 6, h=1.3 / 6, order=3)
    seen = []

    class Spy(Mover):
        def move(self, cloud, t):
            seen.append((cloud.t, t))
            return super().move(cloud, t)

    course = type(run.course)(run.start, Spy(Flow(100.0)), None)
    st = _integrator("esdirk4")
    simulate(run.model, st, Steps(1e-3), [1e-3], lambda w, y: None, course)
    c = st.c
    want = [0.0] + [c[i] * 1e-3 for i in range(1, len(c) - 1)] + [1e-3]
    assert seen == list(zip(want[:-1], want[1:]))
