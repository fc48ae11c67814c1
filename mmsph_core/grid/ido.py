"""IDO on the cell-centred lattice (eqs 17-20; Aoki 1997 in 2-D): the quintic Hermite
scheme, 4th order, carrying f and its gradient (2-D: also f_xy), with mirror or one-sided
closures (conventions of :mod:`mmsph_core.grid`)."""
from __future__ import annotations

from math import factorial
from typing import Iterable, Mapping

import numpy as np
import scipy.sparse as sp

from ..operator import Operator
from ..walls import WALLS
from .common import _Assembler, _as_targets, _check_box, _check_int, _check_parity, _derived_rule, _embed, _operator, _summed

IDO_CLOSURES = ("mirror", "one-sided")


# Interior IDO stencils in units of dx, derived from the quintic Hermite interpolant
# p(s) = sum_{k=0}^5 a_k s^k through s = -1, 0, 1 with values f_{-1}, f_0, f_1 and slopes
# dx * f_x at the same nodes. Splitting into even/odd parts:
#   a_2 + a_4 = (f_1 + f_{-1})/2 - f_0,     2 a_2 + 4 a_4 = (f'_1 - f'_{-1})/2
#   a_3 + a_5 = (f_1 - f_{-1})/2 - f'_0,    3 a_3 + 5 a_5 = (f'_1 + f'_{-1})/2 - f'_0
# gives f_xx = 2 a_2 / dx^2 and f_xxx = 6 a_3 / dx^3, i.e.
#   f_xx,i  = 2 (f_{i+1} - 2 f_i + f_{i-1}) / dx^2 - (f_x,{i+1} - f_x,{i-1}) / (2 dx)   (eq 19)
#   f_xxx,i = (15/2)(f_{i+1} - f_{i-1}) / dx^3
#             - (3/2)(f_x,{i+1} + 8 f_x,i + f_x,{i-1}) / dx^2                         (eq 20)
# The derivation confirms the 1/(2 dx) in the slope term of eq 19 (the restatement in
# PAPER.md prints 1/dx, which is wrong: it fails on f = x^2). Eq 20 is as printed.
_IDO_INTERIOR = {
    # m: (value weights at i-1, i, i+1 ; slope weights at i-1, i, i+1)
    2: (np.array([2.0, -4.0, 2.0]), np.array([0.5, 0.0, -0.5])),
    3: (np.array([-7.5, 0.0, 7.5]), np.array([-1.5, -12.0, -1.5])),
}


def _hermite_weights(x0: float, xs, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Weights of the ``m``-th derivative at ``x0`` of the Hermite interpolant on ``xs``.

    The interpolant has degree ``2 s - 1`` and matches values and slopes at the ``s``
    nodes; ``f^(m)(x0) ~= sum_j (wf_j f_j + wg_j f'_j)``. Solved from the local
    ``2s x 2s`` linear system in coordinates relative to ``x0``.
    """
    xs = np.asarray(xs, dtype=float).ravel() - x0
    s = xs.size
    deg = 2 * s - 1
    if m > deg:
        return np.zeros(s), np.zeros(s)
    k = np.arange(deg + 1)
    V = np.zeros((2 * s, deg + 1))
    V[:s] = xs[:, None] ** k
    V[s:, 1:] = k[1:] * xs[:, None] ** (k[1:] - 1)
    d = np.zeros(deg + 1)
    d[m] = factorial(m)              # m-th derivative of s^m at 0
    w = np.linalg.solve(V.T, d)
    return w[:s], w[s:]


def _ido_1d(n: int, m: int, closure: str, rules, dx: float):
    """1-D IDO operator of the m-th derivative acting on the pair (u, u_x).

    ``rules`` are the (lo, hi) wall rules of the value ``u``; the slope ``u_x`` (normal
    derivative) gets the flipped rules. Returns (A_value, A_slope, c).
    """
    wf_c, wg_c = _IDO_INTERIOR[m]
    rl, rh = rules if rules else (("even", 0.0), ("even", 0.0))
    af = _Assembler(n, rl, rh)
    ag = _Assembler(n, _derived_rule(rl, 1, 1), _derived_rule(rh, 1, 1))
    edge = {}
    if closure == "one-sided":
        edge[0] = (np.arange(3),) + _hermite_weights(0.0, [0, 1, 2], m)
        edge[n - 1] = (np.arange(n - 3, n),) + _hermite_weights(float(n - 1),
                                                                [n - 3, n - 2, n - 1], m)
    for i in range(n):
        if i in edge:
            nodes, wf, wg = edge[i]
        else:
            nodes, wf, wg = np.arange(i - 1, i + 2), wf_c, wg_c
        for j, a, b in zip(nodes, wf, wg):
            if a != 0.0:
                af.add(i, int(j), a)
            if b != 0.0:
                ag.add(i, int(j), b)
    if np.any(ag.c):                              # slopes never carry a wall value
        raise AssertionError("internal: slope ghost with nonzero wall value")
    return af.matrix(dx ** -m), ag.matrix(dx ** (1 - m)), af.c / dx ** m


# Moments: name -> (block index, derivative counts per axis)
_IDO_MOMENTS = {
    1: {"f": (0, (0,)), "fx": (1, (1,))},
    2: {"f": (0, (0, 0)), "fx": (1, (1, 0)), "fy": (2, (0, 1)), "fxy": (3, (1, 1))},
}
# Basic IDO pieces: name -> (axis, m, value moment, slope moment)
_IDO_PIECES = {
    1: {"fxx": (0, 2, "f", "fx"), "fxxx": (0, 3, "f", "fx")},
    2: {"fxx": (0, 2, "f", "fx"), "fyy": (1, 2, "f", "fy"),
        "fxxx": (0, 3, "f", "fx"), "fyyy": (1, 3, "f", "fy"),
        "fxyy": (1, 2, "fx", "fxy"), "fxxy": (0, 2, "fy", "fxy"),
        "fxxxy": (0, 3, "fy", "fxy"), "fxyyy": (1, 3, "fx", "fxy")},
}
# Targets: name -> pieces summed
IDO_TARGETS = {
    1: {"fxx": ("fxx",), "fxxx": ("fxxx",), "lap": ("fxx",), "lap_x": ("fxxx",)},
    2: {"fxx": ("fxx",), "fyy": ("fyy",), "fxxx": ("fxxx",), "fyyy": ("fyyy",),
        "fxyy": ("fxyy",), "fxxy": ("fxxy",), "fxxxy": ("fxxxy",), "fxyyy": ("fxyyy",),
        "lap": ("fxx", "fyy"), "lap_x": ("fxxx", "fxyy"), "lap_y": ("fxxy", "fyyy"),
        "lap_xy": ("fxxxy", "fxyyy")},
}


def ido_operators(n: int, dim: int, targets: Iterable[str], closure: str = "mirror",
                  parity: Mapping | None = None, lo: float = 0.0, hi: float = 1.0) -> Operator:
    """IDO operators on the cell-centred lattice (paper eqs 17-20; Aoki 1997 in 2-D).

    The moments are prognostic: in 1-D ``u = [f_0..f_{n-1}, fx_0..fx_{n-1}]`` (length
    ``2n``); in 2-D ``u = [f, f_x, f_y, f_xy]`` (length ``4N``, each block C-ordered).
    From the quintic Hermite interpolant through ``i-1, i, i+1`` (values and slopes):

    * eq (19): ``f_xx,i = 2 (f_{i+1} - 2 f_i + f_{i-1}) / dx^2
      - (f_x,{i+1} - f_x,{i-1}) / (2 dx)``  (the derivation gives ``2 dx``, not ``dx``),
    * eq (20): ``f_xxx,i = (15/2)(f_{i+1} - f_{i-1}) / dx^3
      - (3/2)(f_x,{i+1} + 8 f_x,i + f_x,{i-1}) / dx^2``,

    both ``O(dx^4)`` and exact on polynomials of degree <= 5. The same 1-D formulas act
    on other (value, slope) moment pairs in 2-D:

    ========  =====  ======================  ==========
    target    axis   pair (value, slope)     formula
    ========  =====  ======================  ==========
    fxx       x      (f, f_x)                eq 19
    fyy       y      (f, f_y)                eq 19
    fxxx      x      (f, f_x)                eq 20
    fyyy      y      (f, f_y)                eq 20
    fxyy      y      (f_x, f_xy)             eq 19
    fxxy      x      (f_y, f_xy)             eq 19
    fxxxy     x      (f_y, f_xy)             eq 20
    fxyyy     y      (f_x, f_xy)             eq 20
    ========  =====  ======================  ==========

    and ``lap = fxx + fyy``, ``lap_x = fxxx + fxyy``, ``lap_y = fxxy + fyyy``,
    ``lap_xy = fxxxy + fxyyy`` (in 1-D ``lap = fxx``, ``lap_x = fxxx``).

    Closures:

    * ``"mirror"``: ghost moments at ``-1`` and ``n`` folded by the wall rules. A moment
      with an odd number of derivatives along the wall normal has the flipped rule
      (``"even" <-> ("odd", 0)``), any differentiated moment has wall value 0 (see the
      module docstring). Needs a rule for every wall.
    * ``"one-sided"``: at the first (last) node of each line the quintic Hermite
      interpolant over nodes ``0, 1, 2`` (``n-3, n-2, n-1``) with values and slopes,
      solved from the local 6x6 system; ``c`` is zero. These end stencils are exact on
      degree <= 5, so they are ``O(dx^4)`` for second derivatives but only ``O(dx^3)``
      for third derivatives (fxxx, fyyy, fxxxy, fxyyy and the lap_* that contain them).

    Parameters
    ----------
    n : int
        Nodes per axis (``>= 3`` for the one-sided closure).
    dim : {1, 2}
        Space dimension.
    targets : iterable of str
        See the table above.
    closure : {"mirror", "one-sided"}
    parity : mapping, optional
        ``{wall: "even" | ("odd", g)}`` for ``f`` on all walls; required for "mirror".
    lo, hi : float
        Box ``[lo, hi]^dim``.

    Returns
    -------
    Operator
        method ``"ido"`` with ``m = 2`` (1-D) or 4 (2-D) moments; ``A, c = op[target]``,
        ``A`` CSR of shape ``(N, m N)``, ``c`` of shape ``(N,)``; the derivative is
        ``A @ u + c`` (``op.apply(target, u.reshape(m, N))``).
    """
    if dim not in (1, 2):
        raise ValueError(f"dim must be 1 or 2 for IDO, got {dim!r}")
    if closure not in IDO_CLOSURES:
        raise ValueError(f"unknown closure {closure!r}; allowed are {IDO_CLOSURES}")
    n = _check_int("n", n, 3 if closure == "one-sided" else 1)
    L = _check_box(lo, hi)
    dx = L / n
    targets = _as_targets(targets)
    for t in targets:
        if t not in IDO_TARGETS[dim]:
            raise ValueError(f"unknown IDO target {t!r} for dim={dim}; allowed are "
                             f"{tuple(IDO_TARGETS[dim])}")
    rules = _check_parity(parity, dim, required=(closure == "mirror"))
    moments = _IDO_MOMENTS[dim]
    nmom = len(moments)
    N = n ** dim
    cache: dict = {}

    def piece(name):
        if name in cache:
            return cache[name]
        axis, m, val, slope = _IDO_PIECES[dim][name]
        vblock, vcounts = moments[val]
        sblock, _ = moments[slope]
        if closure == "mirror":
            q_norm, q_tot = vcounts[axis], sum(vcounts)
            r = tuple(_derived_rule(rules[WALLS[2 * axis + s]], q_norm, q_tot)
                      for s in (0, 1))
        else:
            r = None
        Af, Ag, c1 = _ido_1d(n, m, closure, r, dx)
        Kf, c = _embed(Af, c1, axis, dim, n)
        Kg, _ = _embed(Ag, np.zeros(n), axis, dim, n)
        blocks = [None] * nmom
        blocks[vblock] = Kf
        blocks[sblock] = Kg
        blocks = [b if b is not None else sp.csr_matrix((N, N)) for b in blocks]
        cache[name] = (sp.hstack(blocks, format="csr"), c)
        return cache[name]

    out = {}
    for t in targets:
        out[t] = _summed((piece(p) for p in IDO_TARGETS[dim][t]), (N, nmom * N))
    return _operator("ido", dim, nmom, out)
