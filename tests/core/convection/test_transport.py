"""Eulerian transport of a material (mmsph_core.convection.transport): the indicator and the
level function converge at the grid methods' order, a linear level function is advected
exactly, a constant stays constant."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core.convection import initial_points
from mmsph_core.convection.flow import Flow, velocity_derivative
from mmsph_core.convection.materials import Material
from mmsph_core.methods import get_method

from support.convection_models import grid_model, particle_model


# ------------------------------------------------------------------ Eulerian transport
def _even(p):
    """A smooth field even at every wall, with its moments (the indicator route's walls)."""
    x, z = np.pi * p[:, 0], np.pi * p[:, 1]
    return {"f": np.cos(x) * np.cos(z), "fx": -np.pi * np.sin(x) * np.cos(z),
            "fy": -np.pi * np.cos(x) * np.sin(z), "fxy": np.pi**2 * np.sin(x) * np.sin(z)}


def _general(p):
    """A smooth field of no parity at the walls, with its moments (the level route's walls:
    one-sided closures)."""
    x, z = p[:, 0], p[:, 1]
    a, b = 2.0 * x + 0.4, 1.3 * z
    return {"f": np.sin(a) * np.cos(b) + x * z, "fx": 2.0 * np.cos(a) * np.cos(b) + z,
            "fy": -1.3 * np.sin(a) * np.sin(b) + x, "fxy": -2.6 * np.cos(a) * np.sin(b) + 1.0}


def _transport_error(method, n, field, dt=2e-4, t_end=0.01):
    """Advect a smooth field (``field``: its moments at points) with the grid method's own
    operators for the material block (ESDIRK4, the T block left out), against the exact
    value at the foot of the backward trajectory: RMS error at t_end."""
    from mmsph_core.integrators import integrator

    shape = "indicator" if field is _even else "level"
    # the material block exists; its initial field is replaced below
    run = grid_model(method, n, Flow(20.0, 0.04), radius=3.9 / n, material=Material("layer", shape))
    model, start = run.model, run.start
    N = n * n
    nT = model.n_moments * N
    pts = start.x
    moments = field(pts)
    y = np.concatenate([model.initial_state(start)[:nT]] + [moments[m] for m in model.method.moments(2)])

    class Material_only:
        def operator(self, t):
            M, c = model.operator(start.moved(start.x, t))
            return M[nT:, nT:], c[nT:]

    st = integrator("esdirk4")
    yc, t = y[nT:], 0.0
    while t < t_end - 1e-15:
        yc = st.step(Material_only(), t, dt, yc)
        t += dt
    back, _ = model.flow.advect(pts, t_end, 0.0, 0.002)
    return float(np.sqrt(np.mean((yc[:N] - field(back)["f"]) ** 2)))


@pytest.mark.parametrize("field", [_even, _general], ids=["indicator", "level"])
@pytest.mark.parametrize("method,order", [("fd", 4), ("ido", 4)])
def test_grid_material_transport_converges_at_its_order(method, order, field):
    e = [_transport_error(method, n, field) for n in (16, 32)]
    assert np.log2(e[0] / e[1]) > order - 0.5, e


@pytest.mark.parametrize("method", ["fd", "ido"])
def test_a_linear_level_function_is_advected_exactly(method):
    """The level block's rate at every node, walls included (one-sided closures), is the
    exact ``−a u·∇φ`` of a linear φ, and for ido the exact rates of its derivative moments
    (``−a ∂(u·∇φ)``): the semi-discrete transport keeps a linear level function exactly."""
    n, t = 12, 0.013
    flow = Flow(100.0, 0.04)
    run = grid_model(method, n, flow, radius=3.9 / n, material=Material("disk"))
    model, start = run.model, run.start
    N, pts = n * n, start.x
    nT = model.n_moments * N
    gx, gz = 0.7, -1.1  # φ = 0.3 + 0.7 x − 1.1 z
    phi = {"f": 0.3 + gx * pts[:, 0] + gz * pts[:, 1], "fx": np.full(N, gx), "fy": np.full(N, gz),
           "fxy": np.zeros(N)}
    M, c = model.operator(start.moved(pts, t))
    rate = M[nT:, nT:] @ np.concatenate([phi[m] for m in model.method.moments(2)]) + c[nT:]
    a = flow.amplitude(t)
    beta = {"f": (0, 0), "fx": (1, 0), "fy": (0, 1), "fxy": (1, 1)}
    for k, m in enumerate(model.method.moments(2)):
        u, w = velocity_derivative(pts, flow.peclet, beta[m], amplitude=a)
        exact = -(u * gx + w * gz)
        np.testing.assert_allclose(rate[k * N:(k + 1) * N], exact, rtol=0, atol=1e-9 * flow.peclet * n**2)


@pytest.mark.parametrize("field", ["indicator", "level"])
@pytest.mark.parametrize("method", ["fd", "ido", "mado"])
def test_transport_keeps_a_constant_exactly(method, field):
    """The advection of a constant field is zero, to rounding, on the grids and on a
    fixed cloud (the indicator's even walls, the level function's one-sided closures)."""
    n = 12
    flow = Flow(100.0, 0.04)
    if get_method(method).lattice:
        run = grid_model(method, n, flow, radius=3.9 / n, material=Material("disk", field))
    else:
        run = particle_model(method, initial_points(n, 0.2, 0), flow, radius=3 * 0.7 / n, h=0.7 / n, moving=False,
                             material=Material("disk", field))
    model = run.model
    M, c = model.operator(run.start.moved(run.start.x, 0.013))
    nT = model.n_moments * n * n
    ones = np.concatenate([np.ones(n * n)] + [np.zeros(n * n)] * (model.n_moments - 1))
    rate = M[nT:, nT:] @ ones + c[nT:]
    assert np.abs(rate).max() < 1e-9 * abs(flow.amplitude(0.013)) * 100 * n, np.abs(rate).max()
