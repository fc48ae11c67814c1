"""The Galerkin system of the convection problem (mmsph_core.convection.galerkin): the operator
against quadrature written independently here, the skew advection, the diffusion of a mode."""
from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

from mmsph_core.convection.galerkin import expm_march, galerkin_system

from support.flow import _midpoint, _project, _vel


PI = np.pi


# --------------------------------------------------------------------------- operator
def test_operator_matches_quadrature_of_the_advection_term():
    """L_ij = <phi_i, lap phi_j - u.grad phi_j> / <phi_i, phi_i>, b_i = <phi_i, w> / <phi_i, phi_i>."""
    U, M, N = 3.7, 7, 6
    L, b, m, n = galerkin_system(U, M, N, reduce_symmetry=False)
    q = 64                                                   # exact for these trig products
    x, wx = _midpoint(q)
    z, wz = _midpoint(q)
    X, Z = np.meshgrid(x, z, indexing="ij")
    u, w = _vel(X, Z, U)
    Lq = np.zeros((m.size, m.size))
    for j, (mj, nj) in enumerate(zip(m, n)):
        phi = np.cos(mj * PI * X) * np.sin(nj * PI * Z)
        phix = -mj * PI * np.sin(mj * PI * X) * np.sin(nj * PI * Z)
        phiz = nj * PI * np.cos(mj * PI * X) * np.cos(nj * PI * Z)
        lap = -PI ** 2 * (mj ** 2 + nj ** 2) * phi
        c = _project(lap - u * phix - w * phiz, x, wx, z, wz, M, N)
        Lq[:, j] = c[m, n - 1]
    np.testing.assert_allclose(L.toarray(), Lq, rtol=0, atol=1e-11 * np.abs(Lq).max())
    # the advection part is really there (guard against a vacuous comparison)
    assert np.abs(Lq - np.diag(np.diag(Lq))).max() > 1.0
    bq = _project(w, x, wx, z, wz, M, N)[m, n - 1]          # -u.grad(1 - z) = w
    np.testing.assert_allclose(b, bq, rtol=0, atol=1e-12 * U)


def test_advection_is_skew_in_L2_and_conserves_parity():
    U, M, N = 50.0, 20, 17
    L, _, m, n = galerkin_system(U, M, N, reduce_symmetry=False)
    A = -(L - sp.diags(L.diagonal())).toarray()
    W = np.diag(np.where(m == 0, 0.5, 0.25))                 # <phi_i, phi_i>
    np.testing.assert_allclose(W @ A + (W @ A).T, 0.0, atol=1e-12 * np.abs(A).max())
    i, j = np.nonzero(A)
    assert np.all((m[i] + n[i]) % 2 == (m[j] + n[j]) % 2)   # triads keep m + n parity
    assert np.all(np.abs(m[i] - m[j]) == 1) and np.all(np.abs(n[i] - n[j]) == 1)


def test_diffusion_of_a_single_mode():
    """U = 0: L is diagonal and expm(tL) e_(m,n) = exp(-pi^2 (m^2 + n^2) t) e_(m,n)."""
    L, _, m, n = galerkin_system(0.0, 6, 6, reduce_symmetry=False)
    k = int(np.flatnonzero((m == 2) & (n == 3))[0])
    e0 = np.zeros(m.size)
    e0[k] = 0.7
    for t in (1e-3, 0.02, 0.1):
        e = expm_march(L, L.diagonal().sum(), e0, t)
        assert abs(e[k] - 0.7 * math.exp(-PI ** 2 * 13 * t)) < 1e-15
        assert np.abs(np.delete(e, k)).max() == 0.0
