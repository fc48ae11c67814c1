"""Eulerian transport of a material indicator (mmsph_core.convection.transport): the grid
methods converge at their order, a constant stays constant."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core.convection import initial_points
from mmsph_core.convection.flow import Flow
from mmsph_core.convection.materials import Material
from mmsph_core.convection.transport import EulerianOperator
from mmsph_core.methods import get_method

from support.convection_models import grid_model, particle_model


# ------------------------------------------------------------------ Eulerian transport
def _transport_error(method, n, dt=2e-4, t_end=0.01):
    """Advect a smooth indicator C0 = cos(πx) cos(πz) (even at every wall) with the grid
    method's own operators (ESDIRK4, the T block frozen), against the exact value at the
    foot of the backward trajectory: RMS error at t_end."""
    from mmsph_core.integrators import integrator

    # the material block exists; its initial field is replaced below
    run = grid_model(method, n, Flow(20.0, 0.04), radius=3.9 / n, material=Material("layer"))
    model, start = run.model, run.start
    N = n * n
    nT = model.n_moments * N
    pts = start.x
    x, z = np.pi * pts[:, 0], np.pi * pts[:, 1]
    moments = {"f": np.cos(x) * np.cos(z), "fx": -np.pi * np.sin(x) * np.cos(z),
               "fy": -np.pi * np.cos(x) * np.sin(z), "fxy": np.pi**2 * np.sin(x) * np.sin(z)}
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
    exact = np.cos(np.pi * back[:, 0]) * np.cos(np.pi * back[:, 1])
    return float(np.sqrt(np.mean((yc[:N] - exact) ** 2)))


@pytest.mark.parametrize("method,order", [("fd", 4), ("ido", 4)])
def test_grid_indicator_transport_converges_at_its_order(method, order):
    e = [_transport_error(method, n) for n in (16, 32)]
    assert np.log2(e[0] / e[1]) > order - 0.5, e


@pytest.mark.parametrize("method", ["fd", "ido", "mado"])
def test_transport_keeps_a_constant_exactly(method):
    """The advection of a constant indicator is zero, to rounding, on the grids and on a
    fixed cloud (all walls even)."""
    n = 12
    flow = Flow(100.0, 0.04)
    if get_method(method).lattice:
        run = grid_model(method, n, flow, radius=3.9 / n, material=Material("disk"))
    else:
        run = particle_model(method, initial_points(n, 0.2, 0), flow, radius=3 * 0.7 / n, h=0.7 / n, moving=False,
                             material=Material("disk"))
    model = run.model
    M, c = model.operator(run.start.moved(run.start.x, 0.013))
    nT = model.n_moments * n * n
    ones = EulerianOperator.material_state(np.ones(n * n), model.n_moments)
    rate = M[nT:, nT:] @ ones + c[nT:]
    assert np.abs(rate).max() < 1e-9 * abs(flow.amplitude(0.013)) * 100 * n, np.abs(rate).max()
