"""Batched dense least squares: Householder QR, triangular helpers, condition estimates, stencils.

For every target of a chunk, ``B = W^{1/2} P`` (transposed: ``Bt``, rows = unknowns) is
factorised ``B = Q R`` and the stencil of a target operator ``c`` is ``a = W^{1/2} Q R^{−T} c``
(see :mod:`mmsph_core.lsq`). :func:`solve_chunk` is the one entry: numpy (CSNE where
``κ₂ ≤ CSNE_COND``, the reflectors elsewhere), the compiled ``post_qr`` kernel after LAPACK's
QR, or the compiled ``lanes`` kernel for small systems; ``solver="cholesky"`` uses the
Jacobi-scaled normal equations instead.
"""
from __future__ import annotations

import numpy as np

from ..basis import monomial_recurrence, n_monomials
from .compiled import kernels
from .options import SOLVERS
from .sampling import Problem, design, entries, gmap_arrays, kernel_arrays, sqrt_weights

__all__ = ["COND_STEPS", "COND_RTOL", "CSNE_COND", "LANES", "householder", "lower", "forward", "tri_inverse",
           "norm2", "settle", "apply_q", "csne", "solve_lanes", "solve_chunk", "exact_top"]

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
# Targets side by side in the compiled lane kernel (one SIMD lane each).
LANES = 8


def householder(Bt, inplace=True):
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


def lower(h):
    """``L = Rᵀ`` (nc, M, M) from the compact QR."""
    M = h.shape[1]
    L = h[:, :, :M].copy()
    L[:, np.triu_indices(M, 1)[0], np.triu_indices(M, 1)[1]] = 0.0
    return L


def forward(h, rhs):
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


def tri_inverse(L):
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


def norm2(A, steps):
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


def settle(lower, est, change, good, limit, rtol=COND_RTOL):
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


def apply_q(h, tau, Y, m):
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


def csne(Bt, Linv, C):
    """Minimum-norm ``a`` with ``Bᵀ a = C`` by the semi-normal equations ``a = B R⁻¹ R⁻ᵀ C``
    plus one correction step (Björck's CSNE); (nc, T, m)."""
    LinvT = np.swapaxes(Linv, 1, 2)
    z = np.matmul(LinvT, np.matmul(Linv, C))
    a = np.matmul(np.swapaxes(z, 1, 2), Bt)
    r = C - np.matmul(Bt, np.swapaxes(a, 1, 2))
    z = np.matmul(LinvT, np.matmul(Linv, r))
    a += np.matmul(np.swapaxes(z, 1, 2), Bt)
    return a


def solve_lanes(problem: Problem, offsets, radius, counts, C):
    """:func:`solve_chunk` for small systems: one compiled pass per group of LANES targets
    (design, Householder QR, condition estimate and stencils side by side in SIMD lanes,
    in cache). The few targets whose estimate is not settled get their R again from the
    plain path for the exact singular values (:func:`settle`)."""
    dim, order, lo, smps, wfun, limit = (problem.dim, problem.order, problem.lo, problem.smps, problem.wfun,
                                         problem.limit)
    nc = len(counts)
    L = len(smps)
    T = C.shape[2]
    n_full = n_monomials(dim, order, 0)
    M = n_full - (n_monomials(dim, lo - 1, 0) if lo > 0 else 0)
    inv_r, starts, kmax, _, _, _, _, swf, sw, npos = sqrt_weights(offsets, radius, counts, wfun)
    parent, axis, power = monomial_recurrence(dim, order)
    coef = np.zeros((nc, T, L, kmax))
    est, change = np.empty(nc), np.empty(nc)
    kernels().lanes(*kernel_arrays(offsets, starts, counts, inv_r, swf),
                    parent, axis, 1.0 / np.maximum(power, 1), int(n_full - M), gmap_arrays(dim, order, lo, L),
                    int(kmax), int(M), np.ascontiguousarray(C, dtype=np.float64), int(COND_STEPS), coef, est, change)

    def lower_of(u):
        u = np.flatnonzero(u)
        ent = entries(np.r_[starts, starts[-1] + counts[-1]], u, counts)
        Bt, _, _, _ = design(offsets[ent], radius[u], counts[u], problem, True)
        h, _ = householder(Bt, inplace=True)
        return lower(h)

    cond = settle(lower_of, est, change, npos * L >= M, min(limit, 1e15))
    coef[~np.isfinite(cond)] = 0.0
    return coef, cond, npos


def solve_chunk(problem: Problem, offsets, radius, counts):
    """Batched weighted least squares for one chunk of targets of ``problem``.

    Returns the stencil coefficients (nc, T, L, kmax) over the samples, the condition
    numbers (nc,), and the neighbour counts with positive weight (nc,). ``problem.compiled``:
    use the numba kernels (:func:`~.compiled.use_compiled` decides); systems of at most
    ``problem.lanes_max_rows`` sample rows then go through :func:`solve_lanes`.
    """
    accel, solver, limit, C0 = problem.compiled, problem.solver, problem.limit, problem.C0
    nc = len(counts)
    deg = problem.degrees
    M = len(problem.alphas)
    L = len(problem.smps)
    T = C0.shape[1]
    # per-target scaling back from u_alpha = re^|alpha| D^alpha f
    C = C0[None, :, :] * radius[:, None, None] ** -deg[None, :, None].astype(float)
    if accel and solver == "qr" and L * (int(counts.max()) if nc else 0) <= problem.lanes_max_rows:
        return solve_lanes(problem, offsets, radius, counts, C)
    Bt, sw, npos, kmax = design(offsets, radius, counts, problem, accel)
    m = Bt.shape[2]
    good = npos * L >= M
    if solver == "qr":
        if accel:
            h, tau = householder(Bt, inplace=True)
            x = np.empty((nc, T, m))
            est, change = np.empty(nc), np.empty(nc)
            kernels().post_qr(np.ascontiguousarray(h), np.ascontiguousarray(tau),
                              np.ascontiguousarray(C, dtype=np.float64), int(COND_STEPS), x, est, change)
            cond = settle(lambda u: lower(h[u]), est, change, good, min(limit, 1e15))
            x[~np.isfinite(cond)] = 0.0
        else:
            h, tau = householder(Bt, inplace=False)
            Linv = tri_inverse(lower(h))
            n1, c1 = norm2(lower(h), COND_STEPS)
            n2, c2 = norm2(Linv, COND_STEPS)
            with np.errstate(all="ignore"):
                cond = settle(lambda u: lower(h[u]), n1 * n2, np.maximum(c1, c2), good, min(limit, 1e15))
            x = np.zeros((nc, T, m))
            easy = cond <= CSNE_COND
            hard = np.isfinite(cond) & ~easy
            if easy.any():
                x[easy] = csne(Bt[easy], Linv[easy], C[easy])
            if hard.any():
                x[hard] = apply_q(h[hard], tau[hard], forward(h[hard], C[hard]), m)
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


def exact_top(conds, rounds, problem: Problem):
    """Replace the estimates near the largest condition number by exact ones (in place).

    Estimates are lower bounds within a factor 0.7 of κ₂ (seen: 0.78), so every target that
    could hold the true maximum has an estimate of at least half the largest: recomputing
    those from their singular values makes ``max_cond`` exact, and it costs a few targets.
    """
    fin = np.isfinite(conds)
    if not fin.any():
        return
    top = fin & (conds >= 0.5 * conds[fin].max())
    done = np.zeros(len(conds), bool)
    for cur, pending in reversed(rounds):  # the last pass a target was solved in is its final one
        want = top[pending] & ~done[pending]
        if not want.any():
            continue
        locs = np.flatnonzero(want)
        sub = cur.subset(locs)
        Bt, _, _, _ = design(sub.offsets, sub.radius, sub.counts(), problem, False)
        h, _ = householder(np.ascontiguousarray(Bt), inplace=True)
        sv = np.linalg.svd(lower(h), compute_uv=False)
        with np.errstate(divide="ignore", invalid="ignore"):
            exact = np.where(sv[:, -1] > 0, sv[:, 0] / sv[:, -1], np.inf)
        tids = pending[locs]
        conds[tids] = exact
        done[tids] = True
