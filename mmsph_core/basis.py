"""Taylor basis: multi-indices, scaled monomial rows for value and gradient samples.

A Taylor polynomial of order ``p`` about a point ``x_i`` in ``d`` dimensions is

    f(x_i + Δ) ≈ Σ_{|α| ≤ p} D^α f(x_i) Δ^α / α!,                        (paper eq 7)

with multi-indices ``α = (α_1..α_d)``, ``|α| = Σ α_k``, ``Δ^α = Π Δ_k^{α_k}`` and
``α! = Π α_k!``. The least-squares operators work with offsets scaled by the support
radius, ``s = Δ / re``, so every monomial is O(1); the unknowns are then
``u_α = re^{|α|} D^α f`` and the scaling is undone when the stencil is formed.
"""
from __future__ import annotations

import itertools
import re as _re
from functools import lru_cache

import numpy as np

__all__ = [
    "AXES",
    "multi_indices",
    "n_monomials",
    "parse_target",
    "target_names",
    "power_table",
    "value_rows",
    "gradient_rows",
    "monomial_recurrence",
    "monomial_table",
]

AXES = "xyz"


@lru_cache(maxsize=None)
def _multi_indices(dim: int, order: int, min_order: int) -> tuple[tuple[int, ...], ...]:
    out = []
    for total in range(min_order, order + 1):
        # lexicographically descending in axis 0 first: x^k, x^{k-1} y, ...
        degree = [a for a in itertools.product(range(total, -1, -1), repeat=dim) if sum(a) == total]
        out.extend(degree)
    return tuple(out)


def multi_indices(dim: int, order: int, min_order: int = 1) -> np.ndarray:
    """All multi-indices α with ``min_order ≤ |α| ≤ order`` in ``dim`` dimensions.

    Ordered by total degree, then lexicographically descending (x before y before z).
    For ``dim = 2, order = 5, min_order = 1`` there are 20 (the LSQ unknowns of eq 13);
    with ``min_order = 2`` there are 18 (the multi-moment unknowns, eqs 25-33).

    Returns
    -------
    ndarray of int, shape (M, dim)
    """
    if dim not in (1, 2, 3):
        raise ValueError(f"dim must be 1, 2 or 3, got {dim}")
    if order < 0 or min_order < 0:
        raise ValueError(f"orders must be >= 0, got order={order}, min_order={min_order}")
    idx = _multi_indices(int(dim), int(order), int(min_order))
    return np.array(idx, dtype=int).reshape(len(idx), dim)


def n_monomials(dim: int, order: int, min_order: int = 1) -> int:
    """Number of multi-indices with ``min_order ≤ |α| ≤ order``: C(order+d, d) − C(min_order−1+d, d)."""
    return len(_multi_indices(int(dim), int(order), int(min_order)))


_DERIV = _re.compile(r"^f([xyz]*)$")


def parse_target(name: str, dim: int) -> dict[tuple[int, ...], float]:
    """Translate a target name into a linear combination of derivatives ``{α: coefficient}``.

    Grammar: ``"f"`` followed by axis letters (``"f"``, ``"fx"``, ``"fxx"``, ``"fxy"``,
    ``"fyyy"``, ...); ``"lap"`` = Σ_k ∂²/∂x_k²; ``"lap_x"`` (``_y``, ``_z``) = ∂/∂x_k of
    the Laplacian; ``"lap_xy"`` = ∂²/∂x∂y of the Laplacian.
    """
    if not isinstance(name, str):
        raise ValueError(f"target must be a string, got {name!r}")
    axes = AXES[:dim]

    def unit(counts: list[int]) -> tuple[int, ...]:
        return tuple(counts)

    m = _DERIV.match(name)
    if m:
        letters = m.group(1)
        if any(c not in axes for c in letters):
            raise ValueError(f"target {name!r} uses an axis that does not exist in {dim}-D (axes: {axes})")
        counts = [letters.count(a) for a in axes]
        return {unit(counts): 1.0}
    if name == "lap" or name.startswith("lap_"):
        extra = name[4:] if name.startswith("lap_") else ""
        if name.startswith("lap_") and (not extra or any(c not in axes for c in extra)):
            raise ValueError(f"unknown target {name!r}: after 'lap_' give axis letters from {axes!r}")
        out: dict[tuple[int, ...], float] = {}
        for k in range(dim):
            counts = [extra.count(a) for a in axes]
            counts[k] += 2
            key = unit(counts)
            out[key] = out.get(key, 0.0) + 1.0
        return out
    raise ValueError(
        f"unknown target {name!r}: use 'f' plus axis letters (e.g. 'fx', 'fxx', 'fxy'), 'lap', or 'lap_<axes>'"
    )


def target_names(dim: int, order: int) -> list[str]:
    """Names of every single derivative of order 1..order (e.g. ``fx, fy, fxx, fxy, ...``)."""
    out = []
    for a in multi_indices(dim, order, 1):
        out.append("f" + "".join(AXES[k] * int(a[k]) for k in range(dim)))
    return out


def power_table(s: np.ndarray, order: int) -> np.ndarray:
    """``s_k^j / j!`` for j = 0..order: shape ``s.shape + (order + 1,)``."""
    s = np.asarray(s, dtype=float)
    out = np.empty(s.shape + (order + 1,))
    out[..., 0] = 1.0
    for j in range(1, order + 1):
        out[..., j] = out[..., j - 1] * s / j
    return out


def value_rows(s: np.ndarray, alphas: np.ndarray, powers: np.ndarray | None = None) -> np.ndarray:
    """Monomial rows of value samples, ``s^α / α!`` (eq 13 with scaled offsets).

    Parameters
    ----------
    s : (..., d) scaled offsets
    alphas : (M, d) multi-indices
    powers : optional precomputed :func:`power_table` of ``s``

    Returns
    -------
    (..., M)
    """
    alphas = np.asarray(alphas)
    if powers is None:
        powers = power_table(s, int(alphas.max(initial=0)))
    d = alphas.shape[1]
    out = powers[..., 0, alphas[:, 0]]
    for k in range(1, d):
        out = out * powers[..., k, alphas[:, k]]
    return out


def gradient_rows(s: np.ndarray, alphas: np.ndarray, axis: int,
                  powers: np.ndarray | None = None) -> np.ndarray:
    """Rows of gradient samples, ``∂/∂s_k (s^α / α!) = s^{α−e_k} / (α−e_k)!`` (eqs 22-23, 26-28).

    Zero where ``α_k = 0``. These are exactly the derivatives of :func:`value_rows`.
    """
    alphas = np.asarray(alphas)
    if powers is None:
        powers = power_table(s, int(alphas.max(initial=0)))
    d = alphas.shape[1]
    out = None
    for k in range(d):
        a = alphas[:, k]
        if k == axis:
            term = np.where(a > 0, powers[..., k, np.maximum(a - 1, 0)], 0.0)
        else:
            term = powers[..., k, a]
        out = term if out is None else out * term
    return out


@lru_cache(maxsize=None)
def _recurrence(dim: int, order: int):
    full = _multi_indices(dim, order, 0)
    index = {a: r for r, a in enumerate(full)}
    parent = np.zeros(len(full), dtype=np.intp)
    axis = np.zeros(len(full), dtype=np.intp)
    power = np.zeros(len(full), dtype=np.intp)
    for r, a in enumerate(full):
        if r == 0:
            continue
        k = next(i for i, ai in enumerate(a) if ai > 0)  # lowest axis with a positive power
        b = list(a)
        b[k] -= 1
        parent[r], axis[r], power[r] = index[tuple(b)], k, a[k]
    for arr in (parent, axis, power):
        arr.setflags(write=False)
    return parent, axis, power


def monomial_recurrence(dim: int, order: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """How each scaled monomial ``s^α/α!`` of degree ≥ 1 follows from one of lower degree.

    For the full list ``multi_indices(dim, order, 0)`` returns ``(parent, axis, power)``:
    ``s^α/α! = s^β/β! · s_k / α_k`` with ``β = α − e_k`` at index ``parent[r]``,
    ``k = axis[r]`` and ``α_k = power[r]`` (entry 0, the constant, has no parent).
    """
    return _recurrence(int(dim), int(order))


def monomial_table(coords, order: int, lead=None, out: np.ndarray | None = None) -> np.ndarray:
    """All scaled monomials ``lead · s^α/α!`` with ``0 ≤ |α| ≤ order``, by incremental products.

    Parameters
    ----------
    coords : sequence of d arrays of one shape X (the components ``s_k``)
    order : highest total degree
    lead : optional array of shape X multiplying every monomial (default 1)
    out : optional array of shape ``X[:-1] + (M, X[-1])`` to write into

    Returns
    -------
    ndarray of shape ``X[:-1] + (M, X[-1])`` with ``M = n_monomials(d, order, 0)``: the
    monomial axis is second to last (the layout the least-squares design matrices use),
    ordered as :func:`multi_indices`.
    """
    coords = [np.asarray(c, dtype=float) for c in coords]
    d = len(coords)
    shape = coords[0].shape
    parent, axis, power = monomial_recurrence(d, order)
    M = len(parent)
    if out is None:
        out = np.empty(shape[:-1] + (M, shape[-1]))
    if lead is None:
        out[..., 0, :] = 1.0
    else:
        out[..., 0, :] = lead
    # s_k / j for every axis and power, computed once
    scaled = {}
    for r in range(1, M):
        key = (int(axis[r]), int(power[r]))
        if key not in scaled:
            scaled[key] = coords[key[0]] if key[1] == 1 else coords[key[0]] * (1.0 / key[1])
        np.multiply(out[..., parent[r], :], scaled[key], out=out[..., r, :])
    return out
