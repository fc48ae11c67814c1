"""The prescribed flow (mmsph_core.convection.flow, eq. 39): the velocity against the formula,
its mirror extension, particle paths (on streamlines, in the box, back at one period, along
the exact paths)."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core.convection import initial_points
from mmsph_core.convection.flow import Flow, advect, velocity, velocity_gradient

from support.flow import _paths, _vel


# --------------------------------------------------------------------------- velocity
def test_velocity_formula_divergence_orientation_and_gradient():
    rng = np.random.default_rng(1)
    p = rng.uniform(0, 1, (50, 2))
    U = 37.0
    u, w = velocity(p, U)
    ue, we = _vel(p[:, 0], p[:, 1], U)
    np.testing.assert_allclose(u, ue, rtol=0, atol=1e-13)
    np.testing.assert_allclose(w, we, rtol=0, atol=1e-13)
    ux, uz, wx, wz = velocity_gradient(p, U)
    np.testing.assert_allclose(ux + wz, 0.0, atol=1e-12)        # divergence-free
    h = 1e-6
    for k, (du, dw) in enumerate([(ux, wx), (uz, wz)]):
        e = np.zeros(2)
        e[k] = h
        up, wp = _vel(*(p + e).T, U)
        um, wm = _vel(*(p - e).T, U)
        np.testing.assert_allclose(du, (up - um) / (2 * h), atol=1e-6 * U)
        np.testing.assert_allclose(dw, (wp - wm) / (2 * h), atol=1e-6 * U)
    # clockwise: rising on the left, rightwards at the top; no flow through the walls
    walls = np.array([[0.0, 0.3], [1.0, 0.7], [0.4, 0.0], [0.6, 1.0]])
    u, w = velocity(walls, U)
    assert abs(u[0]) < 1e-12 and abs(u[1]) < 1e-12 and abs(w[2]) < 1e-12 and abs(w[3]) < 1e-12
    u, w = velocity(np.array([[0.25, 0.5], [0.5, 0.75]]), U)
    assert w[0] > 0 and u[1] > 0


def test_velocity_mirror_extension_outside_box():
    p = np.array([[0.2, 0.3], [0.9, 0.6]])
    mirror = np.array([[-0.2, 0.3], [1.1, 0.6]])             # images across x = 0 and x = 1
    u, w = velocity(p, 5.0)
    um, wm = velocity(mirror, 5.0, allow_outside=True)
    np.testing.assert_allclose(um, -u, atol=1e-14)
    np.testing.assert_allclose(wm, w, atol=1e-14)
    with pytest.raises(ValueError, match="box"):
        velocity(mirror, 5.0)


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


# ------------------------------------------------------------------ the flow
def test_particles_return_to_their_start_at_one_period():
    """Steps of the reversing flow, uneven and many: every particle is back at t = P to the
    trajectory tolerance (RK4 substeps with π U |Δs| ≤ 0.02: ~1e-11), and at P/2 the cloud
    is strained (a particle moved by more than 0.1)."""
    flow = Flow(100.0, 0.04)
    x0 = initial_points(16, 0.2, 3)
    x, t = x0.copy(), 0.0
    for dt in np.diff(np.sort(np.r_[0.0, np.random.default_rng(1).uniform(0, 0.04, 37), 0.04])):
        x, out = flow.advect(x, t, t + dt)
        t += dt
        assert out == 0
        if abs(t - 0.02) < 1e-3:
            assert np.abs(x - x0).max() > 0.1
    assert abs(t - 0.04) < 1e-15
    assert np.abs(x - x0).max() < 1e-9, np.abs(x - x0).max()
    with pytest.raises(ValueError, match="period must be a finite number >= 0"):
        Flow(100.0, -1.0)


def test_steady_flow_moves_particles_along_the_exact_paths():
    """The steady flow's advection (RK4 substeps with π U Δt ≤ 0.02: ~1e-11 per unit
    strain) against an independent integration of the paths: 1e-8 after 0.02 time units (6
    strain times, measured 1.8e-9); a wrong RK4 weight is off by far more."""
    x0 = initial_points(8, 0.1, 0)
    got, out = Flow(100.0).advect(x0, 0.01, 0.03)
    assert out == 0
    np.testing.assert_allclose(got, _paths(x0, 0.01, 0.03, Flow(100.0)), rtol=0, atol=1e-8)
