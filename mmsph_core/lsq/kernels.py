"""The compiled (numba) kernels of :mod:`mmsph_core.lsq`; loaded by :func:`.compiled.kernels` only when numba is installed.

Module-level functions, so that numba's on-disk cache (``cache=True``) is found again by the
next process: a kernel that captures another dispatcher as a closure variable gets a new
cache key in every process (the captured dispatcher pickles differently each time) and is
compiled anew. What each kernel computes is documented in :mod:`mmsph_core.lsq`.
"""
from __future__ import annotations

import numba
import numpy as np

# reassociation lets LLVM vectorise the dot products; no "nnan"/"ninf": the
# kernels test for non-finite pivots
jit = numba.njit(nogil=True, cache=True, fastmath={"reassoc", "contract", "nsz", "arcp"})


# limits: compiled kernel, numba takes flat arrays and scalars, not objects
@jit
def monomials(offs, e, inv_r, sw_e, parent, axis, inv_power, s, mono):
    # √w · s^α/α! of neighbour entry e (s = offset / re), every α up to the order
    for k in range(offs.shape[1]):
        s[k] = offs[e, k] * inv_r
    mono[0] = sw_e
    for r in range(1, parent.shape[0]):
        mono[r] = mono[parent[r]] * (s[axis[r]] * inv_power[r])


# limits: compiled kernel, numba takes flat arrays and scalars, not objects
@jit
def design(offs, starts, counts, inv_r, sw, parent, axis, inv_power, first, gmap, kmax, Bt):
    nc = counts.shape[0]
    d = offs.shape[1]
    n_full = parent.shape[0]
    M = Bt.shape[1]
    mono = np.empty(n_full)
    s = np.empty(d)
    for c in range(nc):
        for q in range(counts[c]):
            e = starts[c] + q
            monomials(offs, e, inv_r[c], sw[e], parent, axis, inv_power, s, mono)
            for i in range(M):
                Bt[c, i, q] = mono[first + i]
            for g in range(gmap.shape[0]):
                col = (g + 1) * kmax + q
                for t in range(gmap.shape[2]):
                    dst = gmap[g, 0, t]
                    if dst < 0:
                        break
                    Bt[c, dst, col] = mono[gmap[g, 1, t]]


@jit
def _power(A, n, steps, x, y):
    # ‖A‖₂ of a lower triangular A by power iteration on AᵀA, from A's row of largest norm
    best, bi = -1.0, 0
    for i in range(n):
        acc = 0.0
        for j in range(i + 1):
            acc += A[i, j] * A[i, j]
        if acc > best:
            best, bi = acc, i
    for j in range(n):
        x[j] = A[bi, j] if j <= bi else 0.0
    lam, prev = 0.0, 0.0
    for _ in range(steps):
        nrm = 0.0
        for j in range(n):
            nrm += x[j] * x[j]
        if not nrm > 0.0:  # a zero (or underflowed) vector: no estimate, the caller rejects it
            return 0.0, 1.0
        inv = 1.0 / np.sqrt(nrm)
        prev = lam
        lam = 0.0
        for i in range(n):
            acc = 0.0
            for j in range(i + 1):
                acc += A[i, j] * x[j]
            y[i] = acc * inv
            lam += y[i] * y[i]
        for j in range(n):
            x[j] = 0.0
        for i in range(n):
            yi = y[i]
            for j in range(i + 1):
                x[j] += A[i, j] * yi
    if not lam > 0.0:
        return 0.0, 1.0
    return np.sqrt(lam), abs(lam - prev) / lam


@jit
def post_qr(h, tau, C, steps, x, est, change):
    nc, M, m = h.shape
    T = C.shape[2]
    Lc = np.zeros((M, M))
    Li = np.zeros((M, M))
    v1 = np.empty(M)
    v2 = np.empty(M)
    for c in range(nc):
        ok = True
        for i in range(M):
            dgi = h[c, i, i]
            if dgi == 0.0 or not np.isfinite(dgi):
                ok = False
            for j in range(i + 1):
                Lc[i, j] = h[c, i, j]
        if not ok:
            est[c] = np.inf
            change[c] = 0.0
            for t in range(T):
                for i in range(m):
                    x[c, t, i] = 0.0
            continue
        # L⁻¹ row by row: Li[i, :] = (e_i − Σ_{j<i} L[i, j] Li[j, :]) / L[i, i]
        for i in range(M):
            for k in range(M):
                Li[i, k] = 0.0
            for j in range(i):
                a = Lc[i, j]
                for k in range(j + 1):
                    Li[i, k] -= a * Li[j, k]
            inv = 1.0 / Lc[i, i]
            for k in range(i):
                Li[i, k] *= inv
            Li[i, i] = inv
        n1, c1 = _power(Lc, M, steps, v1, v2)
        n2, c2 = _power(Li, M, steps, v1, v2)
        est[c] = n1 * n2 if n1 > 0.0 and n2 > 0.0 else np.inf  # no estimate: rejected
        change[c] = max(c1, c2)
        for t in range(T):
            xt = x[c, t]
            # Rᵀ y = C by substitution, then Q [y; 0] by the reflectors (last first)
            for i in range(M):
                acc = C[c, i, t]
                for j in range(i):
                    acc -= Lc[i, j] * xt[j]
                xt[i] = acc / Lc[i, i]
            for i in range(M, m):
                xt[i] = 0.0
            for j in range(M - 1, -1, -1):
                hj = h[c, j]
                acc = xt[j]
                for i in range(j + 1, m):
                    acc += hj[i] * xt[i]
                acc *= tau[c, j]
                xt[j] -= acc
                for i in range(j + 1, m):
                    xt[i] -= acc * hj[i]


# one pass of design, QR, condition estimate and stencils, the intermediates kept in cache
# limits: compiled kernel, numba takes flat arrays and scalars, not objects; split, it would write them to memory
@jit
def lanes(offs, starts, counts, inv_r, sw, parent, axis, inv_power, first, gmap, kmax, M, C, steps, coef, est, change):
    # design, QR, condition estimate and stencils of W targets at a time, each in one lane
    # of the last axis (loops over it are the SIMD ones); the arithmetic per target is that
    # of design + LAPACK geqr2 + post_qr. Lanes past the chunk's end stay zero and unused.
    W = 8  # = LANES
    nc = counts.shape[0]
    d = offs.shape[1]
    n_full = parent.shape[0]
    L = gmap.shape[0] + 1
    T = C.shape[2]
    mmax = max(L * kmax, M)
    H = np.zeros((M, mmax, W))
    tau = np.zeros((M, W))
    mono = np.empty(n_full)
    s = np.empty(d)
    Lc = np.zeros((M, M, W))
    Li = np.zeros((M, M, W))
    vx = np.zeros((M, W))
    vy = np.zeros((M, W))
    xt = np.zeros((mmax, W))
    acc = np.zeros(W)
    lam = np.zeros(W)
    prev = np.zeros(W)
    nrm = np.zeros(W)
    norms = np.zeros((2, W))
    chg = np.zeros((2, W))
    ok = np.zeros(W, np.bool_)
    for g0 in range(0, nc, W):
        nw = min(W, nc - g0)
        kg = 0
        for w in range(nw):
            kg = max(kg, counts[g0 + w])
        mm = max(L * kg, M)
        for i in range(M):
            for q in range(mm):
                for w in range(W):
                    H[i, q, w] = 0.0
        for w in range(nw):
            c = g0 + w
            for q in range(counts[c]):
                e = starts[c] + q
                monomials(offs, e, inv_r[c], sw[e], parent, axis, inv_power, s, mono)
                for i in range(M):
                    H[i, q, w] = mono[first + i]
                for g in range(gmap.shape[0]):
                    col = (g + 1) * kg + q
                    for t in range(gmap.shape[2]):
                        dst = gmap[g, 0, t]
                        if dst < 0:
                            break
                        H[dst, col, w] = mono[gmap[g, 1, t]]
        # Householder QR of every lane's B = H[:, :, w]ᵀ (as LAPACK geqr2), lanes side by side
        for j in range(min(M, mm)):
            for w in range(W):
                acc[w] = 0.0
            for i in range(j + 1, mm):
                for w in range(W):
                    acc[w] += H[j, i, w] * H[j, i, w]
            for w in range(W):
                alpha = H[j, j, w]
                xn = acc[w]
                beta = -np.copysign(np.sqrt(alpha * alpha + xn), alpha)
                nz = xn != 0.0
                tau[j, w] = (beta - alpha) / beta if nz else 0.0
                nrm[w] = 1.0 / (alpha - beta) if nz else 1.0
                H[j, j, w] = beta if nz else alpha
            for i in range(j + 1, mm):
                for w in range(W):
                    H[j, i, w] *= nrm[w]
            for k in range(j + 1, M):
                for w in range(W):
                    acc[w] = H[k, j, w]
                for i in range(j + 1, mm):
                    for w in range(W):
                        acc[w] += H[j, i, w] * H[k, i, w]
                for w in range(W):
                    acc[w] *= tau[j, w]
                    H[k, j, w] -= acc[w]
                for i in range(j + 1, mm):
                    for w in range(W):
                        H[k, i, w] -= acc[w] * H[j, i, w]
        for w in range(W):
            ok[w] = w < nw
        for i in range(M):
            for w in range(W):
                dgi = H[i, i, w]
                if dgi == 0.0 or not np.isfinite(dgi):
                    ok[w] = False
            for j in range(i + 1):
                for w in range(W):
                    Lc[i, j, w] = H[i, j, w]
        for w in range(W):  # failed lanes get an identity so that the arithmetic stays finite
            if not ok[w]:
                for i in range(M):
                    for j in range(i + 1):
                        Lc[i, j, w] = 1.0 if i == j else 0.0
        # L⁻¹ row by row
        for i in range(M):
            for k in range(i + 1):
                for w in range(W):
                    Li[i, k, w] = 0.0
            for j in range(i):
                for k in range(j + 1):
                    for w in range(W):
                        Li[i, k, w] -= Lc[i, j, w] * Li[j, k, w]
            for w in range(W):
                nrm[w] = 1.0 / Lc[i, i, w]
            for k in range(i):
                for w in range(W):
                    Li[i, k, w] *= nrm[w]
            for w in range(W):
                Li[i, i, w] = nrm[w]
        # ‖L‖₂ and ‖L⁻¹‖₂ by power iteration on AᵀA from A's row of largest norm
        for which in range(2):
            A = Lc if which == 0 else Li
            for w in range(W):
                best, bi = -1.0, 0
                for i in range(M):
                    a2 = 0.0
                    for j in range(i + 1):
                        a2 += A[i, j, w] * A[i, j, w]
                    if a2 > best:
                        best, bi = a2, i
                for j in range(M):
                    vx[j, w] = A[bi, j, w] if j <= bi else 0.0
                lam[w] = 0.0
                prev[w] = 0.0
            for _ in range(steps):
                for w in range(W):
                    nrm[w] = 0.0
                for j in range(M):
                    for w in range(W):
                        nrm[w] += vx[j, w] * vx[j, w]
                for w in range(W):
                    nrm[w] = 1.0 / np.sqrt(nrm[w]) if nrm[w] > 0.0 else 0.0
                    prev[w] = lam[w]
                    lam[w] = 0.0
                for i in range(M):
                    for w in range(W):
                        acc[w] = 0.0
                    for j in range(i + 1):
                        for w in range(W):
                            acc[w] += A[i, j, w] * vx[j, w]
                    for w in range(W):
                        vy[i, w] = acc[w] * nrm[w]
                        lam[w] += vy[i, w] * vy[i, w]
                for j in range(M):
                    for w in range(W):
                        vx[j, w] = 0.0
                for i in range(M):
                    for j in range(i + 1):
                        for w in range(W):
                            vx[j, w] += A[i, j, w] * vy[i, w]
            for w in range(W):
                norms[which, w] = np.sqrt(lam[w])
                chg[which, w] = abs(lam[w] - prev[w]) / lam[w] if lam[w] > 0.0 else 1.0
        for w in range(nw):
            c = g0 + w
            if ok[w] and norms[0, w] > 0.0 and norms[1, w] > 0.0:
                est[c] = norms[0, w] * norms[1, w]
                change[c] = max(chg[0, w], chg[1, w])
            else:
                est[c] = np.inf
                change[c] = 0.0
        # stencils: Rᵀ y = C by substitution, then Q [y; 0] by the reflectors (last first)
        for t in range(T):
            for i in range(M):
                for w in range(nw):
                    acc[w] = C[g0 + w, i, t]
                for w in range(nw, W):
                    acc[w] = 0.0
                for j in range(i):
                    for w in range(W):
                        acc[w] -= Lc[i, j, w] * xt[j, w]
                for w in range(W):
                    xt[i, w] = acc[w] / Lc[i, i, w]
            for i in range(M, mm):
                for w in range(W):
                    xt[i, w] = 0.0
            for j in range(M - 1, -1, -1):
                for w in range(W):
                    acc[w] = xt[j, w]
                for i in range(j + 1, mm):
                    for w in range(W):
                        acc[w] += H[j, i, w] * xt[i, w]
                for w in range(W):
                    acc[w] *= tau[j, w]
                    xt[j, w] -= acc[w]
                for i in range(j + 1, mm):
                    for w in range(W):
                        xt[i, w] -= acc[w] * H[j, i, w]
            for w in range(nw):
                c = g0 + w
                if not ok[w]:
                    continue
                cnt = counts[c]
                for l in range(L):
                    for q in range(cnt):
                        coef[c, t, l, q] = xt[l * kg + q, w] * sw[starts[c] + q]
