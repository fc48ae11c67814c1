"""Regular-grid derivative operators: finite differences and IDO (paper Table 1, column A).

Conventions (shared with :mod:`mmsph_core.points`):

* Box ``[lo, hi]^d``, cell-centred lattice of ``n`` nodes per axis,
  ``x_i = lo + (i + 1/2) dx`` with ``dx = (hi - lo) / n``; the walls sit half a spacing
  outside the outer nodes, so the mirror image of node ``i`` across the lower wall is the
  ghost node ``-1 - i`` and across the upper wall the ghost node ``2n - 1 - i``.
* Node ordering is C-order with axis 0 slowest (as :func:`mmsph_core.points.lattice`).
* Targets are strings ``"f"`` followed by axis letters ``x, y, z`` (axis 0, 1, 2), e.g.
  ``"fx"``, ``"fxx"``, ``"fxy"``, ``"fxyy"``; ``"lap"`` is the sum of the second
  derivatives; for IDO also ``"lap_x"``, ``"lap_y"``, ``"lap_xy"`` (derivatives of the
  Laplacian).
* Wall parity (mirror closure): a mapping ``{wall: rule}`` with walls ``"x-", "x+",
  "y-", "y+", "z-", "z+"`` and rule ``"even"`` (ghost value = value, i.e. ``df/dn = 0``)
  or ``("odd", g)`` (ghost value = ``2 g - f``, i.e. Dirichlet ``f = g`` on the wall).
* Every operator is affine, ``result = A @ f + c``: the builders return an
  :class:`~mmsph_core.operator.Operator` (as every builder of the core does); ``op[t]`` is an
  :class:`~mmsph_core.operator.Affine` that unpacks as ``A, c = op[t]``, with a CSR matrix
  ``A`` and a dense vector ``c`` (zeros for the one-sided closure).

Parity of derivatives (used for mixed derivatives and for the IDO derivative moments):
if ``f`` has rule ``r`` on a wall normal to axis ``k``, then a derivative of ``f`` taken
``q`` times along ``k`` (and any number of times along the wall) has, about that wall,

* ``q`` even: the same type as ``r`` with ``g`` replaced by 0 (``"even"`` stays ``"even"``),
* ``q`` odd: the flipped type, ``"even" -> ("odd", 0)`` and ``("odd", g) -> "even"``,

which follows from differentiating ``f(2w - x) = f(x)`` resp. ``= 2g - f(x)``. The wall
values ``g`` are constants per wall. Where two Dirichlet walls meet with different ``g``
the corner ghost is ambiguous; mixed FD derivatives apply the 1-D operators in increasing
axis order, so the ghost across the second axis uses the rule derived for the first
derivative (``g`` -> 0).
"""
from __future__ import annotations

from math import factorial
from typing import Iterable, Mapping

import numpy as np
import scipy.sparse as sp

from .walls import WALLS, Parity
from .operator import Operator

__all__ = ["fd_weights", "fd_operators", "ido_operators", "IDO_TARGETS", "WALLS", "AXES",
           "FD_CLOSURES", "IDO_CLOSURES"]

AXES = "xyz"
FD_CLOSURES = ("one-sided", "mirror")
IDO_CLOSURES = ("mirror", "one-sided")


# --------------------------------------------------------------------------------------
# Fornberg weights
# --------------------------------------------------------------------------------------
def _operator(method: str, dim: int, n_moments: int, pairs: dict) -> Operator:
    return Operator(method=method, dim=dim, n_moments=n_moments, matrices={t: A for t, (A, _) in pairs.items()},
                    offsets={t: c for t, (_, c) in pairs.items()})


def fd_weights(x0: float, xs, m: int) -> np.ndarray:
    """Finite-difference weights of the ``m``-th derivative at ``x0`` (Fornberg 1988).

    Returns ``w`` with ``f^(m)(x0) ~= sum_j w_j f(xs_j)``, exact for every polynomial of
    degree ``< len(xs)``. The weights are built by Fornberg's recurrence, which adds the
    nodes one at a time and updates the weights of all derivative orders ``0..m``
    (the Lagrange-polynomial derivatives). With ``xs = x0 + (-1, 0, 1) dx`` and ``m = 1``
    it gives the central difference of paper eq (4), ``(f_{i+1} - f_{i-1}) / (2 dx)``;
    with ``m = 2`` eq (5), ``(f_{i+1} - 2 f_i + f_{i-1}) / dx^2``; five nodes give the
    fourth-order stencils of eq (6).

    Parameters
    ----------
    x0 : float
        Evaluation point.
    xs : array_like, shape (s,)
        Distinct node positions.
    m : int
        Derivative order, ``0 <= m < s``.

    Returns
    -------
    ndarray, shape (s,)
        The weights, in the order of ``xs``.
    """
    xs = np.asarray(xs, dtype=float).ravel()
    s = xs.size
    if int(m) != m or m < 0:
        raise ValueError(f"derivative order m must be an integer >= 0, got {m!r}")
    m = int(m)
    if s <= m:
        raise ValueError(f"need more than m={m} nodes for the m-th derivative, got {s}")
    if np.unique(xs).size != s:
        raise ValueError("nodes xs must be distinct")
    if not np.isfinite(x0) or not np.all(np.isfinite(xs)):
        raise ValueError("x0 and xs must be finite")
    # C[j, k]: weight of node j for the k-th derivative using the nodes seen so far.
    C = np.zeros((s, m + 1))
    C[0, 0] = 1.0
    prod_old = 1.0            # prod_{l<i-1} (x_{i-1} - x_l)
    d_old = xs[0] - x0        # x_{i-1} - x0
    for i in range(1, s):
        top = min(i, m)
        prod_new = 1.0
        d_new = xs[i] - x0
        for j in range(i):
            diff = xs[i] - xs[j]
            prod_new *= diff
            if j == i - 1:
                # weights of the newly added node i
                for k in range(top, 0, -1):
                    C[i, k] = prod_old * (k * C[i - 1, k - 1] - d_old * C[i - 1, k]) / prod_new
                C[i, 0] = -prod_old * d_old * C[i - 1, 0] / prod_new
            # update of the old node j
            for k in range(top, 0, -1):
                C[j, k] = (d_new * C[j, k] - k * C[j, k - 1]) / diff
            C[j, 0] = d_new * C[j, 0] / diff
        prod_old = prod_new
        d_old = d_new
    return C[:, m].copy()


# --------------------------------------------------------------------------------------
# Validation helpers
# --------------------------------------------------------------------------------------
def _check_int(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or int(value) != value or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_box(lo, hi) -> float:
    lo, hi = float(lo), float(hi)
    if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
        raise ValueError(f"need finite lo < hi, got lo={lo}, hi={hi}")
    return hi - lo


def _as_targets(targets) -> list[str]:
    if isinstance(targets, str):
        return [targets]
    out = list(targets)
    if not out:
        raise ValueError("targets must name at least one operator")
    for t in out:
        if not isinstance(t, str):
            raise ValueError(f"targets must be strings, got {t!r}")
    return out


def _check_parity(parity, dim: int, required: bool) -> dict:
    """``{wall: (type, g)}`` for the walls of a ``dim``-box from a :class:`~.walls.Parity`
    or a ``{wall: rule}`` mapping (empty if none is given and none is required); the rules
    are checked by :class:`~.walls.Parity`, the one model of walls of every method."""
    walls = WALLS[: 2 * dim]
    if parity is None:
        if required:
            raise ValueError(f"mirror closure needs parity for every wall {walls}; "
                             f"missing wall {walls[0]!r}")
        return {}
    rules = Parity.of(parity).rules
    for w in rules:
        if w not in walls:
            raise ValueError(f"unknown wall {w!r} for dim={dim}; walls are {walls}")
    if required:
        Parity(rules).require(dim)
    return {w: ("even", 0.0) if r == "even" else r for w, r in rules.items()}


def _derived_rule(rule, q_normal: int, q_total: int):
    """Rule of a derivative of ``f`` (``q_normal`` times across the wall, ``q_total`` in all)."""
    kind, g = rule
    if q_total == 0:
        return rule
    if q_normal % 2 == 1:
        kind = "odd" if kind == "even" else "even"
    return (kind, 0.0)


def _parse_fd_target(t: str, dim: int) -> list[tuple[int, ...]]:
    """Target -> list of derivative multi-indices to be summed."""
    letters = AXES[:dim]
    if t == "lap":
        return [tuple(2 if a == k else 0 for a in range(dim)) for k in range(dim)]
    if len(t) >= 2 and t[0] == "f" and all(ch in letters for ch in t[1:]):
        return [tuple(t[1:].count(letters[a]) for a in range(dim))]
    raise ValueError(f"unknown target {t!r} for dim={dim}: allowed are 'lap' and 'f' "
                     f"followed by one or more of the axis letters {tuple(letters)}")


def _embed(op1: sp.spmatrix, c1: np.ndarray, axis: int, dim: int, n: int):
    """Lift a 1-D operator along ``axis`` to the C-ordered ``n**dim`` lattice."""
    before, after = n ** axis, n ** (dim - axis - 1)
    A = sp.kron(sp.kron(sp.identity(before, format="csr"), op1, format="csr"),
                sp.identity(after, format="csr"), format="csr")
    c = np.kron(np.kron(np.ones(before), c1), np.ones(after))
    return A, c


class _Assembler:
    """Collect COO triplets of a 1-D operator and fold ghost nodes with the wall rules."""

    def __init__(self, n: int, rule_lo, rule_hi):
        self.n = n
        self.rules = (rule_lo, rule_hi)
        self.rows: list[int] = []
        self.cols: list[int] = []
        self.vals: list[float] = []
        self.c = np.zeros(n)

    def add(self, i: int, j: int, w: float):
        n = self.n
        if 0 <= j < n:
            self.rows.append(i); self.cols.append(j); self.vals.append(w)
            return
        if j < 0:
            real, rule = -1 - j, self.rules[0]
        else:
            real, rule = 2 * n - 1 - j, self.rules[1]
        if not 0 <= real < n:
            raise ValueError(f"stencil reaches beyond the mirror image of the grid (n={n})")
        kind, g = rule
        if kind == "even":
            self.rows.append(i); self.cols.append(real); self.vals.append(w)
        else:
            self.rows.append(i); self.cols.append(real); self.vals.append(-w)
            self.c[i] += 2.0 * g * w

    def matrix(self, scale: float = 1.0) -> sp.csr_matrix:
        A = sp.coo_matrix((np.asarray(self.vals) * scale, (self.rows, self.cols)),
                          shape=(self.n, self.n)).tocsr()
        A.sum_duplicates()
        A.eliminate_zeros()
        return A


# --------------------------------------------------------------------------------------
# Finite differences
# --------------------------------------------------------------------------------------
def _fd_widths(m: int, order: int) -> tuple[int, int]:
    """(central width, one-sided width) for the m-th derivative at the given order."""
    central = 2 * ((m + 1) // 2) - 1 + order
    one_sided = order + m
    return central, one_sided


def _fd_1d(n: int, m: int, order: int, closure: str, rules, dx: float):
    central, one_sided = _fd_widths(m, order)
    r = (central - 1) // 2
    offsets = np.arange(-r, r + 1)
    w_c = fd_weights(0.0, offsets, m)
    asm = _Assembler(n, *(rules if rules else (("even", 0.0), ("even", 0.0))))
    for i in range(n):
        if closure == "mirror" or r <= i <= n - 1 - r:
            for k, w in zip(offsets, w_c):
                if w != 0.0:
                    asm.add(i, i + int(k), w)
        else:
            start = min(max(i - (one_sided - 1) // 2, 0), n - one_sided)
            nodes = np.arange(start, start + one_sided)
            for j, w in zip(nodes, fd_weights(float(i), nodes, m)):
                asm.add(i, int(j), w)
    return asm.matrix(1.0 / dx ** m), asm.c / dx ** m


def fd_operators(n: int, dim: int, targets: Iterable[str], order: int = 2,
                 closure: str = "one-sided", parity: Mapping | None = None,
                 lo: float = 0.0, hi: float = 1.0) -> Operator:
    """Finite-difference operators on the cell-centred lattice (paper eqs 4-6).

    Interior stencils are central (Fornberg weights on ``i-r..i+r``):

    * order 2, eq (4)-(5): ``f_x,i = (f_{i+1} - f_{i-1}) / (2 dx)``,
      ``f_xx,i = (f_{i+1} - 2 f_i + f_{i-1}) / dx^2``;
    * order 4, eq (6): ``f_x,i = (-f_{i+2} + 8 f_{i+1} - 8 f_{i-1} + f_{i-2}) / (12 dx)``,
      ``f_xx,i = (-f_{i+2} + 16 f_{i+1} - 30 f_i + 16 f_{i-1} - f_{i-2}) / (12 dx^2)``;
    * an ``m``-th derivative in general uses ``2 ceil(m/2) - 1 + order`` central nodes.

    Mixed derivatives (``"fxy"``, ``"fxyy"``, ...) are products of the 1-D operators,
    ``D_x^a D_y^b = kron(D_x^a, D_y^b)`` in C ordering (axis 0 slowest); ``"lap"`` is
    ``sum_k D_k^2``.

    Closures at the walls:

    * ``"one-sided"``: a node whose central stencil would leave the grid uses
      ``order + m`` consecutive nodes as centred as the grid allows (Fornberg weights at
      the off-centre node). An off-centred ``s``-point stencil for the ``m``-th derivative
      is accurate to ``O(dx^(s-m))``, so ``order + m`` points keep the order: for first
      derivatives that is the same number of points as the central stencil, for second
      derivatives one more (4 for order 2, 6 for order 4). All stencils are then exact
      on polynomials of degree ``<= order + m - 1``. ``c`` is zero.
    * ``"mirror"``: the central stencil everywhere, with ghost nodes folded onto their
      mirror images by the wall rules (``"even"``: ghost = f; ``("odd", g)``: ghost =
      ``2 g - f``, contributing ``2 g w`` to ``c``). Needs a rule for every wall.

    Parameters
    ----------
    n : int
        Nodes per axis.
    dim : {1, 2, 3}
        Space dimension.
    targets : iterable of str
        Operators to build: ``"f" + axis letters`` (any derivative order) or ``"lap"``.
    order : int
        Order of accuracy, an even integer (2 or 4 in the paper).
    closure : {"one-sided", "mirror"}
        Treatment of nodes near the walls.
    parity : mapping, optional
        ``{wall: "even" | ("odd", g)}`` for all walls ``"x-", "x+", ...`` of the box;
        required for ``closure="mirror"``, ignored (but validated) otherwise.
    lo, hi : float
        Box ``[lo, hi]^dim``.

    Returns
    -------
    Operator
        method ``"fd"``, one moment; ``A, c = op[target]`` with ``A`` a CSR matrix of shape
        ``(n**dim, n**dim)`` and ``c`` of shape ``(n**dim,)``; the derivative is
        ``A @ f + c`` (``op.apply(target, f)``).
    """
    if dim not in (1, 2, 3):
        raise ValueError(f"dim must be 1, 2 or 3, got {dim!r}")
    if isinstance(order, bool) or int(order) != order or order < 2 or order % 2:
        raise ValueError(f"order must be a positive even integer (2 or 4), got {order!r}")
    order = int(order)
    if closure not in FD_CLOSURES:
        raise ValueError(f"unknown closure {closure!r}; allowed are {FD_CLOSURES}")
    n = _check_int("n", n, 1)
    L = _check_box(lo, hi)
    dx = L / n
    targets = _as_targets(targets)
    rules = _check_parity(parity, dim, required=(closure == "mirror"))
    parsed = {t: _parse_fd_target(t, dim) for t in targets}

    # Grid-size checks for every 1-D operator needed.
    for t, mis in parsed.items():
        for mi in mis:
            for m in mi:
                if m == 0:
                    continue
                central, one_sided = _fd_widths(m, order)
                need = one_sided if closure == "one-sided" else (central - 1) // 2
                if n < need:
                    raise ValueError(f"n={n} too small for target {t!r} with order={order} "
                                     f"and closure={closure!r}: need n >= {need}")

    N = n ** dim
    cache: dict = {}

    def one_d(axis, m, rule_lo, rule_hi):
        key = (axis, m, rule_lo, rule_hi)
        if key not in cache:
            r = (rule_lo, rule_hi) if closure == "mirror" else None
            cache[key] = _embed(*_fd_1d(n, m, order, closure, r, dx), axis, dim, n)
        return cache[key]

    def build(mi):
        A = sp.identity(N, format="csr")
        c = np.zeros(N)
        done = [0] * dim                      # derivatives taken so far, per axis
        for axis, m in enumerate(mi):
            if m == 0:
                continue
            if closure == "mirror":
                lo_w, hi_w = WALLS[2 * axis], WALLS[2 * axis + 1]
                q_total = sum(done)
                q_norm = done[axis]
                rl = _derived_rule(rules[lo_w], q_norm, q_total)
                rh = _derived_rule(rules[hi_w], q_norm, q_total)
            else:
                rl = rh = ("even", 0.0)
            K, ck = one_d(axis, m, rl, rh)
            A = (K @ A).tocsr()
            c = K @ c + ck
            done[axis] += m
        return A, c

    out = {}
    for t, mis in parsed.items():
        A = sp.csr_matrix((N, N))
        c = np.zeros(N)
        for mi in mis:
            Ai, ci = build(mi)
            A = A + Ai
            c = c + ci
        A = A.tocsr()
        A.eliminate_zeros()
        out[t] = (A, c)
    return _operator("fd", dim, 1, out)


# --------------------------------------------------------------------------------------
# IDO
# --------------------------------------------------------------------------------------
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
        A = sp.csr_matrix((N, nmom * N))
        c = np.zeros(N)
        for p in IDO_TARGETS[dim][t]:
            Ap, cp = piece(p)
            A = A + Ap
            c = c + cp
        A = A.tocsr()
        A.eliminate_zeros()
        out[t] = (A, c)
    return _operator("ido", dim, nmom, out)
