"""Samplings, target tables, weighted design matrices and stencil entries.

A *sampling* is what is known at every neighbour: ``"value"`` (``f``, plain least squares,
eqs 7-14) or ``"value+gradient"`` (``f`` and ``∇f``, the multi-moment fit of eqs 21-33).
:func:`canonical` is the one place that translates the method names used as aliases
(``"lsq"`` → ``"value"``, ``"mado"`` → ``"value+gradient"``). The design matrices are built
here (numpy, or the compiled ``design`` kernel); see :mod:`mmsph_core.lsq` for the scaling.
"""
from __future__ import annotations

from dataclasses import dataclass

from functools import lru_cache

import numpy as np

from ..basis import monomial_recurrence, monomial_table, multi_indices, n_monomials, parse_target
from . import compiled

__all__ = ["Problem", "SAMPLINGS", "SAMPLING_ALIASES", "canonical", "samplings", "target_table", "gradient_map",
           "sqrt_weights", "design", "kernel_arrays", "gmap_arrays", "entries"]

SAMPLINGS = ("value", "value+gradient")
#: method names accepted for their sampling
SAMPLING_ALIASES = {"lsq": "value", "mado": "value+gradient"}


def canonical(sampling: str) -> str:
    """The sampling's canonical name (``"value"`` or ``"value+gradient"``; aliases ``"lsq"``, ``"mado"``)."""
    name = SAMPLING_ALIASES.get(sampling, sampling) if isinstance(sampling, str) else sampling
    if name not in SAMPLINGS:
        raise ValueError(f"unknown sampling {sampling!r}; allowed: {SAMPLINGS} "
                         f"(or the aliases {tuple(SAMPLING_ALIASES)})")
    return name


def samplings(sampling: str, dim: int) -> list[int]:
    """Sampling functionals of ``sampling`` (or an alias): -1 = point value, k = k-th gradient component."""
    if canonical(sampling) == "value":
        return [-1]
    return [-1] + list(range(dim))


def target_table(targets, dim, order, alphas_unknown, known):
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



@lru_cache(maxsize=None)
def gradient_map(dim, order, lo):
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


def sqrt_weights(offsets, radius, counts, wfun):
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


@dataclass(frozen=True, eq=False)
class Problem:
    """What every chunk of one fit shares: the unknowns (multi-indices ``alphas``), the
    samplings per neighbour, the weight function, the target table ``C0`` (unknowns ×
    targets), the dense solver and its condition limit, and the compiled paths.

    Attributes:
        alphas: (M, d) multi-indices of the unknowns.
        smps: the samplings (value; value and gradient components).
        wfun: the weight function of ``r / re``.
        C0: (M, T) the targets as combinations of the unknowns (scaled).
        solver: ``qr`` or ``cholesky``.
        limit: the largest accepted condition number.
        compiled: use the numba kernels.
        lanes_max_rows: systems of at most this many sample rows go through the lane kernel.
    """

    alphas: np.ndarray
    smps: tuple
    wfun: object
    C0: np.ndarray
    solver: str = "qr"
    limit: float = 1e15
    compiled: bool = False
    lanes_max_rows: int = 64

    @property
    def dim(self) -> int:
        return int(self.alphas.shape[1])

    @property
    def degrees(self) -> np.ndarray:
        return self.alphas.sum(axis=1)

    @property
    def order(self) -> int:
        return int(self.degrees.max())

    @property
    def lo(self) -> int:
        """The lowest degree among the unknowns (anchored data fix the lower ones)."""
        return int(self.degrees.min())


def design(offsets, radius, counts, problem: Problem, use_kernels: bool):
    """Weighted design matrices of one chunk, transposed: ``Bt`` (nc, M, m), rows = unknowns.

    Columns of target c: value samples of its kmax neighbour slots, then each gradient
    component; padded slots are zero; ``m = max(L·kmax, M)``. Also returns ``√w`` (nc, kmax)
    and the number of neighbours with positive weight.
    """
    dim, order, lo, smps, wfun = problem.dim, problem.order, problem.lo, problem.smps, problem.wfun
    nc = len(counts)
    L = len(smps)
    n_full = n_monomials(dim, order, 0)
    M = n_full - (n_monomials(dim, lo - 1, 0) if lo > 0 else 0)
    inv_r, starts, kmax, full, flat, s, sf, swf, sw, npos = sqrt_weights(offsets, radius, counts, wfun)
    m = max(L * kmax, M)
    if use_kernels:
        parent, axis, power = monomial_recurrence(dim, order)
        Bt = np.zeros((nc, M, m))
        compiled.kernels().design(*kernel_arrays(offsets, starts, counts, inv_r, swf),
                                  parent, axis, 1.0 / np.maximum(power, 1), int(n_full - M),
                                  gmap_arrays(dim, order, lo, L), int(kmax), Bt)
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
    for li, (dst, src) in enumerate(gradient_map(dim, order, lo)[: L - 1], start=1):
        Bt[:, dst, li * kmax:(li + 1) * kmax] = V[:, src, :]
    return Bt, sw, npos, kmax


def kernel_arrays(offsets, starts, counts, inv_r, swf):
    """A chunk's per-entry arrays in the one layout the compiled kernels are compiled for
    (C-contiguous float64 and int64, whatever the neighbour lists hold), so that
    :func:`~.warmup.compile_kernels` covers every call and no fit compiles anything."""
    f8, i8 = np.float64, np.int64
    return (np.ascontiguousarray(offsets, dtype=f8), np.ascontiguousarray(starts, dtype=i8),
            np.ascontiguousarray(counts, dtype=i8), np.ascontiguousarray(inv_r, dtype=f8),
            np.ascontiguousarray(swf, dtype=f8))


@lru_cache(maxsize=None)
def gmap_arrays(dim, order, lo, L):
    """Gradient maps as one padded (L - 1, 2, width) int array for the compiled kernel."""
    gm = gradient_map(dim, order, lo)
    n = L - 1
    width = max([len(d) for d, _ in gm[:n]] + [0])
    out = np.full((n, 2, width), -1, np.intp)
    for k in range(n):
        d, s_ = gm[k]
        out[k, 0, :len(d)] = d
        out[k, 1, :len(s_)] = s_
    return out


def entries(indptr, sel, cnt):
    """Flat neighbour-list entries of the targets ``sel`` (a slice when they are consecutive)."""
    if len(sel) and sel[-1] - sel[0] + 1 == len(sel) and np.all(np.diff(sel) == 1):
        return slice(int(indptr[sel[0]]), int(indptr[sel[-1] + 1]))
    c = cnt[sel]
    return np.repeat(indptr[sel] - (np.cumsum(c) - c), c) + np.arange(int(c.sum()))
