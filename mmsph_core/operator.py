"""The one operator type of mmx: what every builder returns, and a small algebra on it.

Every method of the paper's Table 1 (and classic SPH) ends as sparse linear algebra: a
target derivative ``t`` at the targets is an affine function of the stacked moments
``m = [m_0 (N values), m_1 (N values), ...]`` (``m_0 = f``; for multi-moment data
``m_1 = f_x``, ``m_2 = f_y``, ...; for 2-D IDO also ``m_3 = f_xy``)::

    t = A_t @ m.ravel() + c_t

``c_t`` is zero except where mirror images across Dirichlet walls add the wall values
(docs/method.md, section 6). :class:`Operator` holds ``A_t, c_t`` for every fitted target
with the diagnostics of the fit; :meth:`Operator.apply` evaluates a target from data of
the right shape and refuses any other shape. :class:`Affine` is one such map, with the
algebra the time-dependent problems need (``L − diag(u) F_x``, stacked multi-moment
blocks, scalar multiples), so that nobody assembles sparse blocks by hand.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable

import numpy as np
import scipy.sparse as sp

__all__ = ["FitError", "FitDiagnostics", "Operator", "Affine"]


class FitError(ValueError):
    """An operator that cannot be built trustworthily: a least-squares system that is rank
    deficient or ill conditioned beyond the fallback, an SPH particle without neighbours."""


@dataclass
class FitDiagnostics:
    """Per-target diagnostics of a fit.

    Attributes
    ----------
    n_neighbors : (n,) int — neighbours with positive weight (images included)
    cond : (n,) float — 2-norm condition number of the scaled weighted design matrix
    radius : (n,) float — support radius finally used
    radius_factor : (n,) float — final radius / requested radius (1 where not enlarged)
    n_unknowns : int — unknowns per target
    """

    n_neighbors: np.ndarray
    cond: np.ndarray
    radius: np.ndarray
    radius_factor: np.ndarray
    n_unknowns: int

    @property
    def enlarged(self) -> np.ndarray:
        return self.radius_factor > 1.0

    def __repr__(self) -> str:
        if not len(self.n_neighbors):
            return f"FitDiagnostics(0 targets, {self.n_unknowns} unknowns)"
        return (f"FitDiagnostics({len(self.n_neighbors)} targets, {self.n_unknowns} unknowns, neighbours "
                f"{self.min_neighbors}-{int(np.nanmax(self.n_neighbors))}, max cond {self.max_cond:.3g}, "
                f"{self.n_fallback} enlarged)")

    @property
    def n_fallback(self) -> int:
        return int(np.count_nonzero(self.enlarged))

    @property
    def min_neighbors(self) -> int:
        return int(self.n_neighbors.min()) if len(self.n_neighbors) else 0

    @property
    def max_cond(self) -> float:
        return float(self.cond.max()) if len(self.cond) else float("nan")


@dataclass(frozen=True)
class Affine:
    """An affine map ``y ↦ A @ y + c`` of stacked moments (``A`` sparse, ``c`` dense).

    The algebra: ``a + b``, ``a − b``, ``−a``, ``s * a`` (scalar), ``a.scaled(u)`` =
    ``diag(u) · a`` (a field times an operator, row by row), ``a @ b`` (composition:
    ``A_a A_b y + A_a c_b + c_a``), :meth:`vstack` (the rows of several maps on one
    input, e.g. the multi-moment block), :meth:`identity` and :meth:`select` (a moment of
    the stacked input), :meth:`linear` (the same map without its constant, e.g. for a
    spectrum). Shapes are checked; a mismatch raises ``ValueError`` naming both shapes.
    """

    A: sp.csr_matrix
    c: np.ndarray

    def __post_init__(self):
        A = sp.csr_matrix(self.A)
        if not A.has_canonical_format:  # stacked and summed blocks: one entry per position, sorted
            A = A.copy()
            A.sum_duplicates()
        c = np.asarray(self.c, dtype=float)
        if c.shape != (A.shape[0],):
            raise ValueError(f"offset of shape {c.shape} does not match a matrix with {A.shape[0]} rows")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "c", c)

    @property
    def shape(self) -> tuple[int, int]:
        return self.A.shape

    # ---------------------------------------------------------------- constructors
    @classmethod
    def identity(cls, n: int) -> "Affine":
        return cls(sp.identity(n, format="csr"), np.zeros(n))

    @classmethod
    def select(cls, moment: int, n_moments: int, n: int) -> "Affine":
        """Moment ``moment`` of ``n_moments`` stacked blocks of ``n`` values."""
        if not 0 <= moment < n_moments:
            raise ValueError(f"moment {moment} does not exist among {n_moments}")
        A = sp.hstack([sp.identity(n, format="csr") if k == moment else sp.csr_matrix((n, n))
                       for k in range(n_moments)], format="csr")
        return cls(A, np.zeros(n))

    @classmethod
    def zeros(cls, rows: int, cols: int) -> "Affine":
        return cls(sp.csr_matrix((rows, cols)), np.zeros(rows))

    @classmethod
    def vstack(cls, maps: Iterable["Affine"]) -> "Affine":
        """One map whose rows are those of ``maps`` in order (all on the same input)."""
        maps = list(maps)
        if not maps:
            raise ValueError("vstack needs at least one map")
        cols = {m.shape[1] for m in maps}
        if len(cols) != 1:
            raise ValueError(f"cannot stack maps on inputs of different sizes {sorted(cols)}")
        return cls(sp.vstack([m.A for m in maps], format="csr"), np.concatenate([m.c for m in maps]))

    # ---------------------------------------------------------------- algebra
    def _check(self, other: "Affine", what: str) -> None:
        if not isinstance(other, Affine):
            raise TypeError(f"cannot {what} an Affine and a {type(other).__name__}")
        if other.shape != self.shape:
            raise ValueError(f"cannot {what} maps of shapes {self.shape} and {other.shape}")

    def __add__(self, other: "Affine") -> "Affine":
        self._check(other, "add")
        return Affine(self.A + other.A, self.c + other.c)

    def __sub__(self, other: "Affine") -> "Affine":
        self._check(other, "subtract")
        return Affine(self.A - other.A, self.c - other.c)

    def __neg__(self) -> "Affine":
        return Affine(-self.A, -self.c)

    def __mul__(self, s: float) -> "Affine":
        if not np.isscalar(s):
            raise TypeError("an Affine is multiplied by a scalar only; use .scaled(field) for a field")
        return Affine(self.A * float(s), self.c * float(s))

    __rmul__ = __mul__

    def scaled(self, field: np.ndarray) -> "Affine":
        """``diag(field) · self``: every output row multiplied by the field's value there."""
        u = np.asarray(field, dtype=float)
        if u.shape != (self.shape[0],):
            raise ValueError(f"field of shape {u.shape} cannot scale a map with {self.shape[0]} rows")
        return Affine(sp.diags(u) @ self.A, u * self.c)

    def __matmul__(self, other: "Affine") -> "Affine":
        if not isinstance(other, Affine):
            return NotImplemented
        if self.shape[1] != other.shape[0]:
            raise ValueError(f"cannot compose a map on {self.shape[1]} values with one giving {other.shape[0]}")
        return Affine(self.A @ other.A, self.A @ other.c + self.c)

    def linear(self) -> "Affine":
        """The same map without its constant part (``c = 0``)."""
        return Affine(self.A, np.zeros(self.shape[0]))

    # ---------------------------------------------------------------- as a pair
    def __iter__(self):
        """``A, c = term``: a map unpacks into its matrix and its constant."""
        return iter((self.A, self.c))

    def __getitem__(self, k: int):
        """``term[0]`` is ``A``, ``term[1]`` is ``c`` (the pair the grid builders used to return)."""
        return (self.A, self.c)[k]

    def __call__(self, y: np.ndarray) -> np.ndarray:
        y = np.asarray(y, dtype=float)
        if y.shape != (self.shape[1],):
            raise ValueError(f"this map takes {self.shape[1]} values, got an array of shape {y.shape}")
        return self.A @ y + self.c


@dataclass
class Operator:
    """Fitted derivative operators of one method on one set of points.

    ``apply(t, moments) = matrices[t] @ moments.ravel() + offsets[t]``.

    Attributes
    ----------
    method : str — the method's registered name (``lsq``, ``mado``, ``sph``, ``fd``, ``ido``, ...)
    dim : int
    n_moments : int — 1 for value data, 1 + d for value+gradient, 4 for 2-D IDO
    matrices : dict[str, scipy.sparse.csr_matrix], each (n_targets, n_moments · n_sources),
        columns ordered moment-major: ``[f_0..f_N−1, f_x,0.., f_y,0..]``
    offsets : dict[str, ndarray] — constant part from Dirichlet mirror images (zeros otherwise)
    diagnostics : FitDiagnostics or None
    timings : dict[str, float] — seconds spent per stage (``neighbors``, ``weights``)
    """

    method: str
    dim: int
    n_moments: int
    matrices: dict
    offsets: dict
    diagnostics: FitDiagnostics | None = None
    timings: dict = field(default_factory=dict)

    @property
    def targets(self) -> tuple[str, ...]:
        return tuple(self.matrices)

    def __repr__(self) -> str:
        shape = next(iter(self.matrices.values())).shape if self.matrices else (0, 0)
        return (f"Operator({self.method!r}, {self.dim}-D, {self.n_moments} moment{'s' if self.n_moments != 1 else ''},"
                f" targets {list(self.matrices)}, matrices {shape[0]} x {shape[1]}, {self.diagnostics!r})")

    @property
    def n_sources(self) -> int:
        """Points whose moments the operators take."""
        first = next(iter(self.matrices.values()))
        return first.shape[1] // self.n_moments

    def _matrix(self, target: str):
        try:
            return self.matrices[target]
        except KeyError:
            raise KeyError(f"target {target!r} was not fitted; fitted: {list(self.matrices)}") from None

    def moments_shape(self) -> tuple[int, ...]:
        """The shape :meth:`apply` takes: ``(n_moments, N)``, or ``(N,)`` for one moment."""
        n = self.n_sources
        return (n,) if self.n_moments == 1 else (self.n_moments, n)

    def apply(self, target: str, moments: np.ndarray) -> np.ndarray:
        """Evaluate ``target`` from the moments at the sources.

        ``moments`` has shape ``(n_moments, N)`` (rows ``f, f_x, f_y, ...``), or ``(N,)``
        (also ``(1, N)``) when the method takes values only. Any other shape — the
        transposed ``(N, n_moments)`` of multi-moment data, say — raises ``ValueError``
        naming the shape expected; so do non-finite values.
        """
        A = self._matrix(target)
        m = np.asarray(moments, dtype=float)
        n = self.n_sources
        ok = m.shape == (self.n_moments, n) or (self.n_moments == 1 and m.shape == (n,))
        if not ok:
            want = f"({self.n_moments}, {n})" + (f" or ({n},)" if self.n_moments == 1 else "")
            hint = ""
            if m.shape == (n, self.n_moments) and self.n_moments > 1:
                hint = " (transposed: pass the moments as rows, e.g. np.array([f, fx, fy]))"
            raise ValueError(f"{self.method} operator {target!r} takes moments of shape {want}: "
                             f"{self.n_moments} moment(s) at {n} points; got shape {m.shape}{hint}")
        flat = m.ravel()
        if not np.all(np.isfinite(flat)):
            bad = int(np.flatnonzero(~np.isfinite(flat))[0])
            raise ValueError(f"non-finite input to {target!r}: moment {bad // n}, point {bad % n} is {flat[bad]}")
        return A @ flat + self.offsets[target]

    # ---------------------------------------------------------------- as a mapping
    def __getitem__(self, target: str) -> Affine:
        """``op[t]`` is :meth:`term`: ``A, c = op["lap"]``."""
        return self.term(target)

    def __contains__(self, target) -> bool:
        return target in self.matrices

    def __iter__(self):
        return iter(self.matrices)

    def __len__(self) -> int:
        return len(self.matrices)

    def keys(self):
        return self.matrices.keys()

    def items(self):
        """``(target, Affine)`` pairs, in the order the targets were requested."""
        return ((t, self.term(t)) for t in self.matrices)

    # ---------------------------------------------------------------- algebra
    def term(self, target: str) -> Affine:
        """Target ``target`` as an :class:`Affine` map of the stacked moments."""
        return Affine(self._matrix(target), self.offsets[target])

    def block(self, targets: Iterable[str]) -> Affine:
        """Several targets stacked (e.g. ``["lap", "lap_x", "lap_y"]``: the multi-moment
        diffusion block acting on ``(f, f_x, f_y)``)."""
        return Affine.vstack([self.term(t) for t in targets])

    def moment(self, k: int) -> Affine:
        """Moment ``k`` of the stacked input as a map (``Affine.select``)."""
        return Affine.select(k, self.n_moments, self.n_sources)
