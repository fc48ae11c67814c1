"""Assembling the stencils of a fit into one sparse matrix per target derivative.

Chunks of solved targets come in any order (and from several threads); :class:`Assembler`
turns each into CSR pieces (folding mirror images: sign and constant of every image from the
:class:`~mmsph_core.walls.Parity`), then :meth:`Assembler.finish` lays them out as
``scipy.sparse.csr_matrix`` rows and the constant offsets of Dirichlet walls.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..neighbors import flip_axes

__all__ = ["Assembler"]


class Assembler:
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
