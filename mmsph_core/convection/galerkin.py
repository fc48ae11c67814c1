"""The Galerkin system of the convection problem: the spectral basis, its truncation, and
``da/dt = L a + b``.

Galerkin expansion ``T = 1 - z + theta``,
``theta = sum_{m=0}^{M-1} sum_{n=1}^{N} a_mn(t) cos(m pi x) sin(n pi z)``,
which satisfies every boundary condition exactly. With ``C_k = cos(k pi x)`` and
``S_k = sin(k pi z)`` (``C_{-1} = C_1``, ``S_0 = 0``) the advection of one basis function is
exactly a combination of its four diagonal neighbours (the triads)::

    u . grad(C_m S_n) = (pi U / 4) [ (m + n) C_{m-1} S_{n+1} + (m - n) C_{m-1} S_{n-1}
                                   + (n - m) C_{m+1} S_{n+1} - (m + n) C_{m+1} S_{n-1} ]

and the advection of the base state gives the forcing ``-u . grad(1 - z) = w = U C_1 S_1``.
Dropping the modes outside the truncation (the Galerkin projection, the basis being
orthogonal) gives ``da/dt = L a + b`` with the constant sparse matrix
``L = -pi^2 diag(m^2 + n^2) - A`` and ``b = U e_(1,1)``. Hence, with ``a(0) = 0``,

    a_s = -L^{-1} b,        a(t) = a_s + expm(t L) (0 - a_s).

The steady state is one sparse LU solve (plus one step of iterative refinement); the
transient is the action of the matrix exponential (Al-Mohy & Higham's truncated Taylor
method, ``scipy.sparse.linalg.expm_multiply``) marched from checkpoint to checkpoint, so
several output times cost about as much as the latest one (cost ~ ``||L||_1 t`` sparse
products, ``||L||_1 ~ 2 pi^2 K^2``). Contour-integral / rational approximations of
``exp`` were considered and rejected: the numerical range of ``L`` only lies inside the
parabola ``|Im z| <= U sqrt(-Re z)`` and the spectrum really is strongly oscillatory
(measured ``max |Im lambda| = 7.6e4`` against ``max |Re lambda| = 8.9e4`` at U = 400),
so a contour enclosing it needs ``O(t U^2)`` complex solves; dense diagonalisation is
ill-conditioned (``L`` is far from normal) and costs ``O((MN)^3)``.

Mode rule (``modes=None``)
--------------------------
``M = ceil(3.7 sqrt(U)) + 6`` cosine modes, ``N = ceil(4.0 sqrt(U)) + 6`` sine modes
(e.g. U = 0 -> (6, 6), 10 -> (18, 19), 100 -> (43, 46), 400 -> (80, 86),
1000 -> (124, 133)). Measured on the steady state for 1 <= U <= 2000: the last retained
coefficients fall below ``1e-14 max|a|`` once ``M >= 3.7 sqrt(U) + 4`` and
``N >= 4.0 sqrt(U) + 4`` (thermal layers are ``O(U^-1/2)`` thick; the z direction, with
the plate boundary layers, needs slightly more modes; the decay is faster than
exponential). The transient (measured at U = 100, 400, 1000 for 5e-4 <= t <= 0.06)
never needs more than the steady state plus one mode. The
rule is checked a posteriori: if the steady tail (:meth:`ConvectionReference.truncation_tail`)
exceeds ``1e-13``, both counts grow by 20 % until it does not. Nusselt numbers are then
converged to ~1e-14 relative (far better than the 1e-10 aimed at), ``T`` pointwise to
~1e-13 and ``lapT`` to ~1e-11 relative (tested against ``1.5 M, 1.5 N``).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .flow import check_peclet

__all__ = ["auto_modes", "galerkin_system", "expm_march"]


def auto_modes(peclet: float) -> tuple[int, int]:
    """Truncation ``(M, N)`` chosen for a Peclet number when ``modes=None``.

    ``M = ceil(3.7 sqrt(U)) + 6``, ``N = ceil(4.0 sqrt(U)) + 6``: the measured counts at
    which the steady coefficients' tail drops below ``1e-14`` of their maximum, plus two
    (see the module docstring).

    Parameters
    ----------
    peclet : float
        Velocity amplitude ``U >= 0`` of eq. 39.

    Returns
    -------
    (int, int)
        ``M`` cosine modes (``m = 0..M-1``) in x, ``N`` sine modes (``n = 1..N``) in z.
    """
    r = np.sqrt(check_peclet(peclet))
    return int(np.ceil(3.7 * r)) + 6, int(np.ceil(4.0 * r)) + 6


def _triads(m: np.ndarray, n: np.ndarray):
    """Targets and coefficients (per unit ``pi U / 4``) of ``u . grad(C_m S_n)``.

    Returns a list of ``(m_target, n_target, coefficient)`` arrays, one entry per
    neighbour; ``C_{-1} = C_1`` is folded in, ``S_0 = 0`` targets are kept (callers drop
    them with the other out-of-range targets).
    """
    return [(np.abs(m - 1), n + 1, (m + n).astype(float)),
            (np.abs(m - 1), n - 1, (m - n).astype(float)),
            (m + 1, n + 1, (n - m).astype(float)),
            (m + 1, n - 1, -(m + n).astype(float))]


def galerkin_system(peclet: float, M: int, N: int, reduce_symmetry: bool = True):
    """Sparse Galerkin system ``da/dt = L a + b`` of eq. 40 in the basis ``cos(m pi x) sin(n pi z)``.

    ``L = -pi^2 diag(m^2 + n^2) - A`` with ``A`` the projection of ``u . grad`` (triad
    formula in the module docstring, velocity eq. 39) and ``b = U e_(1,1)`` the advection
    of the base state ``1 - z`` (eq. 43); the basis satisfies the BCs of eq. 42. Modes ``0 <= m < M``, ``1 <= n <= N``; with
    ``reduce_symmetry`` only those with ``m + n`` even (an exactly invariant subspace that
    contains ``b`` and ``a(0) = 0``).

    Parameters
    ----------
    peclet : float
        ``U >= 0``.
    M, N : int
        Truncation, ``M >= 2``, ``N >= 1``.
    reduce_symmetry : bool, optional
        Keep only the ``m + n`` even modes (default) or all ``M N`` modes.

    Returns
    -------
    L : scipy.sparse.csc_matrix, shape (K, K)
    b : ndarray, shape (K,)
    m, n : ndarray of int, shape (K,)
        Wavenumbers of the unknowns, ordered by ``m`` then ``n``.

    Raises
    ------
    ValueError
        Negative or non-finite ``peclet``; ``M < 2`` or ``N < 1``.
    """
    U = check_peclet(peclet)
    if M < 2 or N < 1:
        raise ValueError(f"modes need M >= 2 cosine modes and N >= 1 sine modes, got (M, N) = ({M}, {N})")
    mm, nn = np.meshgrid(np.arange(M), np.arange(1, N + 1), indexing="ij")
    keep = ((mm + nn) % 2 == 0) if reduce_symmetry else np.ones(mm.shape, dtype=bool)
    m, n = mm[keep], nn[keep]
    k = m.size
    index = np.full((M + 1, N + 2), -1, dtype=np.int64)   # padded: out-of-range -> -1
    index[m, n] = np.arange(k)
    rows, cols, vals = [np.arange(k)], [np.arange(k)], [-np.pi ** 2 * (m ** 2 + n ** 2)]
    scale = np.pi * U / 4.0
    if U > 0:
        for mt, nt, c in _triads(m, n):
            tgt = index[np.minimum(mt, M), nt]          # n - 1 >= 0 and n + 1 <= N + 1 always
            ok = (tgt >= 0) & (c != 0)
            rows.append(tgt[ok])
            cols.append(np.flatnonzero(ok))
            vals.append(-scale * c[ok])
    L = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(k, k))
    L.sum_duplicates()
    b = np.zeros(k)
    b[index[1, 1]] = U
    return L, b, m, n


def expm_march(L, traceL, e0: np.ndarray, dt: float) -> np.ndarray:
    """``expm(dt L) e0`` (``dt`` finite, ``>= 0``)."""
    if dt == 0.0 or not np.any(e0):
        return e0.copy()
    return spla.expm_multiply(L * dt, e0, traceA=traceL * dt)
