"""Topic: temporal convergence of the convection problem's time integration, end to end.

* On the fixed operators of the convection scene (constant ``M``, ``c``), measured against
  the exact solution ``expm``: halving dt divides the error by ``2^p`` within 15 % (p the
  integrator's order), for the Eulerian fd grid operator and for IDO-SPH (mado) and lsq on
  a jittered cloud.
* Across remeshings (moving IDO-SPH, reset every half strain time, steps ending on the
  remesh times): the time error, measured against a run with an 8 times smaller step than
  the smallest, falls at every halving; and err_T at a fixed output time converges to its
  dt → 0 value once the remesh schedule does not depend on dt (before ``remesh_sync`` it
  moved by a factor 2)."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core.convection import initial_points
from mmsph_core.integrators import INTEGRATORS
from pipeline.cases import run_case

from support.cases import _case
from support.convection_models import grid_model, particle_model
from support.fixed_systems import Fixed, fixed_step_errors
from support.linear_system import NAMES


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


@pytest.mark.parametrize("name", ["bdf2", "esdirk3", "esdirk4"])
@pytest.mark.parametrize("method", ["mado", "lsq"])
def test_order_on_a_fixed_jittered_cloud(method, name):
    """n = 10, noise 0.2, U = 20, the operators of the convection scene (Eulerian form on
    a fixed cloud), 0.01 time units in 4 … 32 steps against expm."""
    n = 10
    dx = 1.0 / n
    model = particle_model(method, initial_points(n, 0.2, 1), 20.0, radius=3 * (0.7 if method == "mado" else 1.3) * dx,
                           h=1.3 * dx, order=5, moving=False, cond_max=1e6)
    assert_nominal_order(name, model, 0.01, (4, 8, 16, 32))


def _moving(dt, integ, n=12, t=0.01, **kw):
    return run_case("convection", _case(method="mado", n=n, peclet=100.0, output_times=[t], dt=dt, integrator=integ,
                                        **kw))


@pytest.mark.parametrize("integ", ["esdirk3", "bdf2"])
def test_time_error_falls_across_remeshings(integ):
    """Moving IDO-SPH, n = 12, U = 100, to t = 0.01: six resets onto the initial cloud.
    Measured time error (RMS of T against dt = 1.5625e-5): esdirk3 5.0e-5, 2.5e-5,
    4.5e-6 and bdf2 8.6e-4, 4.8e-4, 1.5e-4 for dt = 5e-4, 2.5e-4, 1.25e-4 (at h = 0.7).
    The resets restart the one-step method cleanly, but they inject rough, stiff
    components, so the observed order across remeshings is below the nominal one
    (1.0-2.5 for esdirk3, 0.8-1.7 for bdf2) and only a fall by 1.5 per halving is asserted;
    the nominal orders hold on the fixed cloud (test above)."""
    dts = (5e-4, 2.5e-4, 1.25e-4)
    ref = _moving(dts[-1] / 8, integ)
    errs = []
    for dt in dts:
        ds = _moving(dt, integ)
        assert int(ds.n_remesh) == int(ref.n_remesh) == 6
        np.testing.assert_allclose(ds.px.values, ref.px.values, atol=1e-9)  # same particles, same places
        errs.append(float(np.sqrt(np.mean((ds["T"].values - ref["T"].values) ** 2))))
    errs = np.array(errs)
    assert np.all(errs[:-1] / errs[1:] > 1.5), errs


def test_err_T_converges_in_dt_once_the_remesh_schedule_does_not_depend_on_it():
    """dt_study's old finding (n = 16, t = 0.05, h = 1.3, bdf2): err_T 6.8e-3, 1.0e-2,
    1.4e-2 for dt = 5e-4, 2.5e-4, 1.25e-4 ("growing" as dt shrinks), because a remeshing
    happened at the first step past the interval, so t = 0.05 fell at a dt-dependent phase
    of the remesh cycle, in which err_T varies by a factor 5.

    With the steps ending on the remesh times (the default) err_T converges to its
    dt → 0 value (measured, esdirk3, h = 0.7: 3.154e-3, 3.263e-3, 3.236e-3). It may
    approach that value from below, because the time error can cancel part of the spatial
    error, so "never grows" is not the criterion; its distance to the dt → 0 value (a run at
    dt = 3.125e-5) falls at every halving and stays below 5 %. Without the sync err_T still
    moves by a factor 2 (1.72e-3, 3.26e-3, 3.49e-3)."""
    dts = (5e-4, 2.5e-4, 1.25e-4)
    limit = float(_moving(3.125e-5, "esdirk3", n=16, t=0.05).err_T[0])
    synced = np.array([float(_moving(dt, "esdirk3", n=16, t=0.05).err_T[0]) for dt in dts])
    dev = np.abs(synced - limit)
    assert np.all(dev[:-1] / dev[1:] > 1.5) and np.all(dev < 0.05 * limit), (synced, limit)
    unsynced = np.array([float(_moving(dt, "esdirk3", n=16, t=0.05, remesh_sync=False).err_T[0]) for dt in dts])
    assert unsynced.max() / unsynced.min() > 1.5, unsynced
