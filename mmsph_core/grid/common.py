"""What the grid builders share: argument checks, the parity rules of derivatives, the
embedding of 1-D operators in d dimensions, and the assembly of sparse affine operators
(the conventions are those of :mod:`mmsph_core.grid`)."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..operator import Operator
from ..walls import WALLS, Parity

AXES = "xyz"


def _operator(method: str, dim: int, n_moments: int, pairs: dict) -> Operator:
    return Operator(method=method, dim=dim, n_moments=n_moments, matrices={t: A for t, (A, _) in pairs.items()},
                    offsets={t: c for t, (_, c) in pairs.items()})


def _summed(pieces, shape: tuple[int, int]) -> tuple[sp.csr_matrix, np.ndarray]:
    """The sum of the affine pieces ``(A_i, c_i)``, in order, as one CSR matrix without
    explicit zeros and one offset."""
    A = sp.csr_matrix(shape)
    c = np.zeros(shape[0])
    for Ai, ci in pieces:
        A = A + Ai
        c = c + ci
    A = A.tocsr()
    A.eliminate_zeros()
    return A, c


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
