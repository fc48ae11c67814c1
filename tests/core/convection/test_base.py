"""What every convection model shares (mmsph_core.convection.base): the steady state and the
Nusselt numbers of every cell of Table 1 (Eulerian form) converge to the reference."""
from __future__ import annotations

import numpy as np
import pytest

from mmsph_core.convection import initial_points
from mmsph_core.convection.reference import ConvectionReference

from support.convection_models import grid_model, particle_model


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
