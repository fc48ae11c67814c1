"""Weighted least-squares derivative operators: LSQ-FD / LSQ-SPH and multi-moment (MADO).

One machinery, two samplings (Table 1, columns B and C):

* ``sampling="value"`` — plain least squares, the diffuse approximation through ``f_i``
  (eqs 7-14). For target ``i`` and neighbours ``j`` with offsets ``Δ = x_j − x_i``::

      R_j = −f_j + f_i + Σ_{1≤|α|≤p} D^α f_i Δ^α/α!,    J = ½ Σ_j w_j R_j²      (7), (8)

* ``sampling="value+gradient"`` — the multi-moment least squares of the paper (MADO,
  eqs 21-33): ``f`` and ``∇f`` are data at every neighbour, ``f_i`` and ``∇f_i`` are
  known, the unknowns are the derivatives of order 2..p. Value residuals (21) and gradient
  residuals (22)-(23), where the gradient's series is the derivative of the value's::

      R_j   = −f_j   + f_i   + Σ_k f_k,i Δ_k + Σ_{2≤|α|≤p} D^α f_i Δ^α/α!
      R_k,j = −f_k,j + f_k,i +                Σ_{2≤|α|≤p} D^α f_i ∂_k(Δ^α/α!)
      J = ½ Σ_j w_j (R_j² + re² Σ_k R_k,j²)                                      (24)

  **Scaling of the gradient residuals.** Offsets are scaled by the support radius
  ``re`` (``s = Δ/re``) and the unknowns become ``u_α = re^{|α|} D^α f``. The value
  residual is then in units of ``f``; the gradient residual is multiplied by ``re`` so it
  is in units of ``f`` too (its rows are exactly ``∂/∂s_k`` of the value rows). One weight
  ``w_j`` serves all ``1 + d`` residuals of a neighbour (the paper's choice). So the
  functional minimised is eq 24 with the gradient terms weighted by ``re²``, which makes
  J independent of the length unit.

Anchoring. When targets are the source points (the default) the fit passes through the
known moments of the target (``f_i``; for MADO also ``∇f_i``). For target points that
are not sources (``target_points=...``), nothing is known there and all derivatives of
order 0..p are unknowns (moving least squares evaluated off the cloud).

Solve. Each target's weighted design matrix ``B = W^{1/2} P`` (rows: scaled monomials of
every sample, eq 13 and its gradient) is factorised by a batched Householder QR (LAPACK
``geqrf`` through numpy, in place), ``B = Q R``; the stencil of a target operator ``c`` (a
combination of derivatives) is ``a = W^{1/2} Q R^{−T} c``: ``Rᵀ y = c`` by substitution, then
``Q [y; 0]`` by the Householder reflectors, so a derivative is the sparse product
``A @ moments``. Only the requested targets are solved for (the cost after the QR scales
with their number). Without numba the stencils come from the corrected semi-normal
equations (``a = B R⁻¹R⁻ᵀ c`` plus one refinement step) where ``κ₂ ≤ CSNE_COND`` (1e5: as
accurate as applying Q there) and from the reflectors elsewhere. The condition number
reported is ``κ₂(B) = ‖R‖₂ ‖R⁻¹‖₂``, estimated by three power iterations on R and on R⁻¹
(from their rows of largest norm; a lower bound, within a few per cent); where an estimate
has not settled, or lies within a factor 4 below the limit, the singular values of R are
computed, so accepting or rejecting a target is decided exactly. QR loses ``κ₂(B)·ε``
digits where the normal equations (``solver="cholesky"``, a Jacobi-scaled Cholesky
factorisation of ``BᵀB``) lose ``κ₂(B)²·ε``.

Speed. Targets are solved in chunks (``chunk``; by default about :data:`CHUNK_ROWS` sample
rows per chunk, see :func:`_chunk_size`) in order of their
neighbour count (little zero padding), on :func:`mmsph_core.threads.workers` threads (numpy's
LAPACK, matmul and the compiled kernels release the GIL; the result does not depend on the
thread count); while they run, the BLAS library's own threads are held at one
(:func:`mmsph_core.threads.single_blas`), so there is one thread pool per process.
With numba installed (optional; ``MMX_NUMBA=0`` or :data:`ACCEL` turns it off), compiled
kernels build the design matrices and do all the work after the QR; systems of at most
:data:`LANES_MAX_ROWS` sample rows skip LAPACK altogether: one kernel (``lanes``) takes 8
targets side by side, one per SIMD lane, from design through Householder QR (the same
reflectors as LAPACK's ``geqr2``), condition estimate and stencils, all in cache. numba,
lane and numpy paths agree to rounding (tests). :func:`compile_kernels` compiles (or
loads from numba's cache) every kernel before anything is timed. With ``k`` (and no mirror
images, no given lists) the search runs inside the chunk loop too
(:class:`~.neighbors.KNearest`): each thread searches the targets of its chunk, so the
lists of all targets never exist at once.

Bad neighbourhoods. A target whose system is rank deficient or has ``κ₂(B) > cond_max``
(too few neighbours, points on a line, duplicates) never yields a stencil silently:
``fallback="error"`` raises :class:`FitError`; ``fallback="enlarge"`` grows the radius
of just those targets by ``grow`` until their system is well conditioned, at most
``max_grow`` times, then raises.
"""
from __future__ import annotations

import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import scipy.sparse as sp

from . import threads
from .basis import monomial_recurrence, monomial_table, multi_indices, n_monomials, parse_target
from .neighbors import Box, KNearest, Neighborhood, Parity, check_points, find_neighbors, flip_axes
from .weights import weight as get_weight

__all__ = ["FitError", "FitDiagnostics", "Operator", "fit", "compile_kernels", "SAMPLINGS", "FALLBACKS",
           "SOLVERS"]

SAMPLINGS = ("value", "value+gradient")
FALLBACKS = ("enlarge", "error")
SOLVERS = ("qr", "cholesky")

# Threads over chunks (numpy's batched LAPACK, matmul, elementwise loops and the compiled
# kernels release the GIL). None: mmsph_core.threads.workers() decides (MMX_WORKERS, 1 in a
# Dask worker, else the cores available to this process); BLAS is held at one thread while
# the pool runs (mmsph_core.threads.single_blas). Results do not depend on it (every chunk
# is solved alone, in the same order).
WORKERS: int | None = None
# Solve targets in order of their neighbour count, so a chunk pads few slots (results agree
# with the unsorted order to rounding).
SORT_BY_COUNT = True
SORT_WINDOW = 0  # sort within windows of this many chunks (0: all targets at once, fastest here)


class FitError(ValueError):
    """A least-squares fit that cannot give a trustworthy stencil (see module docstring)."""


@dataclass
class FitDiagnostics:
    """Per-target diagnostics of a fit.

    Attributes
    ----------
    n_neighbors : (n,) int — neighbours with positive weight (images included)
    cond : (n,) float — 2-norm condition number of the scaled weighted design matrix
    radius : (n,) float — support radius finally used
    radius_factor : (n,) float — final radius / requested radius (1 where not enlarged)
    n_unknowns : int — unknowns per target
    """

    n_neighbors: np.ndarray
    cond: np.ndarray
    radius: np.ndarray
    radius_factor: np.ndarray
    n_unknowns: int

    @property
    def enlarged(self) -> np.ndarray:
        return self.radius_factor > 1.0

    @property
    def n_fallback(self) -> int:
        return int(np.count_nonzero(self.enlarged))

    @property
    def min_neighbors(self) -> int:
        return int(self.n_neighbors.min()) if len(self.n_neighbors) else 0

    @property
    def max_cond(self) -> float:
        return float(self.cond.max()) if len(self.cond) else float("nan")


@dataclass
class Operator:
    """A fitted linear (affine with mirror walls) derivative operator.

    ``apply(t, moments) = matrices[t] @ moments.ravel() + offsets[t]``.

    Attributes
    ----------
    method : str — ``lsq``, ``mado``, ``sph``, ``fd`` or ``ido``
    dim : int
    n_moments : int — 1 for value data, 1 + d for value+gradient, 4 for 2-D IDO
    matrices : dict[str, scipy.sparse.csr_matrix], each (n_targets, n_moments · n_sources),
        columns ordered moment-major: ``[f_0..f_N−1, f_x,0.., f_y,0..]``
    offsets : dict[str, ndarray] — constant part from Dirichlet mirror images (zeros otherwise)
    diagnostics : FitDiagnostics or None
    timings : dict[str, float] — seconds spent per stage (``neighbors``, ``weights``)
    """

    method: str
    dim: int
    n_moments: int
    matrices: dict
    offsets: dict
    diagnostics: FitDiagnostics | None = None
    timings: dict = field(default_factory=dict)

    @property
    def targets(self) -> tuple[str, ...]:
        return tuple(self.matrices)

    def apply(self, target: str, moments: np.ndarray) -> np.ndarray:
        """Evaluate target ``target`` from the stacked moments, shape (n_moments, N) or (N,)."""
        if target not in self.matrices:
            raise KeyError(f"target {target!r} was not fitted; fitted: {list(self.matrices)}")
        A = self.matrices[target]
        m = np.asarray(moments, dtype=float).ravel()
        if m.size != A.shape[1]:
            raise ValueError(
                f"{self.method} operator {target!r} expects {self.n_moments} moment(s) x "
                f"{A.shape[1] // self.n_moments} points = {A.shape[1]} values, got {m.size}")
        if not np.all(np.isfinite(m)):
            bad = int(np.flatnonzero(~np.isfinite(m))[0])
            n = A.shape[1] // self.n_moments
            raise ValueError(f"non-finite input to {target!r}: moment {bad // n}, point {bad % n} is {m[bad]}")
        return A @ m + self.offsets[target]


def _samplings(sampling: str, dim: int) -> list[int]:
    """Sampling functionals: -1 = point value, k = k-th gradient component."""
    if sampling == "value":
        return [-1]
    if sampling == "value+gradient":
        return [-1] + list(range(dim))
    raise ValueError(f"unknown sampling {sampling!r}; allowed: {SAMPLINGS}")


def _target_table(targets, dim, order, alphas_unknown, known):
    """Coefficient matrix C0 (M, T) of the targets over the unknowns, and known-moment terms."""
    index = {tuple(a): r for r, a in enumerate(alphas_unknown)}
    C0 = np.zeros((len(alphas_unknown), len(targets)))
    direct = []  # (target column, moment index, coefficient) for targets on known moments
    for t, name in enumerate(targets):
        for alpha, coef in parse_target(name, dim).items():
            deg = sum(alpha)
            if deg > order:
                raise ValueError(f"target {name!r} needs derivatives of order {deg} but the fit has order {order}")
            if alpha in index:
                C0[index[alpha], t] += coef
            elif alpha in known:
                direct.append((t, known[alpha], coef))
            else:  # pragma: no cover - every alpha up to order is unknown or known
                raise ValueError(f"target {name!r}: derivative {alpha} is not available")
    return C0, direct


# ----------------------------------------------------------------------------- batched kernels
# The private LAPACK gufunc behind np.linalg.qr(mode="raw") factors in place, saving a copy of
# every design matrix; the public call is the fallback (same numbers, see tests).
_QR_INPLACE = getattr(getattr(np.linalg, "_umath_linalg", None), "qr_r_raw", None)

# Condition estimate: power-iteration steps on R and on R^-1, and the relative change of
# ‖·‖² in the last step up to which an estimate counts as settled (else: exact SVD).
COND_STEPS = 3
COND_RTOL = 0.02
# numpy path: stencils by the corrected semi-normal equations where κ₂ ≤ CSNE_COND (as
# accurate as applying Q there), by the Householder reflectors elsewhere.
CSNE_COND = 1e5
# Compiled kernels: None = numba when it is installed and MMX_NUMBA is not "0"; True/False force.
ACCEL: bool | None = None
# Compiled path for systems of at most this many sample rows (neighbours × samplings): the
# kernel ``lanes`` solves LANES targets at a time side by side (one SIMD lane each), design
# to stencil in cache. Measured at 102,400 points, p = 5, per 4096 targets, one thread:
# lsq 27 rows 23 ms against 33 ms (design + LAPACK QR + post_qr), 45 rows 37 against 43;
# mado 36 rows 24 against 38, 54 rows 34 against 38, but 81 rows 53 against 51 and 135
# rows 86 against 82 (its working set outgrows L1). 0 turns it off.
LANES_MAX_ROWS = 64
LANES = 8


def _householder(Bt, inplace=True):
    """Householder QR of every ``B = Btᵀ``; ``Bt`` (nc, M, m) holds the transposed matrices.

    Returns ``h`` (nc, M, m), LAPACK's compact form transposed (``h[:, j, :j+1]`` is column j
    of R, ``h[:, j, j+1:]`` the Householder vector ``v_j`` below its unit entry), and ``tau``
    (nc, M). With ``inplace`` the factorisation overwrites ``Bt``.
    """
    with np.errstate(all="ignore"):
        if inplace and _QR_INPLACE is not None:
            try:
                tau = _QR_INPLACE(np.swapaxes(Bt, 1, 2), signature="d->d")
                return Bt, tau
            except (TypeError, ValueError):  # pragma: no cover - a numpy without the in-place gufunc
                pass
        h, tau = np.linalg.qr(np.swapaxes(Bt, 1, 2), mode="raw")
    return h, tau


def _lower(h):
    """``L = Rᵀ`` (nc, M, M) from the compact QR."""
    M = h.shape[1]
    L = h[:, :, :M].copy()
    L[:, np.triu_indices(M, 1)[0], np.triu_indices(M, 1)[1]] = 0.0
    return L


def _forward(h, rhs):
    """Solve ``Rᵀ X = rhs`` by substitution for every target, rhs (nc, M, r)."""
    M = h.shape[1]
    X = np.empty(rhs.shape)
    with np.errstate(all="ignore"):
        for i in range(M):
            xi = rhs[:, i, :]
            if i:
                xi = xi - np.matmul(h[:, i:i + 1, :i], X[:, :i, :])[:, 0, :]
            X[:, i, :] = xi / h[:, i, i, None]
    return X


def _tri_inverse(L):
    """``L⁻¹`` of lower triangular matrices (nc, M, M), by substitution over the batch axis."""
    nc, M, _ = L.shape
    Ls = np.ascontiguousarray(np.moveaxis(L, 0, -1))  # (M, M, nc): one vector op per entry row
    X = np.zeros((M, M, nc))
    with np.errstate(all="ignore"):
        dinv = 1.0 / np.einsum("iic->ic", Ls)
        for i in range(M):
            if i:
                X[i, :i] = np.einsum("jc,jkc->kc", Ls[i, :i], X[:i, :i]) * -dinv[i]
            X[i, i] = dinv[i]
    return np.ascontiguousarray(np.moveaxis(X, -1, 0))


def _norm2(A, steps):
    """Power-iteration estimate of ``‖A‖₂`` for every matrix of A (nc, M, M), and the relative
    change of its square in the last step.

    The start vector is A's row of largest norm (so the first estimate is ≥ ‖A‖₂/√M); every
    estimate is a lower bound of ‖A‖₂ that increases monotonically to it.
    """
    nc = A.shape[0]
    with np.errstate(all="ignore"):
        rn = np.einsum("cij,cij->ci", A, A)
        x = A[np.arange(nc), np.argmax(np.nan_to_num(rn, nan=np.inf), axis=1)][..., None]
        At = np.swapaxes(A, 1, 2)
        lam = prev = np.zeros(nc)
        for _ in range(steps):
            x = x / np.sqrt(np.einsum("cij,cij->c", x, x))[:, None, None]
            y = np.matmul(A, x)
            prev, lam = lam, np.einsum("cij,cij->c", y, y)  # ‖A x‖², the Rayleigh quotient of AᵀA
            x = np.matmul(At, y)
        change = np.abs(lam - prev) / lam
    return np.sqrt(lam), change


def _settle(lower, est, change, good, limit, rtol=COND_RTOL):
    """Final 2-norm condition numbers ``κ₂(B) = ‖R‖₂ ‖R⁻¹‖₂`` from the power estimates.

    The estimates are lower bounds; from the start vectors used (the rows of largest norm)
    they are within a few per cent of κ₂ on these graded monomial systems; a start vector
    nearly orthogonal to the top singular vector can stall them lower (worst seen in the
    tests: 22 % low; the promise is a factor 2). Where one has not settled (relative change above
    ``rtol`` in its last step) or lies in ``(limit/4, limit]`` (so that accepting or
    rejecting is decided exactly), the singular values of R are computed instead. Too few
    samples, or zero or non-finite pivots (rank deficiency), give ``inf``.
    """
    finite = good & np.isfinite(est) & (est > 0) & np.isfinite(change)
    cond = np.where(finite, est, np.inf)
    unsure = finite & ((change > rtol) | ((cond > limit / 4) & (cond <= limit)))
    if unsure.any():
        sv = np.linalg.svd(lower(unsure), compute_uv=False)
        with np.errstate(divide="ignore", invalid="ignore"):
            cond[unsure] = np.where(sv[:, -1] > 0, sv[:, 0] / sv[:, -1], np.inf)
    return cond


def _apply_q(h, tau, Y, m):
    """``Q [Y; 0]`` from the Householder reflectors: Y (nc, M, T) -> (nc, T, m)."""
    nc, M, T = Y.shape
    x = np.zeros((nc, T, m))
    x[:, :, :M] = np.swapaxes(Y, 1, 2)
    for j in range(M - 1, -1, -1):
        v = h[:, j, j + 1:]
        d = x[:, :, j] + np.matmul(x[:, :, j + 1:], v[:, :, None])[..., 0]
        d *= tau[:, j, None]
        x[:, :, j] -= d
        x[:, :, j + 1:] -= d[:, :, None] * v[:, None, :]
    return x


def _csne(Bt, Linv, C):
    """Minimum-norm ``a`` with ``Bᵀ a = C`` by the semi-normal equations ``a = B R⁻¹ R⁻ᵀ C``
    plus one correction step (Björck's CSNE); (nc, T, m)."""
    LinvT = np.swapaxes(Linv, 1, 2)
    z = np.matmul(LinvT, np.matmul(Linv, C))
    a = np.matmul(np.swapaxes(z, 1, 2), Bt)
    r = C - np.matmul(Bt, np.swapaxes(a, 1, 2))
    z = np.matmul(LinvT, np.matmul(Linv, r))
    a += np.matmul(np.swapaxes(z, 1, 2), Bt)
    return a


@lru_cache(maxsize=None)
def _gradient_map(dim, order, lo):
    """For each axis k: rows of the unknowns α (|α| ≥ lo) with α_k > 0 and the table index of α − e_k.

    ``∂/∂s_k (s^α/α!) = s^{α−e_k}/(α−e_k)!`` (eqs 22-23): gradient rows are value monomials
    of one degree less.
    """
    full = [tuple(a) for a in multi_indices(dim, order, 0)]
    index = {a: r for r, a in enumerate(full)}
    unknown = [a for a in full if sum(a) >= lo]
    out = []
    for k in range(dim):
        dst, src = [], []
        for r, a in enumerate(unknown):
            if a[k] > 0:
                b = list(a)
                b[k] -= 1
                dst.append(r)
                src.append(index[tuple(b)])
        out.append((np.array(dst, np.intp), np.array(src, np.intp)))
    return tuple(out)


def _sqrt_weights(offsets, radius, counts, wfun):
    """``√w`` of every neighbour entry of a chunk, flat (``swf``) and in (nc, kmax) slots
    (``sw``, zero padded), with what the design matrices are built from: ``1/re``, the
    first entry of each target, kmax, whether every target has kmax entries, the slot of
    each entry, the scaled offsets (slots when full, flat otherwise) and the number of
    neighbours with positive weight."""
    nc = len(counts)
    dim = offsets.shape[1]
    kmax = int(counts.max()) if nc else 0
    full = (int(counts.min()) == kmax) if nc else True
    inv_r = 1.0 / radius
    starts = np.cumsum(counts) - counts
    flat, s, sf = None, None, None
    if full:
        s = [offsets[:, k].reshape(nc, kmax) * inv_r[:, None] for k in range(dim)]
        swf = np.sqrt(wfun(np.sqrt(sum(c * c for c in s)))).ravel()
        sw = swf.reshape(nc, kmax)
    else:
        rows = np.repeat(np.arange(nc), counts)
        flat = rows * kmax + (np.arange(len(rows)) - np.repeat(starts, counts))
        sf = [offsets[:, k] * inv_r[rows] for k in range(dim)]
        swf = np.sqrt(wfun(np.sqrt(sum(c * c for c in sf))))
        sw = np.zeros(nc * kmax)
        sw[flat] = swf
        sw = sw.reshape(nc, kmax)
    npos = np.count_nonzero(sw > 0, axis=1)
    return inv_r, starts, kmax, full, flat, s, sf, swf, sw, npos


def _design(offsets, radius, counts, dim, order, lo, samplings, wfun, accel):
    """Weighted design matrices of one chunk, transposed: ``Bt`` (nc, M, m), rows = unknowns.

    Columns of target c: value samples of its kmax neighbour slots, then each gradient
    component; padded slots are zero; ``m = max(L·kmax, M)``. Also returns ``√w`` (nc, kmax)
    and the number of neighbours with positive weight.
    """
    nc = len(counts)
    L = len(samplings)
    n_full = n_monomials(dim, order, 0)
    M = n_full - (n_monomials(dim, lo - 1, 0) if lo > 0 else 0)
    inv_r, starts, kmax, full, flat, s, sf, swf, sw, npos = _sqrt_weights(offsets, radius, counts, wfun)
    m = max(L * kmax, M)
    if accel:
        parent, axis, power = monomial_recurrence(dim, order)
        Bt = np.zeros((nc, M, m))
        _kernels().design(*_kernel_arrays(offsets, starts, counts, inv_r, swf),
                          parent, axis, 1.0 / np.maximum(power, 1), int(n_full - M),
                          _gmap_arrays(dim, order, lo, L), int(kmax), Bt)
        return Bt, sw, npos, kmax
    if not full:
        s = []
        for c in sf:
            z = np.zeros(nc * kmax)
            z[flat] = c
            s.append(z.reshape(nc, kmax))
    V = monomial_table(s, order, lead=sw)
    if L == 1 and m == kmax:
        # value samples only: the design matrix is the tail of the monomial table itself
        return V[:, n_full - M:, :], sw, npos, kmax  # a view
    Bt = np.zeros((nc, M, m))
    Bt[:, :, :kmax] = V[:, n_full - M:, :]
    for li, (dst, src) in enumerate(_gradient_map(dim, order, lo)[: L - 1], start=1):
        Bt[:, dst, li * kmax:(li + 1) * kmax] = V[:, src, :]
    return Bt, sw, npos, kmax


def _kernel_arrays(offsets, starts, counts, inv_r, swf):
    """A chunk's per-entry arrays in the one layout the compiled kernels are compiled for
    (C-contiguous float64 and int64, whatever the neighbour lists hold), so that
    :func:`compile_kernels` covers every call and no fit compiles anything."""
    f8, i8 = np.float64, np.int64
    return (np.ascontiguousarray(offsets, dtype=f8), np.ascontiguousarray(starts, dtype=i8),
            np.ascontiguousarray(counts, dtype=i8), np.ascontiguousarray(inv_r, dtype=f8),
            np.ascontiguousarray(swf, dtype=f8))


@lru_cache(maxsize=None)
def _gmap_arrays(dim, order, lo, L):
    """Gradient maps as one padded (L - 1, 2, width) int array for the compiled kernel."""
    gm = _gradient_map(dim, order, lo)
    n = L - 1
    width = max([len(d) for d, _ in gm[:n]] + [0])
    out = np.full((n, 2, width), -1, np.intp)
    for k in range(n):
        d, s_ = gm[k]
        out[k, 0, :len(d)] = d
        out[k, 1, :len(s_)] = s_
    return out


def _solve_lanes(offsets, radius, counts, dim, order, lo, samplings, wfun, C, limit):
    """:func:`_solve_chunk` for small systems: one compiled pass per group of LANES targets
    (design, Householder QR, condition estimate and stencils side by side in SIMD lanes,
    in cache). The few targets whose estimate is not settled get their R again from the
    plain path for the exact singular values (:func:`_settle`)."""
    nc = len(counts)
    L = len(samplings)
    T = C.shape[2]
    n_full = n_monomials(dim, order, 0)
    M = n_full - (n_monomials(dim, lo - 1, 0) if lo > 0 else 0)
    inv_r, starts, kmax, _, _, _, _, swf, sw, npos = _sqrt_weights(offsets, radius, counts, wfun)
    parent, axis, power = monomial_recurrence(dim, order)
    coef = np.zeros((nc, T, L, kmax))
    est, change = np.empty(nc), np.empty(nc)
    _kernels().lanes(*_kernel_arrays(offsets, starts, counts, inv_r, swf),
                     parent, axis, 1.0 / np.maximum(power, 1), int(n_full - M), _gmap_arrays(dim, order, lo, L),
                     int(kmax), int(M), np.ascontiguousarray(C, dtype=np.float64), int(COND_STEPS), coef, est, change)

    def lower(u):
        u = np.flatnonzero(u)
        ent = _entries(np.r_[starts, starts[-1] + counts[-1]], u, counts)
        Bt, _, _, _ = _design(offsets[ent], radius[u], counts[u], dim, order, lo, samplings, wfun, True)
        h, _ = _householder(Bt, inplace=True)
        return _lower(h)

    cond = _settle(lower, est, change, npos * L >= M, min(limit, 1e15))
    coef[~np.isfinite(cond)] = 0.0
    return coef, cond, npos


def _solve_chunk(offsets, radius, counts, alphas, samplings, wfun, C0, solver, limit=1e15, accel=None,
                 lanes_max_rows=None):
    """Batched weighted least squares for one chunk of targets.

    Returns the stencil coefficients (nc, T, L, kmax) over the samples, the condition
    numbers (nc,), and the neighbour counts with positive weight (nc,).
    """
    if accel is None:
        accel = _accel()
    nc = len(counts)
    dim = offsets.shape[1]
    deg = alphas.sum(axis=1)
    order, lo = int(deg.max()), int(deg.min())
    M = len(alphas)
    L = len(samplings)
    T = C0.shape[1]
    # per-target scaling back from u_alpha = re^|alpha| D^alpha f
    C = C0[None, :, :] * radius[:, None, None] ** -deg[None, :, None].astype(float)
    lanes_max_rows = LANES_MAX_ROWS if lanes_max_rows is None else lanes_max_rows
    if accel and solver == "qr" and L * (int(counts.max()) if nc else 0) <= lanes_max_rows:
        return _solve_lanes(offsets, radius, counts, dim, order, lo, samplings, wfun, C, limit)
    Bt, sw, npos, kmax = _design(offsets, radius, counts, dim, order, lo, samplings, wfun, accel)
    m = Bt.shape[2]
    good = npos * L >= M
    if solver == "qr":
        if accel:
            h, tau = _householder(Bt, inplace=True)
            x = np.empty((nc, T, m))
            est, change = np.empty(nc), np.empty(nc)
            _kernels().post_qr(np.ascontiguousarray(h), np.ascontiguousarray(tau),
                               np.ascontiguousarray(C, dtype=np.float64), int(COND_STEPS), x, est, change)
            cond = _settle(lambda u: _lower(h[u]), est, change, good, min(limit, 1e15))
            x[~np.isfinite(cond)] = 0.0
        else:
            h, tau = _householder(Bt, inplace=False)
            Linv = _tri_inverse(_lower(h))
            n1, c1 = _norm2(_lower(h), COND_STEPS)
            n2, c2 = _norm2(Linv, COND_STEPS)
            with np.errstate(all="ignore"):
                cond = _settle(lambda u: _lower(h[u]), n1 * n2, np.maximum(c1, c2), good, min(limit, 1e15))
            x = np.zeros((nc, T, m))
            easy = cond <= CSNE_COND
            hard = np.isfinite(cond) & ~easy
            if easy.any():
                x[easy] = _csne(Bt[easy], Linv[easy], C[easy])
            if hard.any():
                x[hard] = _apply_q(h[hard], tau[hard], _forward(h[hard], C[hard]), m)
    elif solver == "cholesky":
        A = np.matmul(Bt, np.swapaxes(Bt, 1, 2))
        dg = np.sqrt(np.einsum("cii->ci", A))
        dg = np.where(dg > 0, dg, 1.0)
        As = A / dg[:, :, None] / dg[:, None, :]
        ev = np.linalg.eigvalsh(As)
        with np.errstate(divide="ignore", invalid="ignore"):
            cond = np.where(good & (ev[:, 0] > 0), np.sqrt(ev[:, -1] / ev[:, 0]), np.inf)
        ok = np.isfinite(cond) & (cond < 1e7)
        As[~ok] = np.eye(M)
        Lc = np.linalg.cholesky(As)
        Z = np.linalg.solve(Lc, C / dg[:, :, None])
        Z = np.linalg.solve(np.swapaxes(Lc, 1, 2), Z) / dg[:, :, None]
        x = np.matmul(np.swapaxes(Z, 1, 2), Bt)  # (nc, T, m)
    else:
        raise ValueError(f"unknown solver {solver!r}; allowed: {SOLVERS}")
    coef = x[:, :, : L * kmax].reshape(nc, T, L, kmax) * sw[:, None, None, :]
    return coef, cond, npos


# ----------------------------------------------------------------------------- compiled kernels
def _accel() -> bool:
    """Whether to use the compiled (numba) kernels; see :data:`ACCEL`."""
    if ACCEL is not None:
        return bool(ACCEL) and _kernels() is not None
    if os.environ.get("MMX_NUMBA", "").strip() == "0":
        return False
    return _kernels() is not None


@lru_cache(maxsize=None)
def _kernels():
    """The numba kernels (compiled on first use, cached on disk), or None without numba."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return None
    from types import SimpleNamespace

    from . import _lsq_kernels as K
    return SimpleNamespace(design=K.design, post_qr=K.post_qr, lanes=K.lanes)


_COMPILE_LOCK = threading.Lock()
_COMPILED = False  # the compiled kernels are loaded in this process
_WARM = False  # threadpoolctl is loaded


def compile_kernels() -> float:
    """Compile, or load from numba's on-disk cache, every compiled kernel for the one
    signature the fits call it with (:func:`_kernel_arrays`); returns the seconds this took.

    Call it before timing anything: afterwards no fit compiles. 0.0 when it was done before in
    this process (or there is nothing to do: the compiled kernels are off, no numba,
    ``MMX_NUMBA=0``, :data:`ACCEL`). It runs each kernel once on a tiny chunk of value and of
    value+gradient systems (lane kernel, design and post-QR), through the same argument
    preparation as :func:`fit`, and loads threadpoolctl (:func:`mmsph_core.threads.single_blas`).
    """
    global _COMPILED, _WARM
    with _COMPILE_LOCK:
        accel = _accel()
        if _WARM and (_COMPILED or not accel):
            return 0.0
        t0 = time.perf_counter()
        with threads.single_blas():
            if accel and not _COMPILED:
                rng = np.random.default_rng(0)
                dim, order, nc, kk = 2, 2, 3, 9
                counts = np.full(nc, kk, np.int64)
                offsets = rng.uniform(-0.5, 0.5, (nc * kk, dim))
                radius = np.ones(nc)
                wfun = get_weight("quadratic")
                for smps in ([-1], [-1, 0, 1]):
                    alphas = multi_indices(dim, order, 1 if len(smps) == 1 else 2)
                    C0 = np.eye(len(alphas))[:, :1]
                    for rows in (10**9, 0):  # the lane kernel; design + LAPACK QR + post_qr
                        _solve_chunk(offsets, radius, counts, alphas, smps, wfun, C0, "qr", accel=True,
                                     lanes_max_rows=rows)
                _COMPILED = True
        _WARM = True
        return time.perf_counter() - t0


def fit(points: np.ndarray, targets, order: int, sampling: str = "value", radius=None, k: int | None = None,
        weight: str = "quadratic", target_points: np.ndarray | None = None, box: Box | None = None,
        parity: Parity | None = None, fallback: str = "enlarge", solver: str = "qr",
        cond_max: float = 1e10, grow: float = 1.25, max_grow: int = 10, chunk: int | None = None,
        neighborhood: Neighborhood | None = None, method: str | None = None, exact_cond: bool = True) -> Operator:
    """Fit least-squares derivative operators of order ``p`` on a point cloud.

    Minimises eq 8 (``sampling="value"``, LSQ-FD/LSQ-SPH, eqs 7-14) or eq 24
    (``sampling="value+gradient"``, MADO, eqs 21-33) for every target point and returns
    one sparse matrix per requested target derivative (see the module docstring for the
    formulas, the scaling and the solver).

    Parameters
    ----------
    points : (N, d) source points, d = 1, 2, 3
    targets : iterable of target names (``"fx"``, ``"fxx"``, ``"fxy"``, ``"lap"``, ``"fxxx"``, ...);
        only these are computed
    order : Taylor order p ≥ 1 (≥ 2 for value+gradient)
    sampling : ``"value"`` or ``"value+gradient"``
    radius : support radius ``re`` (absolute length), scalar or per target; or give ``k``
    k : use the k nearest neighbours instead of a radius
    weight : weight function name (:data:`mmsph_core.weights.WEIGHTS`)
    target_points : evaluate at these points instead of at the sources (unanchored fit)
    box, parity : with both, sources are mirrored across the box walls with these rules;
        the operators are then affine (``offsets``)
    fallback : ``"enlarge"`` (default) or ``"error"`` for ill-conditioned targets
    solver : ``"qr"`` (default) or ``"cholesky"`` (Jacobi-scaled normal equations)
    cond_max : largest accepted condition number κ₂ of the scaled weighted design matrix
        (for ``"cholesky"`` the limit is ``min(cond_max, 1e7)``, since it squares κ₂)
    grow, max_grow : radius growth factor per enlargement step and the number of steps
    chunk : targets per batched solve (bounds memory); default: about ``CHUNK_ROWS`` sample
        rows (neighbours × samplings) per chunk, at least two chunks per thread
    neighborhood : a precomputed :class:`Neighborhood` to reuse (must match the other arguments)
    exact_cond : recompute, from singular values, the condition numbers of the targets
        whose estimate is within a factor 2 of the largest, so that ``max_cond`` is exact
        (default). False keeps the power-iteration estimates (lower bounds, within a
        factor 0.7 of κ₂ as measured); on a regular lattice every interior target ties
        for the maximum and the exact pass can cost half the build.

    Returns
    -------
    Operator
    """
    # mmx's pool owns the cores while it runs: the BLAS library's threads (LAPACK's QR) stay
    # at one, also with a single thread (see mmsph_core.threads)
    with threads.single_blas():
        return _fit(points, targets, order, sampling, radius, k, weight, target_points, box, parity, fallback,
                    solver, cond_max, grow, max_grow, chunk, neighborhood, method, exact_cond)


def _fit(points, targets, order, sampling, radius, k, weight, target_points, box, parity, fallback, solver,
         cond_max, grow, max_grow, chunk, neighborhood, method, exact_cond) -> Operator:
    pts = check_points(points, "points")
    n_src, dim = pts.shape
    targets = tuple(dict.fromkeys(targets))
    if not targets:
        raise ValueError("no targets requested")
    if not isinstance(order, (int, np.integer)) or order < 1:
        raise ValueError(f"order must be an integer >= 1, got {order!r}")
    smps = _samplings(sampling, dim)
    multi = len(smps) > 1
    if multi and order < 2:
        raise ValueError("value+gradient sampling needs order >= 2 (orders 0 and 1 are data)")
    if fallback not in FALLBACKS:
        raise ValueError(f"unknown fallback {fallback!r}; allowed: {FALLBACKS}")
    if solver not in SOLVERS:
        raise ValueError(f"unknown solver {solver!r}; allowed: {SOLVERS}")
    if parity is not None and box is None:
        raise ValueError("a parity (mirror rules) needs the box it applies to")
    wfun = get_weight(weight)
    anchored = target_points is None
    tgt = pts if anchored else check_points(target_points, "target_points")
    n_t = len(tgt)
    min_order = (2 if multi else 1) if anchored else 0
    alphas = multi_indices(dim, order, min_order)
    M = len(alphas)
    known = {}
    if anchored:
        known[(0,) * dim] = 0
        if multi:
            for kax in range(dim):
                e = [0] * dim
                e[kax] = 1
                known[tuple(e)] = 1 + kax
    C0, direct = _target_table(targets, dim, order, alphas, known)
    n_mom = 1 + dim if multi else 1
    limit = min(cond_max, 1e7) if solver == "cholesky" else cond_max

    timings = {"neighbors": 0.0, "weights": 0.0}
    t0 = time.perf_counter()
    mirror = parity is not None
    # k nearest without images and without given lists: searched chunk by chunk on the
    # worker threads (KNearest), never all at once
    stream = neighborhood is None and k is not None and not mirror
    if neighborhood is not None:
        nb = neighborhood
        if nb.n_targets != n_t or nb.n_sources != n_src:
            raise ValueError("the neighborhood given does not match the points and targets")
    elif stream:
        if radius is not None:
            raise ValueError("give exactly one of radius or k")
        nb = KNearest(pts, None if anchored else tgt, k=k)
    else:
        nb = find_neighbors(pts, None if anchored else tgt, radius=radius, k=k, box=box, mirror=mirror)
    timings["neighbors"] += time.perf_counter() - t0

    t0 = time.perf_counter()
    t_retry = 0.0
    t_search = 0.0  # chunk searches of a stream, summed over the threads
    conds, npos = np.full(n_t, np.inf), np.zeros(n_t, int)
    radius_used = np.full(n_t, np.nan) if stream else nb.radius.copy()
    asm = _Assembler(n_src, n_t, dim, len(targets), smps, parity, anchored, multi)
    workers = _workers()
    if chunk is None:
        chunk = _chunk_size(np.full(n_t, nb.kk) if stream else nb.counts(), len(smps), workers)
    pool = ThreadPoolExecutor(workers) if workers > 1 and n_t > chunk else None
    # solve all targets in chunks, then retry the failures with a larger radius
    pending = np.arange(n_t)
    cur = nb
    step = 0
    rounds = []  # (neighbourhood, targets) of every pass
    try:
        while True:
            if isinstance(cur, KNearest):  # counts are known only after the search: blocks in order
                cnt = None
                blocks = [np.arange(a, min(a + chunk, len(pending))) for a in range(0, len(pending), chunk)]
            else:
                cnt = cur.counts()
                blocks = _chunks(cnt, chunk)

            def job(sel, cur=cur, cnt=cnt, pending=pending):
                ts = time.perf_counter()
                if isinstance(cur, KNearest):
                    sub = cur.lists(pending[sel])
                    locs, c = np.arange(len(sel)), sub.counts()
                    offs = sub.offsets
                else:
                    sub, locs, c = cur, sel, cnt[sel]
                    offs = cur.offsets[_entries(cur.indptr, sel, cnt)]
                ts = time.perf_counter() - ts
                coef, cnd, npz = _solve_chunk(offs, sub.radius[locs], c, alphas, smps, wfun, C0, solver, limit)
                good = cnd <= limit
                part = asm.part(coef[good], sub, locs[good], pending[sel][good]) if good.any() else None
                return sel, cnd, npz, sub.radius[locs], part, ts

            rounds.append((cur, pending))
            for sel, cnd, npz, rad, part, ts in (pool.map(job, blocks) if pool is not None and len(blocks) > 1
                                                 else map(job, blocks)):
                if isinstance(cur, KNearest):
                    t_search += ts
                tids = pending[sel]
                conds[tids], npos[tids], radius_used[tids] = cnd, npz, rad
                asm.append(part)
            if stream and step == 0:
                base_radius = radius_used.copy()
            failed = pending[~(conds[pending] <= limit)]
            if len(failed) == 0:
                break
            if fallback == "error" or step >= max_grow:
                first = int(failed[0])
                what = ("fallback='error'" if fallback == "error"
                        else f"fallback='enlarge', even after enlarging the radius {max_grow} times by {grow}")
                raise FitError(
                    f"{len(failed)} of {n_t} points have a degenerate or ill-conditioned neighbourhood for "
                    f"{sampling} least squares of order {order} in {dim}-D ({M} unknowns, {len(smps)} sample(s) "
                    f"per neighbour, cond limit {limit:.1e}) with {what}; first: point {first} at "
                    f"{tgt[first].tolist()} with {int(npos[first])} neighbour(s), cond = {conds[first]:.3g}, "
                    f"radius = {radius_used[first]:.4g}")
            step += 1
            t1 = time.perf_counter()
            cur = find_neighbors(pts, tgt[failed], radius=radius_used[failed] * grow, box=box, mirror=mirror,
                                 exclude_self=anchored, target_ids=failed if anchored else None)
            t_retry += time.perf_counter() - t1
            pending = failed
    finally:
        if pool is not None:
            pool.shutdown()
    if not stream:
        base_radius = nb.radius
    # a stream's searches ran on the worker threads, interleaved with the fits: their
    # share of the wall time is their summed time over the threads that ran them
    t_stream = t_search / (workers if pool is not None else 1)
    timings["neighbors"] += t_retry + t_stream
    if exact_cond:
        _exact_top(conds, rounds, alphas, smps, wfun)
    matrices, offsets = asm.finish(targets, n_mom, direct)
    timings["weights"] += time.perf_counter() - t0 - t_retry - t_stream
    diag = FitDiagnostics(n_neighbors=npos, cond=conds, radius=radius_used,
                          radius_factor=radius_used / base_radius, n_unknowns=M)
    return Operator(method=method or ("mado" if multi else "lsq"), dim=dim, n_moments=n_mom,
                    matrices=matrices, offsets=offsets, diagnostics=diag, timings=timings)


def _exact_top(conds, rounds, alphas, smps, wfun):
    """Replace the estimates near the largest condition number by exact ones (in place).

    Estimates are lower bounds within a factor 0.7 of κ₂ (seen: 0.78), so every target that
    could hold the true maximum has an estimate of at least half the largest: recomputing
    those from their singular values makes ``max_cond`` exact, and it costs a few targets.
    """
    fin = np.isfinite(conds)
    if not fin.any():
        return
    top = fin & (conds >= 0.5 * conds[fin].max())
    deg = alphas.sum(axis=1)
    order, lo, M = int(deg.max()), int(deg.min()), len(alphas)
    done = np.zeros(len(conds), bool)
    for cur, pending in reversed(rounds):  # the last pass a target was solved in is its final one
        want = top[pending] & ~done[pending]
        if not want.any():
            continue
        locs = np.flatnonzero(want)
        sub = cur.subset(locs)
        Bt, _, _, _ = _design(sub.offsets, sub.radius, sub.counts(), cur.dim, order, lo, smps, wfun, False)
        h, _ = _householder(np.ascontiguousarray(Bt), inplace=True)
        sv = np.linalg.svd(_lower(h), compute_uv=False)
        with np.errstate(divide="ignore", invalid="ignore"):
            exact = np.where(sv[:, -1] > 0, sv[:, 0] / sv[:, -1], np.inf)
        tids = pending[locs]
        conds[tids] = exact
        done[tids] = True


class _Assembler:
    """Collects stencils chunk by chunk as CSR rows, folding mirror images.

    Row ``i`` of every target matrix holds, in order: the neighbour entries of each
    sampling (value, then gradient components) and, for anchored fits, one entry per known
    moment of the target itself. All targets share this pattern; only the data differ.
    :meth:`part` is thread-safe (it only reads); :meth:`append` collects its results.
    """

    def __init__(self, n_src, n_t, dim, n_targets, smps, parity, anchored, multi):
        self.n_src, self.n_t, self.dim = n_src, n_t, dim
        self.smps, self.parity, self.anchored, self.multi = smps, parity, anchored, multi
        self.n_known = (1 + (dim if multi else 0)) if anchored else 0
        self.parts = []  # (tids, lengths, cols, data (T, nnz))
        self.consts = np.zeros((n_targets, n_t))

    def part(self, coef, nbh, locs, tids):
        """CSR pieces of targets at positions ``locs`` of ``nbh`` (global ids ``tids``), coef (ng, T, L, kmax)."""
        ng, T, L, kmax = coef.shape
        dim, n_src = self.dim, self.n_src
        cnt = nbh.counts()[locs]
        full = int(cnt.min()) == kmax
        valid = None if full else np.arange(kmax)[None, :] < cnt[:, None]
        ent = nbh.indptr[locs][:, None] + np.arange(kmax)[None, :]
        if not full:
            ent = np.where(valid, ent, 0)
        j = nbh.indices[ent]
        rad = nbh.radius[locs][:, None]
        const = None
        if self.parity is not None:
            flips = nbh.flips[ent]
            sigma, kappa = self.parity.image_map(flips, dim)
            flipped = flip_axes(flips, dim)
            kap = kappa if full else np.where(valid, kappa, 0.0)
            const = np.einsum("rtk,rk->tr", coef[:, :, 0], kap)
        else:
            sigma, flipped = None, None
        nk = self.n_known
        width = L * kmax + nk
        cols = np.empty((ng, width), np.int64)
        data = np.empty((T, ng, width))
        for li, smp in enumerate(self.smps):
            if smp < 0:
                mom, factor = 0, sigma
            else:
                mom = 1 + smp
                factor = rad if sigma is None else rad * sigma * np.where(flipped[..., smp], -1.0, 1.0)
            sl = slice(li * kmax, (li + 1) * kmax)
            if mom:
                np.add(j, mom * n_src, out=cols[:, sl])
            else:
                cols[:, sl] = j
            blk = np.swapaxes(coef[:, :, li], 0, 1)  # (T, ng, kmax)
            if factor is None:
                data[:, :, sl] = blk
            else:
                np.multiply(blk, factor[None], out=data[:, :, sl])
        if nk:
            base = L * kmax
            # the known part of the Taylor series at the target: f_i (and grad f_i)
            cols[:, base] = tids
            data[:, :, base] = -coef[:, :, 0].sum(axis=2).T
            if self.multi:
                off = nbh.offsets[ent]
                if not full:
                    off = np.where(valid[..., None], off, 0.0)
                for kax in range(dim):
                    cols[:, base + 1 + kax] = (1 + kax) * n_src + tids
                    data[:, :, base + 1 + kax] = (-np.einsum("rtk,rk->tr", coef[:, :, 0], off[..., kax])
                                                  - (rad * coef[:, :, 1 + kax].sum(axis=2)).T)
        if full:
            return np.asarray(tids), np.full(ng, width), cols.ravel(), data.reshape(T, -1), const
        mask = np.ones((ng, width), bool)
        for li in range(L):
            mask[:, li * kmax:(li + 1) * kmax] = valid
        return np.asarray(tids), mask.sum(axis=1), cols[mask], data[:, mask], const

    def append(self, part):
        if part is None:
            return
        tids, ln, cols, data, const = part
        if const is not None:
            self.consts[:, tids] += const
        self.parts.append((tids, ln, cols, data))

    def finish(self, targets, n_mom, direct):
        n_t, n_src = self.n_t, self.n_src
        lengths = np.zeros(n_t, np.int64)
        for tids, ln, _, _ in self.parts:
            lengths[tids] = ln
        indptr = np.zeros(n_t + 1, np.int64)
        np.cumsum(lengths, out=indptr[1:])
        nnz = int(indptr[-1])
        index_dtype = np.int32 if n_mom * n_src < 2**31 and nnz < 2**31 else np.int64
        cols = np.empty(nnz, index_dtype)
        data = np.empty((len(targets), nnz))
        for tids, ln, c, d in self.parts:
            if len(tids) == 0:
                continue
            lo = indptr[tids[0]]
            if np.all(np.diff(tids) == 1):  # consecutive targets: one block
                cols[lo:lo + len(c)] = c
                data[:, lo:lo + len(c)] = d
                continue
            dest = np.repeat(indptr[tids] - (np.cumsum(ln) - ln), ln) + np.arange(len(c))
            cols[dest] = c
            data[:, dest] = d
        self.parts = []
        if direct:
            # targets on known moments ("f", or "fx" for value+gradient): the diagonal entries
            # of the known moments sit at the end of each row, moment 0 first
            base = indptr[1:] - self.n_known
            for t, mom, cf in direct:
                data[t, base + mom] += cf
        keep = (data != 0).any(axis=0)
        if not keep.all():
            # entries with zero weight in every target (lists longer than the radius, e.g.
            # with a skin) are not stored: they would only cost time in every product
            rows = np.repeat(np.arange(n_t), np.diff(indptr))
            np.cumsum(np.bincount(rows[keep], minlength=n_t), out=indptr[1:])
            cols, data = cols[keep], data[:, keep]
        matrices, offsets = {}, {}
        ip = indptr.astype(index_dtype)
        for t, name in enumerate(targets):
            # own index arrays per matrix: scipy may sort a matrix's indices in place
            ix, ipt = (cols, ip) if t == 0 else (cols.copy(), ip.copy())
            A = sp.csr_matrix((data[t], ix, ipt), shape=(n_t, n_mom * n_src), copy=False)
            matrices[name] = A
            offsets[name] = self.consts[t]
        return matrices, offsets


def _entries(indptr, sel, cnt):
    """Flat neighbour-list entries of the targets ``sel`` (a slice when they are consecutive)."""
    if len(sel) and sel[-1] - sel[0] + 1 == len(sel) and np.all(np.diff(sel) == 1):
        return slice(int(indptr[sel[0]]), int(indptr[sel[-1] + 1]))
    c = cnt[sel]
    return np.repeat(indptr[sel] - (np.cumsum(c) - c), c) + np.arange(int(c.sum()))


CHUNK_ROWS = 100_000


def _chunk_size(counts, n_samplings: int, workers: int) -> int:
    """Targets per chunk: about :data:`CHUNK_ROWS` rows of design matrices (measured at
    102,400 points, p = 5, 2 threads: lsq with 45 neighbours 0.75 s at 2048 targets against
    1.00 s at 512; mado, 135 rows per target, 1.9 s at 512–1024 and 2.2 s at 2048), but
    at least two chunks per thread so that small clouds still use every thread."""
    n = len(counts)
    rows = max(1.0, float(np.mean(counts)) * n_samplings) if n else 1.0
    size = int(np.clip(CHUNK_ROWS / rows, 128, 4096))
    return max(16, min(size, -(-n // (2 * max(1, workers)))))


def _chunks(counts, chunk):
    """Target blocks of at most ``chunk``; with :data:`SORT_BY_COUNT` the targets are ordered by
    neighbour count first, so each block pads few slots."""
    n = len(counts)
    if chunk < 1:
        raise ValueError(f"chunk must be >= 1, got {chunk}")
    if SORT_BY_COUNT and n > chunk:
        # sorted (within windows of SORT_WINDOW chunks): little padding
        win = chunk * SORT_WINDOW if SORT_WINDOW > 0 else n
        order = np.concatenate([a + np.argsort(counts[a:a + win], kind="stable") for a in range(0, n, win)])
    else:
        order = np.arange(n)
    return [order[a:a + chunk] for a in range(0, n, chunk)]


def _workers() -> int:
    """Threads of the pool: :data:`WORKERS` if set, else :func:`mmsph_core.threads.workers`
    (``MMX_WORKERS``, 1 in a Dask worker, else the cores available to this process)."""
    return threads.workers()
