"""The plain operator with the conductivity taken pointwise: ``∇·(κ∇T)`` by the product rule.

No interface is located and every stencil sees every node. The conductivity is sampled at
the points, ``κ_i = κ(x_i)``, and differentiated by the plain value fit of the samples
(:func:`mmsph_core.lsq.fit`, the same order and support). For a moment ``D^β T``
the row is ``D^β`` of

    ∇·(κ∇T) = Σ_m ∂_m(κ ∂_m T),

expanded by Leibniz' rule,

    D^β ∂_m(κ ∂_m T) = Σ_{γ ≤ β+e_m} C(β+e_m, γ) D^γκ · D^{β+2e_m−γ} T,

with ``D^γκ̃`` the value and derivatives of the moving least-squares approximant of the
samples (one unanchored polynomial per point, so ``κ̃`` and its derivatives agree) of the
lowest order that has them (1 for lsq, 2 for mado, 3 for IDO: a fit of high order
overshoots a step, and ``κ̃`` turns negative), and ``D^δ T`` the method's own derivatives
(its carried moments, or its stencils). Across the interface ``κ̃`` is the step smoothed
over the support ``re``: the cost of the kink, untreated. Measured (the inclusion of radius
0.25, k = 0.01 … 100, n = 16 → 64): lsq converges, at order 0.7-1.2 from n = 32 to 64 (max
err_T 0.02-0.06 at n = 64); mado and ido, whose gradient (and ``f_xy``) rows need ``D²κ̃``
(``D³κ̃``) of the smoothed step, ``O(Δκ/re²)``, do not converge, on the lattice either
(max err_T at n = 64: mado 0.03-0.12, ido 0.07-0.12; mado on jittered clouds up to 3.0).
Smoothing ``κ̃`` over 2 (mado) or 3 (ido) supports made them converge slowly at k = 10 and
0.1 (orders 0.1-0.7 and 1.2-1.7) but not at k = 100 and 0.01. With ``κ`` constant it is the plain diffusion operator ``κ D^β∇²T``, exact
wherever the fits are.
"""
from __future__ import annotations

from itertools import product as cartesian
from math import comb

import numpy as np
import scipy.sparse as sp

from ..lsq import Fallback, Radius, fit
from .fits import FitSpec, fit_anchors
from .nodes import NodeSet
from .onesided import Equations

__all__ = ["kappa_derivatives", "product_rule_equations", "leibniz_terms"]


def _name(alpha) -> str:
    return "f" + "".join("xyz"[k] * int(a) for k, a in enumerate(alpha))


def leibniz_terms(beta, dim: int) -> list[tuple[float, tuple, tuple]]:
    """``[(coefficient, γ, δ)]`` with ``D^β ∇·(κ∇T) = Σ coefficient · D^γκ · D^δT``."""
    beta = tuple(int(b) for b in beta)
    terms: dict = {}
    for m in range(dim):
        top = list(beta)
        top[m] += 1
        for gamma in cartesian(*[range(t + 1) for t in top]):
            coef = float(np.prod([comb(t, g) for t, g in zip(top, gamma)]))
            delta = tuple(t - g + (1 if k == m else 0) for k, (t, g) in enumerate(zip(top, gamma)))
            key = (tuple(gamma), delta)
            terms[key] = terms.get(key, 0.0) + coef
    return [(c, g, d) for (g, d), c in terms.items()]


def kappa_derivatives(points, kappa, order: int, radius: float, top: int) -> dict:
    """``{γ: D^γκ̃ at the points}`` for ``|γ| ≤ top``, ``κ̃`` the moving least-squares
    approximant of the samples ``kappa`` (the unanchored value fit of order ``order`` about
    each point, :func:`mmsph_core.lsq.fit` with ``target_points``): value and derivatives
    from one polynomial per point, a step smoothed over the support ``radius``."""
    pts = np.asarray(points, dtype=float)
    dim = pts.shape[1]
    gammas = [g for g in cartesian(*[range(top + 1)] * dim) if sum(g) <= top]
    op = fit(pts, [_name(g) for g in gammas], order, "value", neighbors=Radius(radius), target_points=pts,
             fallback=Fallback("enlarge", max_grow=6))
    return {tuple(g): op.apply(_name(g), np.asarray(kappa, float)) for g in gammas}


def product_rule_equations(nodes: NodeSet, spec: FitSpec, ids, radius, dkappa: dict) -> Equations:
    """Rows ``D^β ∇·(κ∇T) = 0`` for every moment of the points ``ids`` (moment-major), the
    conductivity derivatives ``dkappa`` (:func:`kappa_derivatives`) at all points."""
    lay = nodes.layout
    dim = nodes.points.shape[1]
    ids = np.asarray(ids, dtype=np.int64)
    betas = [tuple(m[1:].count("xyz"[k]) for k in range(dim)) for m in lay.moments]
    plan = {b: leibniz_terms(b, dim) for b in betas}
    needed = sorted({_name(d) for b in betas for _, _, d in plan[b]})
    r = np.broadcast_to(np.asarray(radius, float), (lay.n_points,))[ids]
    fits = fit_anchors(nodes, ids, nodes.material[ids], r, needed, spec, see_all=True)
    rows, consts = [], []
    for b in betas:
        A, c = None, np.zeros(len(ids))
        for coef, gamma, delta in plan[b]:
            if gamma not in dkappa:
                raise ValueError(f"the conductivity derivative {gamma} is missing for the moment {_name(b)}")
            w = coef * dkappa[gamma][ids]
            term = sp.diags(w) @ fits.rows[_name(delta)]
            A = term if A is None else A + term
            c = c + w * fits.const[_name(delta)]
        rows.append(A)
        consts.append(c)
    return Equations(sp.vstack(rows, format="csr"), np.concatenate(consts), {"points": fits})
