"""The convection problem written out independently of the library: the velocity of eq. 39,
the quadrature that projects a field on the Galerkin basis, and particle paths integrated
by scipy (DOP853)."""
from __future__ import annotations

import numpy as np

from mmsph_core.convection.flow import Flow


PI = np.pi


def _vel(x, z, U):
    """Eq. 39, written out again independently of the module."""
    return -U * np.sin(PI * x) * np.cos(PI * z), U * np.cos(PI * x) * np.sin(PI * z)


def _midpoint(q):
    """Midpoint rule on [0, 1]: exact for cos(k pi x), sin(k pi x) products with k < 2q."""
    return (np.arange(q) + 0.5) / q, np.full(q, 1.0 / q)


def _project(field_on_grid, x, wx, z, wz, M, N):
    """Coefficients c_mn of ``field`` on cos(m pi x) sin(n pi z), m < M, 1 <= n <= N."""
    C = np.cos(PI * np.outer(np.arange(M), x)) * wx            # (M, qx)
    S = np.sin(PI * np.outer(np.arange(1, N + 1), z)) * wz     # (N, qz)
    norm = np.where(np.arange(M) == 0, 0.5, 0.25)[:, None]
    return (C @ field_on_grid @ S.T) / norm                    # grid indexed [ix, iz]


def _paths(x0, t0, t1, flow: Flow):
    """The particles' positions at t1, integrated independently of mmx's RK4 substeps: scipy's
    DOP853 on dx/dt = u(x) a(t) to rtol 1e-12 (a = cos(πt/P), or 1 for the steady flow)."""
    from scipy.integrate import solve_ivp

    from mmsph_core.convection.flow import velocity

    def rhs(t, y):
        u, w = velocity(y.reshape(-1, 2), flow.peclet, allow_outside=True)
        return flow.amplitude(t) * np.stack([u, w], axis=1).ravel()

    sol = solve_ivp(rhs, (t0, t1), x0.ravel(), method="DOP853", rtol=1e-12, atol=1e-14)
    return sol.y[:, -1].reshape(-1, 2)
