"""Constant linear systems ``dy/dt = M y + c`` with their exact solution by expm: a stiff
diffusion matrix, and the observed order of an integrator on fixed steps against expm."""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from support.linear_system import integrator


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
