"""Constrained local least squares with general linear data: the stencil engine of the
interface treatments.

A stencil is a Taylor polynomial of order ``p`` about an anchor ``x_a``, in offsets scaled
by the support radius ``re`` (``s = (x − x_a)/re``, unknowns ``u_α = re^{|α|} D^α T`` for
``0 ≤ |α| ≤ p``, as in ``docs/method.md``, eqs 7-14 and 21-33). Its data are *functionals*:
a value ``T(x_j)``, a directional derivative ``d·∇T(x_j)`` or a second derivative
``∂²T/∂x∂y (x_j)``, each at an offset and each equal to an affine expression of the global
unknowns ``U`` (one unknown times a coefficient, plus a constant). A functional of order
``q`` has the row ``Σ_{|γ|=q} L_γ ∂_s^γ (s^α/α!)`` and the data ``re^q ×`` (its expression),
so that every row is dimensionless (eq 24, as used).

The anchor's own functionals are *hard* (the fit passes through them: the anchored fits
of eqs 7 and 21), the neighbours' are *soft* (weighted residuals, one weight ``w_j`` for
all functionals of a node)::

    min_u Σ_j w_j (b_j u − d_j)²   subject to   C u = c.

With ``C = U_c Σ_c V_cᵀ``, ``C⁺ = V_1 Σ_c⁻¹ U_cᵀ`` and the null space ``N = V_2``,
``u = C⁺c + N v`` and ``W^{1/2} B N = Q R`` (Householder QR), a target ``c_tᵀ u`` (a
combination of derivatives at the anchor) is

    c_tᵀ u = Σ_j y_j d_j + Σ_c z_c c_c,
    y = W^{1/2} Q R^{−T} Nᵀ c_t,        z = C⁺ᵀ (c_t − Bᵀ y),

a fixed linear combination of the data: a stencil row over ``U`` and a constant. It is
exact on every polynomial of degree ≤ p. The condition number reported is
``κ₂(W^{1/2} B N) = σ_max(R)/σ_min(R)``; a stencil with ``κ₂ > cond_max`` (or with fewer
samples than free unknowns) is *failed* and never yields a row.

With ``constant_laplacian`` every anchor also gets the homogeneous hard constraints

    D^β ∇²u = 0 at the anchor, for 1 ≤ |β| ≤ p − 2,

so the fitted polynomial has a constant Laplacian (for p ≥ 2: its Laplacian is the
anchor's ``∇²``, a free unknown): the polynomials of a source-free steady equation,
``∇²T = 0`` on one material, up to that one constant. A Taylor polynomial of a harmonic
function satisfies them, so the fit stays exact on harmonic polynomials of degree ≤ p,
and in 2-D it has ``2p + 2`` free coefficients (the harmonic polynomials and one with
``∇² = 1``) instead of ``(p+1)(p+2)/2``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..basis import multi_indices, parse_target, value_rows

__all__ = ["Functionals", "StencilRows", "solve_stencils", "derivative_rows", "laplacian_constraints", "GAMMAS"]


def GAMMAS(dim: int) -> np.ndarray:
    """The derivative multi-indices a functional may combine: all ``γ`` with ``|γ| ≤ 2``."""
    return multi_indices(dim, 2, 0)


@dataclass(frozen=True)
class Functionals:
    """A flat table of functionals, one entry per (anchor, functional), sorted by anchor.

    Attributes
    ----------
    anchor : (E,) int, the stencil the entry belongs to
    offset : (E, d) physical offset ``x_j − x_a`` (zero for hard entries)
    gamma : (E, G) coefficients ``L_γ`` over :func:`GAMMAS`; all ``γ`` of an entry share ``|γ| = order``
    order : (E,) int, ``q``
    weight : (E,) least-squares weight (ignored for hard entries)
    hard : (E,) bool, the anchor's own data (equality constraints)
    idx : (E,) int, the global unknown of the expression (−1: none)
    coef : (E,) its coefficient
    const : (E,) the constant of the expression
    node : (E,) the node the datum belongs to (−1: none given)
    """

    anchor: np.ndarray
    offset: np.ndarray
    gamma: np.ndarray
    order: np.ndarray
    weight: np.ndarray
    hard: np.ndarray
    idx: np.ndarray
    coef: np.ndarray
    const: np.ndarray
    node: np.ndarray

    @classmethod
    def concat(cls, parts: list["Functionals"]) -> "Functionals":
        """One table from several, stably sorted by anchor."""
        parts = [p for p in parts if len(p.anchor)]
        if not parts:
            raise ValueError("no functionals to fit")
        fields = {name: np.concatenate([getattr(p, name) for p in parts]) for name in cls.__dataclass_fields__}
        order = np.argsort(fields["anchor"], kind="stable")
        return cls(**{name: v[order] for name, v in fields.items()})


@dataclass
class StencilRows:
    """The fitted stencils: per target a sparse matrix over the unknowns and a constant.

    Attributes
    ----------
    rows : dict target → (S, n_unknowns) CSR
    const : dict target → (S,)
    cond : (S,) condition numbers ``κ₂(W^{1/2} B N)`` (inf where failed)
    n_soft : (S,) soft samples with positive weight
    failed : (S,) bool
    """

    rows: dict
    const: dict
    cond: np.ndarray
    n_soft: np.ndarray
    failed: np.ndarray


def derivative_rows(s: np.ndarray, alphas: np.ndarray, gamma: np.ndarray, gammas: np.ndarray) -> np.ndarray:
    """Rows ``Σ_γ L_γ ∂_s^γ (s^α/α!)`` for every α: shape ``s.shape[:-1] + (M,)``.

    ``∂^γ (s^α/α!) = s^{α−γ}/(α−γ)!`` where ``α ≥ γ`` and 0 elsewhere.
    """
    out = np.zeros(s.shape[:-1] + (len(alphas),))
    for g, gam in enumerate(gammas):
        lg = gamma[..., g]
        if not np.any(lg):
            continue
        shifted = alphas - gam
        ok = np.all(shifted >= 0, axis=1)
        vals = np.zeros(s.shape[:-1] + (len(alphas),))
        if ok.any():
            vals[..., ok] = value_rows(s, shifted[ok])
        out += lg[..., None] * vals
    return out


def laplacian_constraints(dim: int, order: int) -> np.ndarray:
    """``(K, M)`` rows over the scaled coefficients ``u_α`` (``alphas = multi_indices(dim,
    order, 0)``), one per ``β`` with ``1 ≤ |β| ≤ order − 2``: ``Σ_k u_{β+2e_k} = 0``, i.e.
    ``D^β ∇²u = 0`` at the anchor (the scaling ``re^{|β|+2}`` is common to the row), each
    normalised to unit length."""
    alphas = multi_indices(dim, order, 0)
    index = {tuple(int(v) for v in a): i for i, a in enumerate(alphas)}
    betas = multi_indices(dim, order - 2, 1) if order >= 3 else np.zeros((0, dim), int)
    out = np.zeros((len(betas), len(alphas)))
    for r, beta in enumerate(betas):
        for k in range(dim):
            out[r, index[tuple(int(b) + 2 * (j == k) for j, b in enumerate(beta))]] = 1.0 / np.sqrt(dim)
    return out


def _target_vectors(targets, dim: int, alphas: np.ndarray) -> np.ndarray:
    """``(T, M)``: each target's coefficient on the physical derivatives ``D^α`` (unscaled)."""
    index = {tuple(int(v) for v in a): m for m, a in enumerate(alphas)}
    out = np.zeros((len(targets), len(alphas)))
    for t, name in enumerate(targets):
        for alpha, coef in parse_target(name, dim).items():
            if alpha not in index:
                raise ValueError(f"target {name!r} needs derivatives beyond the fit's order {int(alphas.max())}")
            out[t, index[alpha]] += coef
    return out


def _chunk_solve(B, sw, Cm, Ct):
    """One chunk: ``B`` (S, J, M) soft rows, ``sw`` (S, J) √w, ``Cm`` (S, m, M) hard rows,
    ``Ct`` (S, M, T) scaled target vectors → ``Y`` (S, J, T), ``Z`` (S, m, T), cond (S,)."""
    S, J, M = B.shape
    m = Cm.shape[1]
    r = M - m
    if m:
        Uc, sc, Vt = np.linalg.svd(Cm, full_matrices=True)
        bad_c = sc[:, -1] <= 1e-12 * sc[:, 0]
        N = np.swapaxes(Vt[:, m:, :], 1, 2)                                # (S, M, r)
        inv = 1.0 / np.where(bad_c[:, None], 1.0, sc)
        Cp = np.swapaxes(Vt[:, :m, :], 1, 2) @ (np.swapaxes(Uc, 1, 2) * inv[:, :, None])   # (S, M, m)
    else:
        bad_c, N, Cp = np.zeros(S, bool), np.broadcast_to(np.eye(M), (S, M, M)), np.zeros((S, M, 0))
    A = sw[:, :, None] * (B @ N)                                           # (S, J, r)
    if J < r:
        A = np.concatenate([A, np.zeros((S, r - J, r))], axis=1)
    Q, R = np.linalg.qr(A)
    sv = np.linalg.svd(R, compute_uv=False)
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.where(sv[:, -1] > 0, sv[:, 0] / sv[:, -1], np.inf)
    cond[bad_c | ~np.isfinite(cond)] = np.inf
    ok = np.isfinite(cond)
    Rs = np.where(ok[:, None, None], R, np.eye(r))
    H = np.linalg.solve(np.swapaxes(Rs, 1, 2), np.swapaxes(N, 1, 2) @ Ct)    # (S, r, T)
    Y = sw[:, :, None] * (Q[:, :J, :] @ H)                                  # (S, J, T)
    Z = np.swapaxes(Cp, 1, 2) @ (Ct - np.swapaxes(B, 1, 2) @ Y)            # (S, m, T)
    return Y, Z, cond


def solve_stencils(fun: Functionals, radius: np.ndarray, targets, order: int, *, n_unknowns: int,
                   cond_max: float = 1e10, chunk: int = 512, constant_laplacian: bool = False) -> StencilRows:
    """Fit every anchor's stencil and return its target rows (see the module docstring).

    Parameters
    ----------
    fun : the functionals of all anchors (hard and soft), sorted by anchor
    radius : (S,) support radius ``re`` of each anchor (the offsets are scaled by it)
    targets : target names (``"lap"``, ``"lap_x"``, ``"fx"``, ...; :func:`~mmsph_core.basis.parse_target`)
    order : Taylor order p
    n_unknowns : length of the global unknown vector
    cond_max : largest accepted ``κ₂``; above it (or rank deficient) a stencil is failed
    chunk : anchors per batched solve
    constant_laplacian : fit every stencil with a constant Laplacian (module docstring)

    Returns
    -------
    StencilRows (rows of failed anchors are zero; the caller decides what to do with them)
    """
    radius = np.asarray(radius, dtype=float)
    S = len(radius)
    dim = fun.offset.shape[1]
    alphas = multi_indices(dim, order, 0)
    gammas = GAMMAS(dim)
    targets = list(targets)
    tvec = _target_vectors(targets, dim, alphas)                           # (T, M)
    extra = laplacian_constraints(dim, order) if constant_laplacian else np.zeros((0, len(alphas)))
    lists = {}
    for name, mask in (("hard", fun.hard), ("soft", ~fun.hard)):
        ent = np.flatnonzero(mask)                      # still sorted by anchor
        cnt = np.bincount(fun.anchor[ent], minlength=S)
        lists[name] = (ent, np.concatenate([[0], np.cumsum(cnt)[:-1]]), cnt)
    n_soft = np.bincount(fun.anchor[~fun.hard & (fun.weight > 0)], minlength=S)
    scale_e = radius[fun.anchor] ** fun.order                               # data scaling re^q
    rows_out = {t: [] for t in targets}
    cond = np.full(S, np.inf)
    for m in np.unique(lists["hard"][2]):
        group = np.flatnonzero(lists["hard"][2] == m)
        group = group[np.argsort(lists["soft"][2][group], kind="stable")]
        for a0 in range(0, len(group), chunk):
            ids = group[a0:a0 + chunk]
            _solve_group(fun, ids, int(m), radius, (alphas, gammas, tvec, extra), (scale_e, lists), (rows_out, cond))
    failed = ~(cond <= cond_max)
    mats, consts = {}, {}
    for t, name in enumerate(targets):
        parts = rows_out[name]
        r = np.concatenate([p[0] for p in parts]) if parts else np.zeros(0, int)
        c = np.concatenate([p[1] for p in parts]) if parts else np.zeros(0, int)
        v = np.concatenate([p[2] for p in parts]) if parts else np.zeros(0)
        k = np.concatenate([p[3] for p in parts]) if parts else np.zeros(0)
        keep = ~failed[r]
        has = keep & (c >= 0)
        mats[name] = sp.csr_matrix((v[has], (r[has], c[has])), shape=(S, n_unknowns))
        consts[name] = np.bincount(r[keep], weights=k[keep], minlength=S)
    return StencilRows(rows=mats, const=consts, cond=cond, n_soft=n_soft, failed=failed)


def _solve_group(fun, ids, m, radius, basis, entries, out):
    """Fit the anchors ``ids`` (all with ``m`` hard functionals) and collect their entries
    ``(anchor, unknown, coefficient, constant)`` per target into ``out = (rows_out, cond)``;
    ``entries = (data scaling re^q per entry, hard/soft entry lists)``; ``basis`` ends with
    the extra homogeneous constraint rows (K, M) of every anchor."""
    alphas, gammas, tvec, extra = basis
    scale_e, lists = entries
    rows_out, cond = out
    re = radius[ids]
    padded = {}
    for name, width in (("soft", None), ("hard", m)):
        ent, starts, cnt = lists[name]
        cnt = cnt[ids]
        width = max(int(cnt.max(initial=0)), 1) if width is None else width
        pos = np.arange(width)
        take = pos[None, :] < cnt[:, None]
        src = ent[(starts[ids][:, None] + pos[None, :])[take]]              # entries, row-major
        loc = np.nonzero(take)[0]                                           # their anchor in the chunk
        s_off = fun.offset[src] / re[loc, None] if name == "soft" else np.zeros((len(src), alphas.shape[1]))
        rows = np.zeros((len(ids), width, len(alphas)))
        rows[take] = derivative_rows(s_off, alphas, fun.gamma[src], gammas)
        sw = np.zeros((len(ids), width))
        if name == "soft":
            sw[take] = np.sqrt(np.maximum(fun.weight[src], 0.0))
        padded[name] = (rows, sw, take, src)
    B, sw, take_s, src_s = padded["soft"]
    Cm, _, take_h, src_h = padded["hard"]
    deg = alphas.sum(axis=1)
    Ct = tvec.T[None, :, :] * (re[:, None, None] ** -deg[None, :, None])   # (S, M, T)
    if len(extra):
        Cm = np.concatenate([Cm, np.broadcast_to(extra, (len(ids),) + extra.shape)], axis=1)
    Y, Z, cnd = _chunk_solve(B, sw, Cm, Ct)
    Z = Z[:, :m]                                                            # the constraints carry no data
    cond[ids] = cnd
    ents = np.concatenate([src_s, src_h])
    wts = np.concatenate([Y[take_s], Z[take_h]])
    eff = wts * scale_e[ents][:, None]
    anchors = fun.anchor[ents]
    for t, name in enumerate(rows_out):
        rows_out[name].append((anchors, fun.idx[ents], eff[:, t] * fun.coef[ents], eff[:, t] * fun.const[ents]))
