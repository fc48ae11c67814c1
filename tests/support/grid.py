"""Helpers of the regular-grid tests (mmsph_core.grid): monomials and their derivatives, masks of
interior and wall-adjacent nodes, wall rules, and the field ``1 − y + cos πx sin πy`` with its
derivatives (mirror closures with valued walls)."""
from __future__ import annotations

import itertools
from math import factorial

import numpy as np

from mmsph_core.grid import WALLS


AX = "xyz"


def multi_indices(dim, max_degree):
    """All exponent tuples of total degree <= max_degree."""
    return [e for e in itertools.product(range(max_degree + 1), repeat=dim)
            if sum(e) <= max_degree]


def monomial_derivative(expo, deriv, pts, centre):
    """d^deriv of prod (x_k - centre)^expo_k evaluated at pts."""
    out = np.ones(len(pts))
    for k, (e, d) in enumerate(zip(expo, deriv)):
        if d > e:
            return np.zeros(len(pts))
        out = out * (factorial(e) // factorial(e - d)) * (pts[:, k] - centre) ** (e - d)
    return out


def target_index(t, dim):
    return tuple(t[1:].count(AX[k]) for k in range(dim))


def rel_l2_of_error(err, exact):
    return np.sqrt(np.sum(err ** 2) / np.sum(exact ** 2))


def interior_mask(n, dim, width):
    """Nodes at least `width` nodes away from every wall."""
    i = np.arange(n)
    ok1 = (i >= width) & (i <= n - 1 - width)
    grids = np.meshgrid(*([ok1] * dim), indexing="ij")
    return np.logical_and.reduce([g.ravel() for g in grids])


def wall_adjacent_mask(n, dim):
    return ~interior_mask(n, dim, 1)


ALL_EVEN = {w: "even" for w in WALLS[:4]}


# --------------------------------------------------------------------------------------
# Mirror closure with a symmetric test function, including the wall nodes
# --------------------------------------------------------------------------------------
PARITY_MIX = {"x-": "even", "x+": "even", "y-": ("odd", 1.0), "y+": ("odd", 0.0)}


def mix_field(p):
    """f = 1 - y + cos(pi x) sin(pi y) and its derivatives."""
    x, y = p.T
    pi = np.pi
    C, S, Cy, Sy = np.cos(pi * x), np.sin(pi * x), np.cos(pi * y), np.sin(pi * y)
    d = {
        "f": 1 - y + C * Sy, "fx": -pi * S * Sy, "fy": -1 + pi * C * Cy,
        "fxy": -pi ** 2 * S * Cy,
        "fxx": -pi ** 2 * C * Sy, "fyy": -pi ** 2 * C * Sy,
        "fxxx": pi ** 3 * S * Sy, "fyyy": -pi ** 3 * C * Cy,
        "fxyy": pi ** 3 * S * Sy, "fxxy": -pi ** 3 * C * Cy,
        "fxxxy": pi ** 4 * S * Cy, "fxyyy": pi ** 4 * S * Cy,
    }
    d["lap"] = d["fxx"] + d["fyy"]
    d["lap_x"] = d["fxxx"] + d["fxyy"]
    d["lap_y"] = d["fxxy"] + d["fyyy"]
    d["lap_xy"] = d["fxxxy"] + d["fxyyy"]
    return d
