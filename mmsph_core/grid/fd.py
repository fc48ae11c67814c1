"""Finite differences on the cell-centred lattice (eqs 4-6): Fornberg weights, central
stencils of order 2 or 4, one-sided closures of the same order at the walls or mirror
ghost nodes (conventions of :mod:`mmsph_core.grid`)."""
from __future__ import annotations

from typing import Iterable, Mapping

import numpy as np
import scipy.sparse as sp

from ..operator import Operator
from ..walls import WALLS
from .common import (_Assembler, _as_targets, _check_box, _check_int, _check_parity, _derived_rule, _embed, _operator, _summed,
                     _parse_fd_target)

FD_CLOSURES = ("one-sided", "mirror")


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
        out[t] = _summed((build(mi) for mi in mis), (N, N))
    return _operator("fd", dim, 1, out)
