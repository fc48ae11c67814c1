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
from mmsph_core.march import Course, Instant, SimulationError, StepController, Steps, simulate

from support.convection_models import grid_model, particle_model
from support.fixed_systems import diffusion, expm_solution
from support.linear_system import NAMES, Y0, LinearSystem, exact, integrator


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


# ------------------------------------------------------------ side steps to output times
class _TimeDependent:
    """The model protocol on the time-dependent linear system with a closed form
    (support.linear_system): ``M(t) = a(t) M0``, ``c(t) = a(t) b``."""

    def initial_state(self, where):
        return Y0.copy()

    def operator(self, where):
        return LinearSystem().operator(where.t)

    def check_finite(self, where, y):
        assert np.all(np.isfinite(y))


_OFF_GRID = [0.3137, 0.7713]  # no multiple of the step sizes used below


def _outputs(name, dt, side, times=_OFF_GRID, sync_every=None):
    got = []
    course = None
    if sync_every is not None:
        course = Course(Instant(), regulariser=_Halve(sync_every))
    stats = simulate(_TimeDependent(), integrator(name), Steps(dt, side_steps=side, sync=sync_every is not None),
                     times, lambda w, y: got.append((w.t, y.copy())), course)
    return got, stats


@pytest.mark.parametrize("name,order", [("esdirk4", 4), ("esdirk3", 3), ("bdf2", 2)])
def test_side_step_outputs_agree_with_steps_that_land_on_them_to_the_integrators_order(name, order):
    """At two step sizes: an output time inside a step, reached by a side step, is as
    accurate as one a step lands on (within 20 %), its error falls at the integrator's
    order, and it differs from the landing step's by far less than either's error."""
    errs = []
    for dt in (0.02, 0.01):
        side, st_side = _outputs(name, dt, True)
        cut, st_cut = _outputs(name, dt, False)
        assert [t for t, _ in side] == _OFF_GRID == [t for t, _ in cut]
        assert st_side["side_steps"] == 2 and st_cut["side_steps"] == 0
        e_side = max(np.abs(y - exact(t)).max() for t, y in side)
        e_cut = max(np.abs(y - exact(t)).max() for t, y in cut)
        diff = max(np.abs(a[1] - b[1]).max() for a, b in zip(side, cut))
        assert e_side <= 1.2 * e_cut
        assert diff <= 0.5 * e_cut
        errs.append(e_side)
    assert np.log2(errs[0] / errs[1]) >= order - 0.3


def test_side_steps_leave_the_main_steps_as_without_outputs():
    """The main steps of a run with side-step outputs are those of a run without them: the
    last output is bit for bit that of a run asked for it alone, the steps are whole steps
    of dt from the start, and an output on a step's end is that step's state (no side step)."""
    dt = 0.02
    both, st_both = _outputs("esdirk4", dt, True, times=[0.3137, 0.7713])
    alone, st_alone = _outputs("esdirk4", dt, True, times=[0.7713])
    np.testing.assert_array_equal(both[-1][1], alone[-1][1])
    assert st_both["steps"] == st_alone["steps"] == int(np.ceil(0.7713 / dt))
    on_grid, st = _outputs("esdirk4", dt, True, times=[0.3, 0.6])
    assert st["side_steps"] == 0 and [t for t, _ in on_grid] == [0.3, 0.6]
    cut, _ = _outputs("esdirk4", dt, False, times=[0.3, 0.6])
    for (_, a), (_, b) in zip(on_grid, cut):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)


class _Halve:
    """A regulariser every ``every`` that halves the state (a jump the outputs must see)."""

    def __init__(self, every):
        self.every, self.n = every, 0

    def due(self, where):
        k = round(where.t / self.every)
        return k > self.n and abs(where.t - k * self.every) <= 1e-9 * self.every

    def apply(self, where, y, history, previous):
        self.n += 1
        return where, 0.5 * y, history


def test_side_steps_start_after_the_regularisation_of_the_step_before():
    """With a regulariser (state halved every 0.25, steps synchronised with it), outputs in
    the middle of an interval by side steps agree with those of steps that land on them,
    to the time error: both see the halvings before them and none after them."""
    times = [0.1377, 0.3713, 0.6211]
    side, st = _outputs("esdirk4", 0.02, True, times=times, sync_every=0.25)
    cut, _ = _outputs("esdirk4", 0.02, False, times=times, sync_every=0.25)
    assert st["side_steps"] == 3
    e_free = max(np.abs(y - exact(t)).max() for t, y in _outputs("esdirk4", 0.02, False, times=times)[0])
    for (_, a), (_, b) in zip(side, cut):
        assert np.abs(a - b).max() <= 10 * e_free  # the time error's size (2e-7 here)
    free, _ = _outputs("esdirk4", 0.02, True, times=times)
    assert np.abs(side[0][1] - free[0][1]).max() <= 10 * e_free  # before the first halving
    for (_, a), (_, b) in zip(side[1:], free[1:]):  # halved before them: far from the free run
        assert np.abs(a - b).max() > 1e-2
