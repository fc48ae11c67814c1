"""Field diagnostics on scattered points."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .basis import multi_indices, value_rows

__all__ = ["rel_l2", "rounding_floor", "roughness"]

UNIT_ROUNDOFF = 2.0**-53


def rel_l2(got: np.ndarray, exact: np.ndarray) -> float:
    """Relative L2 error, paper eq 38: ``sqrt(Σ (g − g_ex)² / Σ g_ex²)`` (absolute if ``Σ g_ex² = 0``)."""
    den = float(np.sum(np.asarray(exact) ** 2))
    num = float(np.sum((np.asarray(got) - exact) ** 2))
    return float(np.sqrt(num / den)) if den != 0.0 else float(np.sqrt(num))


def rounding_floor(matrix, data: np.ndarray, exact: np.ndarray) -> float:
    """How far floating-point rounding alone can move :func:`rel_l2` of ``matrix @ data``.

    ``u · RMS_i(Σ_j |A_ij d_j|) / RMS_i(exact_i)`` with the unit roundoff ``u = 2⁻⁵³``: a
    sum ``Σ_j A_ij d_j`` computed in floating point carries an error of a few ``u`` times
    the sum of the magnitudes of its terms, whatever the order of the additions, so the
    relative L2 error of ``A d`` against ``exact`` is known only to within about this
    floor. An order-p stencil of a second derivative has coefficients ~ 1/re², so the
    floor grows like n² while the error falls like n^-4: at fine resolutions the last
    digits of the error are rounding (that is what :meth:`Scene.tolerance` of the
    derivatives scene uses this for).
    """
    import scipy.sparse as sp

    A = sp.csr_matrix(matrix)
    mag = abs(A) @ np.abs(np.asarray(data, dtype=float).ravel())
    den = float(np.sqrt(np.mean(np.asarray(exact, dtype=float) ** 2)))
    num = float(np.sqrt(np.mean(mag**2)))
    return UNIT_ROUNDOFF * num / den if den > 0 else UNIT_ROUNDOFF * num


def roughness(points: np.ndarray, values: np.ndarray, k: int = 12, degree: int = 2,
              relative: bool = True) -> float:
    """Particle-to-particle noise of a field: ``RMS_i(v_i − q_i(x_i))`` (divided by ``RMS_i(v_i)`` if ``relative``).

    ``q_i`` is the least-squares polynomial of total degree ``degree`` through the values
    at the ``k`` nearest *other* points of ``x_i`` (offsets scaled by the farthest of
    them). For a smooth field sampled at spacing dx the result is
    ``O(dx^{degree+1})``-small; for noisy values it is of the order of the noise.
    """
    pts = np.asarray(points, dtype=float)
    v = np.asarray(values, dtype=float)
    if len(pts) < 2 or not np.all(np.isfinite(v)):
        return float("nan")
    dim = pts.shape[1]
    alphas = multi_indices(dim, degree, 0)
    k = min(k, len(pts) - 1)
    if k < len(alphas):
        return float("nan")
    dist, idx = cKDTree(pts).query(pts, k=k + 1)
    nb = idx[:, 1:]
    scale = np.maximum(dist[:, -1], 1e-300)[:, None, None]
    s = (pts[nb] - pts[:, None, :]) / scale
    P = value_rows(s, alphas)  # (N, k, M); the constant column is the value at x_i
    # batched least squares via QR
    Q, R = np.linalg.qr(P)
    rhs = np.einsum("nkm,nk->nm", Q, v[nb])
    diagR = np.abs(np.einsum("nii->ni", R))
    ok = diagR.min(axis=1) > 1e-10 * diagR.max(axis=1)
    R[~ok] = np.eye(len(alphas))
    c = np.linalg.solve(R, rhs[..., None])[..., 0]
    resid = np.where(ok, v - c[:, 0], 0.0)
    noise = float(np.sqrt(np.mean(resid**2)))
    if not relative:
        return noise
    rms = np.sqrt(np.mean(v**2))
    return noise / rms if rms > 0 else float("nan")
