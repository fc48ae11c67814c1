"""The grouped arguments of :func:`~mmsph_core.lsq.fit`: frozen, validated on construction.

* :class:`Radius` / :class:`Nearest` — how the neighbours of a target are found (an absolute
  support radius ``re``, or the ``k`` nearest sources); a precomputed
  :class:`~mmsph_core.neighbors.Neighborhood` is accepted by ``fit`` as well.
* :class:`Fallback` — what happens to a target whose system is rank deficient or ill
  conditioned (raise, or enlarge its radius a few times).
* :class:`FitOptions` — how the fit is computed (solver, threads, compiled kernels, chunks);
  none of it changes the operator beyond rounding, except ``solver``.
* :class:`LeastSquaresSettings` — all of a fit's settings in one value: the order, the
  neighbours, the weight, the walls, the fallback, the options, ``only``.

There is no module-level configuration: everything a fit depends on is in its arguments.
"""
from __future__ import annotations

import numbers
from dataclasses import dataclass, replace

import numpy as np

from ..neighbors import Neighborhood, find_neighbors
from ..walls import Mirror

__all__ = ["Radius", "Nearest", "Fallback", "FitOptions", "LeastSquaresSettings", "FALLBACKS", "SOLVERS",
           "whole_number_neighbors"]

FALLBACKS = ("enlarge", "error")
SOLVERS = ("qr", "cholesky")


def _is_int(x) -> bool:
    return isinstance(x, numbers.Integral) and not isinstance(x, bool)


def _is_real(x) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def whole_number_neighbors(k) -> str:
    """Why ``neighbors=k``, a whole number, is refused: it reads as a count but a plain
    number is a radius."""
    return (f"neighbors={k} is a whole number, which could mean {k} neighbours or a support radius of {k}: "
            f"give Nearest({k}) for the {k} nearest neighbours, or Radius({float(k)!r}) (or the float "
            f"{float(k)!r}) for an absolute support radius")


@dataclass(frozen=True, eq=False)
class Radius:
    """Neighbours within the absolute support radius ``re = value``: a positive scalar, or
    one positive value per target (an array of shape ``(n_targets,)``)."""

    value: object

    def __post_init__(self):
        v = self.value
        if _is_real(v):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"Radius(value={v!r}): the support radius must be a finite number > 0")
            return
        try:
            arr = np.asarray(v, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"Radius(value={v!r}): allowed are a number > 0 or a 1-D array of them "
                             f"(one per target)") from None
        if arr.ndim != 1 or arr.size == 0:
            raise ValueError(f"Radius(value=...): an array radius must be 1-D with one value per target, "
                             f"got shape {arr.shape}")
        if not (np.all(np.isfinite(arr)) and np.all(arr > 0)):
            bad = int(np.flatnonzero(~(np.isfinite(arr) & (arr > 0)))[0])
            raise ValueError(f"Radius(value=...): every radius must be finite and > 0; entry {bad} is {arr[bad]}")
        object.__setattr__(self, "value", arr)


@dataclass(frozen=True)
class Nearest:
    """The ``k`` nearest sources of each target (``k`` a whole number ≥ 1); the radius of
    a target is then 1.0001 × its k-th distance (see :func:`~mmsph_core.neighbors.find_neighbors`)."""

    k: int

    def __post_init__(self):
        if not _is_int(self.k) or self.k < 1:
            raise ValueError(f"Nearest(k={self.k!r}): k must be a whole number >= 1")
        object.__setattr__(self, "k", int(self.k))


@dataclass(frozen=True)
class Fallback:
    """Targets with a degenerate or ill-conditioned system (``κ₂ > cond_max``).

    ``policy="error"`` raises :class:`~mmsph_core.operator.FitError`; ``"enlarge"`` grows
    the radius of just those targets by ``grow`` until their system is well conditioned,
    at most ``max_grow`` times, then raises. ``cond_max`` is the largest accepted
    condition number of the scaled weighted design matrix (with ``solver="cholesky"`` the
    limit is ``min(cond_max, 1e7)``)."""

    policy: str = "enlarge"
    cond_max: float = 1e10
    grow: float = 1.25
    max_grow: int = 10

    def __post_init__(self):
        if self.policy not in FALLBACKS:
            raise ValueError(f"Fallback(policy={self.policy!r}): unknown policy; allowed: {FALLBACKS}")
        if not _is_real(self.cond_max) or not self.cond_max > 1:
            raise ValueError(f"Fallback(cond_max={self.cond_max!r}): must be a number > 1")
        if not _is_real(self.grow) or not (np.isfinite(self.grow) and self.grow > 1):
            raise ValueError(f"Fallback(grow={self.grow!r}): the growth factor must be a finite number > 1")
        if not _is_int(self.max_grow) or self.max_grow < 0:
            raise ValueError(f"Fallback(max_grow={self.max_grow!r}): must be a whole number >= 0")


@dataclass(frozen=True)
class FitOptions:
    """How a fit is computed.

    Attributes
    ----------
    solver : ``"qr"`` (Householder QR, default) or ``"cholesky"`` (Jacobi-scaled normal equations)
    workers : threads over chunks; None: :func:`mmsph_core.threads.workers` decides
        (``MMX_WORKERS``, 1 in a Dask worker, else the cores available). The result does not
        depend on it.
    compiled : use the numba kernels; None: when numba is installed and ``MMX_NUMBA`` is not
        ``"0"``; True/False force (True without numba falls back to numpy). Agrees to rounding.
    lanes_max_rows : compiled path for systems of at most this many sample rows (neighbours ×
        samplings): the ``lanes`` kernel, 8 targets side by side, design to stencil in cache
        (0 turns it off). Measured at 102,400 points, p = 5, per 4096 targets, one thread: lsq
        27 rows 23 ms against 33 ms (design + LAPACK QR + post_qr), 45 rows 37 against 43;
        mado 36 rows 24 against 38, 54 rows 34 against 38, but 81 rows 53 against 51 and 135
        rows 86 against 82 (its working set outgrows L1).
    chunk : targets per batched solve (bounds memory); None: about ``chunk_rows`` sample rows
        per chunk, at least two chunks per thread
    chunk_rows : see ``chunk``
    sort_by_count : solve targets in order of their neighbour count, so a chunk pads few
        slots (agrees with the unsorted order to rounding)
    exact_cond : recompute, from singular values, the condition numbers of the targets whose
        estimate is within a factor 2 of the largest, so that ``max_cond`` is exact. False
        keeps the power-iteration estimates (lower bounds, within a factor 0.7 of κ₂ as
        measured); on a regular lattice every interior target ties for the maximum and the
        exact pass can cost half the build.
    """

    solver: str = "qr"
    workers: int | None = None
    compiled: bool | None = None
    lanes_max_rows: int = 64
    chunk: int | None = None
    chunk_rows: int = 100_000
    sort_by_count: bool = True
    exact_cond: bool = True

    def __post_init__(self):
        if self.solver not in SOLVERS:
            raise ValueError(f"FitOptions(solver={self.solver!r}): unknown solver; allowed: {SOLVERS}")
        if self.workers is not None and (not _is_int(self.workers) or self.workers < 1):
            raise ValueError(f"FitOptions(workers={self.workers!r}): must be None or a whole number >= 1")
        if self.compiled is not None and not isinstance(self.compiled, (bool, np.bool_)):
            raise ValueError(f"FitOptions(compiled={self.compiled!r}): allowed: None (automatic), True or False")
        if not _is_int(self.lanes_max_rows) or self.lanes_max_rows < 0:
            raise ValueError(f"FitOptions(lanes_max_rows={self.lanes_max_rows!r}): must be a whole number >= 0")
        if self.chunk is not None and (not _is_int(self.chunk) or self.chunk < 1):
            raise ValueError(f"FitOptions(chunk={self.chunk!r}): must be None or a whole number >= 1")
        if not _is_int(self.chunk_rows) or self.chunk_rows < 1:
            raise ValueError(f"FitOptions(chunk_rows={self.chunk_rows!r}): must be a whole number >= 1")
        for name in ("sort_by_count", "exact_cond"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"FitOptions({name}={getattr(self, name)!r}): must be True or False")


_NEIGHBORS = "Radius(re), Nearest(k), a precomputed Neighborhood, a float re (a Radius) or None"


@dataclass(frozen=True)
class LeastSquaresSettings:
    """What a least-squares build is given, typed.

    Attributes:
        order: Taylor order p of the fits (lsq ≥ 1, mado ≥ 2).
        neighbors: how neighbours are found: :class:`~mmsph_core.lsq.Radius` (absolute
            support radius ``re``, scalar or per point), :class:`~mmsph_core.lsq.Nearest`
            (the k nearest) or a precomputed :class:`~mmsph_core.neighbors.Neighborhood`
            to reuse. A number with a decimal point is a ``Radius``; a whole number is
            refused (it could be a count or a radius).
        weight: the weight function (:data:`mmsph_core.weights.WEIGHTS`).
        fallback: what happens to ill-conditioned systems (:class:`~mmsph_core.lsq.Fallback`:
            enlarge or raise, and ``cond_max``).
        options: how a fit is computed (:class:`~mmsph_core.lsq.FitOptions`: solver,
            threads, compiled kernels, exact condition numbers).
        boundary: mirror walls (:class:`~mmsph_core.walls.Mirror`), or None: one-sided
            neighbourhoods.
        only: fit just the stencils of these points (anchored, with a ``Radius``), every
            other row zero (a refit of a few stencils); None: all.
    """

    order: int = 5
    neighbors: Radius | Nearest | Neighborhood | None = None
    weight: str = "quadratic"
    fallback: Fallback = Fallback()
    options: FitOptions = FitOptions()
    boundary: Mirror | None = None
    only: np.ndarray | None = None

    def __post_init__(self):
        nb = self.neighbors
        if _is_int(nb):
            raise ValueError(f"LeastSquaresSettings: {whole_number_neighbors(nb)}")
        if _is_real(nb):
            object.__setattr__(self, "neighbors", Radius(float(nb)))
            nb = self.neighbors
        if not (nb is None or isinstance(nb, (Radius, Nearest, Neighborhood))):
            raise ValueError(f"LeastSquaresSettings(neighbors={nb!r}): allowed are {_NEIGHBORS}")
        for name, kind in (("fallback", Fallback), ("options", FitOptions)):
            if not isinstance(getattr(self, name), kind):
                raise ValueError(f"LeastSquaresSettings({name}={getattr(self, name)!r}): must be a {kind.__name__}")
        if self.boundary is not None and not isinstance(self.boundary, Mirror):
            raise ValueError(f"LeastSquaresSettings(boundary={self.boundary!r}): must be a Mirror or None")

    def with_(self, **changes) -> "LeastSquaresSettings":
        return replace(self, **changes)

    @property
    def radius(self) -> float:
        """The (largest) absolute support radius of a ``Radius`` or precomputed neighbourhood."""
        nb = self.neighbors
        if isinstance(nb, Radius):
            return float(np.max(nb.value))
        if isinstance(nb, Neighborhood):
            return float(np.max(nb.radius))
        raise ValueError(f"the support radius needs neighbors=Radius(re) or a Neighborhood, got {nb!r}")

    def neighborhood(self, points: np.ndarray) -> Neighborhood:
        """The neighbour lists these settings ask for on ``points`` (searched unless given)."""
        nb = self.neighbors
        if isinstance(nb, Neighborhood):
            return nb
        if isinstance(nb, Nearest):
            return find_neighbors(points, k=nb.k)
        if isinstance(nb, Radius):
            return find_neighbors(points, radius=nb.value)
        raise ValueError(f"no neighbours given: LeastSquaresSettings(neighbors=...) takes {_NEIGHBORS}")
