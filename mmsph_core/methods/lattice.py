"""The lattice family: ``fd`` (finite differences) and ``ido`` (IDO) on the cell-centred
lattice of the unit box, built by :mod:`mmsph_core.grid` from :class:`GridSettings`."""
from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from ..operator import Operator
from ..points import lattice
from ..walls import Mirror
from .base import AXES, Method, canonical_target

__all__ = ["GridSettings", "FiniteDifferences", "IDO", "lattice_size"]


@dataclass(frozen=True)
class GridSettings:
    """What a lattice build is given.

    Attributes:
        n: nodes per axis (None: from the number of points, which must be a power of dim).
        order: the Taylor order the methods are compared at: ``fd`` uses 4th-order stencils
            when it is ≥ 4 and 2nd order otherwise, unless ``fd_order`` says; ``ido`` is
            4th order whatever it is.
        fd_order: order of the FD stencils (2 or 4; None: from ``order``).
        boundary: mirror walls (:class:`~mmsph_core.walls.Mirror`: ghost nodes), or None:
            one-sided stencils of the same order at the walls.
    """

    n: int | None = None
    order: int = 5
    fd_order: int | None = None
    boundary: Mirror | None = None

    def __post_init__(self):
        if self.fd_order not in (None, 2, 4):
            raise ValueError(f"GridSettings(fd_order={self.fd_order!r}): allowed are 2, 4 or None")
        if self.n is not None and not (isinstance(self.n, (int, np.integer)) and self.n >= 2):
            raise ValueError(f"GridSettings(n={self.n!r}): the nodes per axis must be an integer >= 2")
        if self.boundary is not None and not isinstance(self.boundary, Mirror):
            raise ValueError(f"GridSettings(boundary={self.boundary!r}): must be a Mirror or None")

    def with_(self, **changes) -> "GridSettings":
        return replace(self, **changes)


def lattice_size(points: np.ndarray, s: GridSettings, name: str) -> int:
    """The lattice's nodes per axis, after checking that ``points`` are that lattice: the
    cell-centred nodes ``(i + ½)/n`` of the unit box in C order (to 1e-9 of a spacing).
    Scattered points are refused: a lattice method on them returns garbage."""
    N, dim = points.shape
    n = s.n if s.n is not None else int(round(N ** (1.0 / dim)))
    if n ** dim != N:
        raise ValueError(f"{name} runs on the regular lattice of n^dim nodes; got {N} points")
    own = lattice(n, dim)
    off = np.abs(points - own).max(axis=1) > 1e-9 / n
    if off.any():
        k = int(np.flatnonzero(off)[0])
        raise ValueError(
            f"{name} runs on the cell-centred lattice of the unit box, x_i = (i + 1/2)/n in C order "
            f"(mmsph_core.lattice({n}, {dim})), and its operators are that lattice's; these {N} "
            f"points are not it ({int(off.sum())} differ): point {k} is at {tuple(float(v) for v in points[k])}, "
            f"the lattice's is at {tuple(float(v) for v in own[k])}. Scattered points take a least-squares "
            "method ('lsq', 'mado') or classic SPH ('sph').")
    return n


@dataclass(frozen=True)
class FiniteDifferences(Method):
    """Central finite differences on the cell-centred lattice (eqs 4-6), order 2 or 4;
    one-sided closures of the same order at the walls, or mirror ghost nodes."""

    lattice: bool = True
    settings_type = GridSettings

    def _why_not(self, target, key, dim, order):
        if target != "lap" and not (target.startswith("f") and len(target) >= 2
                                    and all(c in AXES[:dim] for c in target[1:])):
            return "fd gives 'lap' and single derivatives ('fx', 'fxy', ...)"
        return None

    @staticmethod
    def stencil_order(order: int, fd_order: int | None = None) -> int:
        return fd_order if fd_order is not None else (4 if order >= 4 else 2)

    def expected_order(self, target, dim, order):
        return float(self.stencil_order(order))

    def _build(self, points, targets, s):
        from ..grid import fd_operators

        t0 = time.perf_counter()
        n = lattice_size(points, s, self.name)
        parity = s.boundary.parity.rules if s.boundary is not None else None
        ops = fd_operators(n, points.shape[1], targets, order=self.stencil_order(s.order, s.fd_order),
                           closure="mirror" if s.boundary is not None else "one-sided", parity=parity)
        return Operator(self.name, points.shape[1], 1, {t: A for t, (A, c) in ops.items()},
                        {t: c for t, (A, c) in ops.items()},
                        timings={"neighbors": 0.0, "weights": time.perf_counter() - t0})


@dataclass(frozen=True)
class IDO(Method):
    """IDO on the cell-centred lattice (eqs 17-20; Aoki 1997 in 2-D): the quintic Hermite
    scheme, 4th order, carrying f and its gradient (2-D: also f_xy)."""

    lattice: bool = True
    dims: tuple[int, ...] = (1, 2)
    settings_type = GridSettings

    def moments(self, dim):
        return ("f", "fx") if dim == 1 else ("f", "fx", "fy", "fxy")

    def _why_not(self, target, key, dim, order):
        from ..grid import IDO_TARGETS

        names = IDO_TARGETS[dim]
        if key not in {canonical_target(t, dim) for t in names}:
            return f"ido in {dim}-D gives only {', '.join(self.moments(dim) + tuple(names))}"
        return None

    def expected_order(self, target, dim, order):
        return 4.0

    def _build(self, points, targets, s):
        from ..grid import IDO_TARGETS, ido_operators

        t0 = time.perf_counter()
        dim = points.shape[1]
        n = lattice_size(points, s, self.name)
        by_key = {canonical_target(t, dim): t for t in IDO_TARGETS[dim]}
        names = {t: by_key[canonical_target(t, dim)] for t in targets}
        parity = s.boundary.parity.rules if s.boundary is not None else None
        ops = ido_operators(n, dim, sorted(set(names.values())),
                            closure="mirror" if s.boundary is not None else "one-sided", parity=parity)
        return Operator(self.name, dim, self.n_moments(dim), {t: ops[names[t]][0] for t in targets},
                        {t: ops[names[t]][1] for t in targets},
                        timings={"neighbors": 0.0, "weights": time.perf_counter() - t0})
