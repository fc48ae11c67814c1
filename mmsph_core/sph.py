"""Classic ("naive") SPH operators, paper eqs 34-36, as sparse matrices.

With particle volumes ``ΔV_j`` (``dx^d`` from the particle spacing), kernel ``W`` of
smoothing length ``h`` (support ``2h``) and ``∇_i W_ij = W'(r_ij) (x_i − x_j) / r_ij``:

    f_i   ≈ Σ_j ΔV_j f_j W_ij                                   (34)
    ∇f_i  ≈ Σ_j ΔV_j f_j ∇_i W_ij                               (35)
    ∇²f_i ≈ 2 Σ_j ΔV_j (f_j − f_i) (x_ji · ∇_i W_ij) / r_ij²    (36, Brookshaw)

with ``x_ji = x_j − x_i``, so ``x_ji · ∇_i W_ij = −r W'(r)`` > 0. The sum in (34) includes
``j = i``; (35) and (36) do not need it. These are the textbook forms the paper compares
against: (35) is not even 0th-order consistent on irregular points and (36) is 0th
order at best, which the tests show.

Only ``f``, first derivatives and ``lap`` exist; any other target raises
:class:`NotAvailable` (the pipeline reports it as NaN with a reason).
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from .basis import parse_target
from .operator import FitDiagnostics, FitError, Operator
from .neighbors import Box, Parity, check_points, find_neighbors
from .weights import kernel as get_kernel

__all__ = ["NotAvailable", "sph_operators", "SPH_TARGETS"]


class NotAvailable(ValueError):
    """A target derivative that a method cannot give."""


def SPH_TARGETS(dim: int) -> tuple[str, ...]:
    return ("f",) + tuple("f" + a for a in "xyz"[:dim]) + ("lap",)


def sph_operators(points: np.ndarray, targets, h: float, kernel: str = "cubic", volume: float | None = None,
                  box: Box | None = None, parity: Parity | None = None, conductivity=None) -> Operator:
    """Build the classic SPH operators (eqs 34-36) on a point cloud.

    Parameters
    ----------
    points : (N, d)
    targets : subset of ``f``, ``fx``, ``fy``, ``fz``, ``lap``
    h : smoothing length (absolute); the kernel support is ``2h``
    kernel : ``"cubic"`` or ``"wendland"``
    volume : particle volume ΔV (default: box volume / N, i.e. ``dx^d`` on a lattice)
    box, parity : mirror images across the walls with these rules (affine operators)
    conductivity : (N,) κ per point, or None; given, ``lap`` is ``∇·(κ∇f)`` by eq 36 with
        the pair's harmonic mean ``κ_ij = 2κ_iκ_j/(κ_i + κ_j)`` (Cleary & Monaghan 1999;
        an image carries its particle's κ)

    Returns
    -------
    Operator with ``method="sph"``, one moment (values).

    Raises
    ------
    FitError
        if some point has no neighbour within the support (its stencil would be empty:
        ∇²f = 0 and the point's value frozen, silently).
    """
    pts = check_points(points, "points")
    n, dim = pts.shape
    targets = tuple(dict.fromkeys(targets))
    allowed = SPH_TARGETS(dim)
    for t in targets:
        parse_target(t, dim)  # raises on names that do not exist at all
        if t not in allowed:
            raise NotAvailable(f"classic SPH cannot give {t!r}; it gives {allowed}")
    if not np.isfinite(h) or h <= 0:
        raise ValueError(f"h must be finite and > 0, got {h}")
    K = get_kernel(kernel)
    if volume is None:
        span = np.prod(np.asarray(box.hi) - np.asarray(box.lo)) if box is not None else 1.0
        volume = span / n
    t0 = time.perf_counter()
    nb = find_neighbors(pts, radius=K.support * h, box=box, mirror=parity is not None)
    t_nb = time.perf_counter() - t0
    counts = nb.counts()
    lonely = np.flatnonzero(counts == 0)
    if len(lonely):
        i = int(lonely[0])
        raise FitError(f"classic SPH: {len(lonely)} of {n} points have no neighbour within the kernel support "
                       f"2h = {K.support * h:.4g}; first: point {i} at {pts[i].tolist()}. Its sums would be its own "
                       "value only (no derivative information): use a larger h")
    t0 = time.perf_counter()
    rows = nb.rows()
    cols = nb.indices
    r = np.sqrt(np.einsum("ij,ij->i", nb.offsets, nb.offsets))
    if parity is not None:
        sigma, kappa = parity.image_map(nb.flips, dim)
    else:
        sigma, kappa = np.ones(len(cols)), np.zeros(len(cols))
    W = K(r, h, dim)
    dW = K.dr(r, h, dim)
    with np.errstate(divide="ignore", invalid="ignore"):
        dW_over_r = np.where(r > 0, dW / r, 0.0)
    shape = (n, n)
    matrices, offsets = {}, {}
    for t in targets:
        if t == "f":
            vals = volume * W
            A = sp.csr_matrix((vals * sigma, (rows, cols)), shape=shape) + sp.identity(n, format="csr") * (
                volume * K(0.0, h, dim))
            c = np.bincount(rows, weights=vals * kappa, minlength=n)
        elif t == "lap":
            # 2 dV (f_j - f_i) (-W'/r): x_ji . grad_i W = -r W'
            vals = -2.0 * volume * dW_over_r
            if conductivity is not None:
                kap = np.asarray(conductivity, float)
                if kap.shape != (n,) or not np.all(np.isfinite(kap) & (kap > 0)):
                    raise ValueError(f"conductivity must be {n} finite numbers > 0, one per point")
                vals = vals * (2.0 * kap[rows] * kap[cols] / (kap[rows] + kap[cols]))
            A = sp.csr_matrix((vals * sigma, (rows, cols)), shape=shape) - sp.diags(
                np.bincount(rows, weights=vals, minlength=n))
            c = np.bincount(rows, weights=vals * kappa, minlength=n)
        else:
            k = "xyz".index(t[1])
            # grad_i W_ij = W' (x_i - x_j)/r = -W'/r * offset
            vals = -volume * dW_over_r * nb.offsets[:, k]
            A = sp.csr_matrix((vals * sigma, (rows, cols)), shape=shape)
            c = np.bincount(rows, weights=vals * kappa, minlength=n)
        A = A.tocsr()
        A.sum_duplicates()
        matrices[t] = A
        offsets[t] = c
    diag = FitDiagnostics(n_neighbors=counts, cond=np.ones(n), radius=nb.radius,
                          radius_factor=np.ones(n), n_unknowns=0)
    return Operator(method="sph", dim=dim, n_moments=1, matrices=matrices, offsets=offsets,
                    diagnostics=diag, timings={"neighbors": t_nb, "weights": time.perf_counter() - t0})
