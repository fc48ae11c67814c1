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
every sample, eq 13 and its gradient) is factorised by a batched Householder QR,
``B = Q R``; the stencil of a target operator ``c`` (a combination of derivatives) is
``a = W^{1/2} Q R^{−T} c``, so a derivative is the sparse product ``A @ moments``. The
condition number reported is ``κ₂(B)`` (from the singular values of R); QR loses
``κ₂(B)·ε`` digits where the normal equations (``solver="cholesky"``, a Jacobi-scaled
Cholesky factorisation of ``BᵀB``) lose ``κ₂(B)²·ε``.

Bad neighbourhoods. A target whose system is rank deficient or has ``κ₂(B) > cond_max``
(too few neighbours, points on a line, duplicates) never yields a stencil silently:
``fallback="error"`` raises :class:`FitError`; ``fallback="enlarge"`` grows the radius
of just those targets by ``grow`` until their system is well conditioned, at most
``max_grow`` times, then raises.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .basis import gradient_rows, multi_indices, parse_target, power_table, value_rows
from .neighbors import Box, Neighborhood, Parity, check_points, find_neighbors, flip_axes
from .weights import weight as get_weight

__all__ = ["FitError", "FitDiagnostics", "Operator", "fit", "SAMPLINGS", "FALLBACKS", "SOLVERS"]

SAMPLINGS = ("value", "value+gradient")
FALLBACKS = ("enlarge", "error")
SOLVERS = ("qr", "cholesky")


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


def _solve_chunk(offsets, radius, counts, alphas, samplings, wfun, C0, solver):
    """Batched weighted least squares for one chunk of targets.

    Returns the stencil coefficients (nc, L, kmax, T) over the samples, the condition
    numbers (nc,), and the neighbour counts with positive weight (nc,).
    """
    nc = len(counts)
    dim = offsets.shape[1]
    kmax = int(counts.max()) if nc else 0
    M = len(alphas)
    L = len(samplings)
    T = C0.shape[1]
    rows = np.repeat(np.arange(nc), counts)
    slot = np.arange(len(rows)) - np.repeat(np.cumsum(counts) - counts, counts)
    S = np.zeros((nc, kmax, dim))
    S[rows, slot] = offsets / radius[rows, None]
    q = np.sqrt(np.einsum("ckd,ckd->ck", S, S))
    valid = np.zeros((nc, kmax), bool)
    valid[rows, slot] = True
    w = np.where(valid, wfun(q), 0.0)
    npos = np.count_nonzero(w > 0, axis=1)
    sw = np.sqrt(w)
    pw = power_table(S, int(alphas.max(initial=1)))
    blocks = []
    for smp in samplings:
        base = value_rows(S, alphas, pw) if smp < 0 else gradient_rows(S, alphas, smp, pw)
        blocks.append(base * sw[..., None])
    B = np.concatenate(blocks, axis=1)  # (nc, L*kmax, M)
    pad = M - B.shape[1]
    if pad > 0:  # fewer samples than unknowns: rank deficient; pad so the factorisation has full shape
        B = np.concatenate([B, np.zeros((nc, pad, M))], axis=1)

    deg = alphas.sum(axis=1)
    # per-target scaling back from u_alpha = re^|alpha| D^alpha f
    C = C0[None, :, :] / radius[:, None, None] ** deg[None, :, None]
    good = npos * L >= M
    cond = np.full(nc, np.inf)
    if solver == "qr":
        Q, R = np.linalg.qr(B, mode="reduced")
        sv = np.linalg.svd(R, compute_uv=False)
        with np.errstate(divide="ignore", invalid="ignore"):
            cond = np.where(good & (sv[:, -1] > 0), sv[:, 0] / sv[:, -1], np.inf)
        ok = np.isfinite(cond) & (cond < 1e15)
        R[~ok] = np.eye(M)  # no stencil is kept for these; avoid a singular solve
        Y = np.linalg.solve(np.swapaxes(R, 1, 2), C)  # R^T Y = C
        coef = np.matmul(Q, Y)  # (nc, L*kmax, T)
    elif solver == "cholesky":
        A = np.matmul(np.swapaxes(B, 1, 2), B)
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
        coef = np.matmul(B, Z)
    else:
        raise ValueError(f"unknown solver {solver!r}; allowed: {SOLVERS}")
    coef = coef[:, : L * kmax].reshape(nc, L, kmax, T) * sw[:, None, :, None]
    return coef, cond, npos


def fit(points: np.ndarray, targets, order: int, sampling: str = "value", radius=None, k: int | None = None,
        weight: str = "quadratic", target_points: np.ndarray | None = None, box: Box | None = None,
        parity: Parity | None = None, fallback: str = "enlarge", solver: str = "qr",
        cond_max: float = 1e10, grow: float = 1.25, max_grow: int = 10, chunk: int = 2048,
        neighborhood: Neighborhood | None = None, method: str | None = None) -> Operator:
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
    chunk : targets per batched solve (bounds memory)
    neighborhood : a precomputed :class:`Neighborhood` to reuse (must match the other arguments)

    Returns
    -------
    Operator
    """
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
    if neighborhood is None:
        nb = find_neighbors(pts, None if anchored else tgt, radius=radius, k=k, box=box, mirror=mirror)
    else:
        nb = neighborhood
        if nb.n_targets != n_t or nb.n_sources != n_src:
            raise ValueError("the neighborhood given does not match the points and targets")
    timings["neighbors"] += time.perf_counter() - t0
    base_radius = nb.radius.copy()

    t0 = time.perf_counter()
    conds, npos = np.full(n_t, np.inf), np.zeros(n_t, int)
    radius_used = base_radius.copy()
    asm = _Assembler(n_src, n_t, dim, len(targets), smps, parity, anchored, multi)
    # solve all targets in chunks, then retry the failures with a larger radius
    pending = np.arange(n_t)
    cur = nb
    step = 0
    while True:
        cnt = cur.counts()
        for a in range(0, len(pending), chunk):
            sel = np.arange(a, min(a + chunk, len(pending)))
            lo, hi = cur.indptr[sel[0]], cur.indptr[sel[-1] + 1]
            coef, cnd, npz = _solve_chunk(cur.offsets[lo:hi], cur.radius[sel], cnt[sel], alphas, smps,
                                          wfun, C0, solver)
            tids = pending[sel]
            conds[tids], npos[tids], radius_used[tids] = cnd, npz, cur.radius[sel]
            good = cnd <= limit
            asm.add(coef[good], cur, sel[good], tids[good])
        failed = pending[~(conds[pending] <= limit)]
        if len(failed) == 0:
            break
        if fallback == "error" or step >= max_grow:
            first = int(failed[0])
            what = ("fallback='error'" if fallback == "error"
                    else f"fallback='enlarge', even after enlarging the radius {max_grow} times by {grow}")
            raise FitError(
                f"{len(failed)} of {n_t} points have a degenerate or ill-conditioned neighbourhood for "
                f"{sampling} least squares of order {order} in {dim}-D ({M} unknowns, {len(smps)} sample(s) per "
                f"neighbour, cond limit {limit:.1e}) with {what}; first: point {first} at {tgt[first].tolist()} "
                f"with {int(npos[first])} neighbour(s), cond = {conds[first]:.3g}, radius = {radius_used[first]:.4g}")
        step += 1
        t1 = time.perf_counter()
        cur = find_neighbors(pts, tgt[failed], radius=radius_used[failed] * grow, box=box, mirror=mirror,
                             exclude_self=anchored, target_ids=failed if anchored else None)
        timings["neighbors"] += time.perf_counter() - t1
        pending = failed
    matrices, offsets = asm.finish(targets, n_mom, direct)
    timings["weights"] += time.perf_counter() - t0
    diag = FitDiagnostics(n_neighbors=npos, cond=conds, radius=radius_used,
                          radius_factor=radius_used / base_radius, n_unknowns=M)
    return Operator(method=method or ("mado" if multi else "lsq"), dim=dim, n_moments=n_mom,
                    matrices=matrices, offsets=offsets, diagnostics=diag, timings=timings)


class _Assembler:
    """Collects stencils chunk by chunk as CSR rows, folding mirror images.

    Row ``i`` of every target matrix holds, in order: the neighbour entries of each
    sampling (value, then gradient components) and, for anchored fits, one entry per known
    moment of the target itself. All targets share this pattern; only the data differ.
    """

    def __init__(self, n_src, n_t, dim, n_targets, smps, parity, anchored, multi):
        self.n_src, self.n_t, self.dim = n_src, n_t, dim
        self.smps, self.parity, self.anchored, self.multi = smps, parity, anchored, multi
        self.n_known = (1 + (dim if multi else 0)) if anchored else 0
        self.parts = []  # (tids, lengths, cols, data (nnz, T))
        self.consts = np.zeros((n_targets, n_t))

    def add(self, coef, nbh, locs, tids):
        """coef (ng, L, kmax, T) of targets at positions ``locs`` of ``nbh``, global ids ``tids``."""
        ng = len(tids)
        if ng == 0:
            return
        dim, n_src, L = self.dim, self.n_src, len(self.smps)
        cnt = nbh.counts()[locs]
        kmax = coef.shape[2]
        T = coef.shape[3]
        valid = np.arange(kmax)[None, :] < cnt[:, None]
        ent = np.where(valid, nbh.indptr[locs][:, None] + np.arange(kmax)[None, :], 0)
        j = nbh.indices[ent]
        rad = nbh.radius[locs][:, None]
        flips = nbh.flips[ent]
        if self.parity is not None:
            sigma, kappa = self.parity.image_map(flips, dim)
            flipped = flip_axes(flips, dim)
            kap = np.where(valid, kappa, 0.0)
            self.consts[:, tids] += np.einsum("rkt,rk->tr", coef[:, 0], kap)
        else:
            sigma = np.ones(j.shape)
            flipped = np.zeros(j.shape + (dim,), bool)
        nk = self.n_known
        width = L * kmax + nk
        cols = np.empty((ng, width), np.int64)
        data = np.empty((ng, width, T))
        mask = np.ones((ng, width), bool)
        for li, smp in enumerate(self.smps):
            if smp < 0:
                mom, factor = 0, sigma
            else:
                mom, factor = 1 + smp, rad * sigma * np.where(flipped[..., smp], -1.0, 1.0)
            sl = slice(li * kmax, (li + 1) * kmax)
            cols[:, sl] = mom * n_src + j
            data[:, sl] = coef[:, li] * factor[..., None]
            mask[:, sl] = valid
        if nk:
            base = L * kmax
            # the known part of the Taylor series at the target: f_i (and grad f_i)
            cols[:, base] = tids
            data[:, base] = -coef[:, 0].sum(axis=1)
            if self.multi:
                off = np.where(valid[..., None], nbh.offsets[ent], 0.0)
                for kax in range(dim):
                    cols[:, base + 1 + kax] = (1 + kax) * n_src + tids
                    data[:, base + 1 + kax] = (-np.einsum("rkt,rk->rt", coef[:, 0], off[..., kax])
                                               - rad * coef[:, 1 + kax].sum(axis=1))
        self.parts.append((np.asarray(tids), mask.sum(axis=1), cols[mask], data[mask]))

    def finish(self, targets, n_mom, direct):
        n_t, n_src = self.n_t, self.n_src
        lengths = np.zeros(n_t, np.int64)
        for tids, ln, _, _ in self.parts:
            lengths[tids] = ln
        indptr = np.concatenate([[0], np.cumsum(lengths)])
        nnz = int(indptr[-1])
        cols = np.empty(nnz, np.int64)
        data = np.empty((nnz, len(targets)))
        for tids, ln, c, d in self.parts:
            within = np.arange(len(c)) - np.repeat(np.cumsum(ln) - ln, ln)
            dest = np.repeat(indptr[tids], ln) + within
            cols[dest] = c
            data[dest] = d
        if direct:
            # targets on known moments ("f", or "fx" for value+gradient): the diagonal entries
            # of the known moments sit at the end of each row, moment 0 first
            base = indptr[1:] - self.n_known
            for t, mom, cf in direct:
                data[base + mom, t] += cf
        matrices, offsets = {}, {}
        index_dtype = np.int32 if n_mom * n_src < 2**31 and nnz < 2**31 else np.int64
        ip, ix = indptr.astype(index_dtype), cols.astype(index_dtype)
        for t, name in enumerate(targets):
            A = sp.csr_matrix((np.ascontiguousarray(data[:, t]), ix, ip), shape=(n_t, n_mom * n_src))
            matrices[name] = A
            offsets[name] = self.consts[t]
        return matrices, offsets
