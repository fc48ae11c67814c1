"""Peer implementations for side-by-side benchmarks (optional: ``pip install -e '.[peers]'``).

pycompadre (Sandia's GMLS toolkit) computes the Laplacian and f_xx of point data with a
Taylor polynomial of the same order, the same weight and, when given them, the same
neighbour lists as mmx's ``lsq``, so errors match by construction and only the time
differs. It has no f_xx target: f_xx is the x² coefficient of the reconstructed
polynomial (``keep_coefficients``), ``f_xx = c[:, 1 + d] / re²`` in d dimensions (its
basis is ``(x/re)^a (y/re)^b (z/re)^c / (a! b! c!)`` ordered by degree, the constant
first, then the d linear terms, then x² first among the quadratic ones: column 3 in 2-D,
4 in 3-D; :func:`warm_up` checks that layout and the Laplacian on a quadratic before
first use in each dimension and refuses to run if either differs). Works in 2-D and 3-D.

Not part of ``mmsph_core`` (which depends on numpy and scipy only).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from mmsph_core.basis import parse_target
from mmsph_core.methods import LeastSquaresSettings, Method, canonical_target, register_method
from mmsph_core.operator import Operator

__all__ = ["PeerUnavailable", "have_pycompadre", "Pycompadre", "PYCOMPADRE_TARGETS", "PYCOMPADRE_HINT", "PYCOMPADRE_DIMS",
           "GMLSOperator", "fxx_column", "gmls_build", "gmls_lists", "gmls_operator", "warm_up"]

PYCOMPADRE_TARGETS = ("fxx", "lap")
PYCOMPADRE_DIMS = (2, 3)
PYCOMPADRE_HINT = "install the optional peer with `pip install -e '.[peers]'` (builds pycompadre with cmake, ~2 min)"

_KOKKOS = None  # pycompadre's Kokkos runtime: initialised once per process, kept alive
_LAYOUT_OK: set = set()  # (order, dim) checked


class PeerUnavailable(RuntimeError):
    """The peer package is not installed."""


def have_pycompadre() -> bool:
    try:
        import pycompadre  # noqa: F401
    except ImportError:
        return False
    return True


def _pc():
    global _KOKKOS
    try:
        import pycompadre as pc
    except ImportError:
        raise PeerUnavailable(f"pycompadre is not installed; {PYCOMPADRE_HINT}") from None
    if _KOKKOS is None:
        _KOKKOS = pc.KokkosParser()
    return pc


def _gmls(pc, order: int, dim: int):
    g = pc.GMLS(pc.ReconstructionSpace.ScalarTaylorPolynomial, pc.SamplingFunctionals["PointSample"], order, dim,
                "QR", "STANDARD")
    g.setWeightingType(pc.WeightingFunctionType.Power)
    g.setWeightingParameter(2, 0)  # (1 - (r/re)^1)^2: mmx's quadratic weight
    g.setWeightingParameter(1, 1)
    g.addTargets([pc.TargetOperation.LaplacianOfScalarPointEvaluation])
    return g


def gmls_lists(nb) -> np.ndarray:
    """mmx neighbour lists in pycompadre's layout: count, then the target itself, then its neighbours."""
    cnt = nb.counts()
    out = np.full((nb.n_targets, int(cnt.max()) + 2), -1, np.int32)
    out[:, 0] = cnt + 1
    out[:, 1] = np.arange(nb.n_targets)
    rows = nb.rows()
    slot = np.arange(len(rows)) - np.repeat(nb.indptr[:-1], cnt)
    out[rows, 2 + slot] = nb.indices
    return out


def gmls_build(pts: np.ndarray, re, order: int, lists: np.ndarray | None = None, knn_eps: float | None = None):
    """Set up and generate pycompadre's stencils; returns ``(gmls, helper, seconds)``.

    ``lists`` (from :func:`gmls_lists`) with window ``re``; or, with ``knn_eps``, pycompadre's
    own k-d tree search (its minimum neighbour count × ``knn_eps``).
    """
    pc = _pc()
    dim = pts.shape[1]
    t0 = time.perf_counter()
    g = _gmls(pc, order, dim)
    h = pc.ParticleHelper(g)
    h.generateKDTree(pts)
    if knn_eps is not None:
        h.generateNeighborListsFromKNNSearchAndSet(pts, order, dim, knn_eps)
    else:
        h.setTargetSites(pts)
        h.setNeighbors(lists)
        h.setWindowSizes(np.broadcast_to(np.asarray(re, dtype=float), (len(pts),)).copy())
    g.generateAlphas(1, True)  # keep the polynomial coefficients: f_xx comes from them
    return g, h, time.perf_counter() - t0


def fxx_column(dim: int) -> int:
    """Column of the x² coefficient in pycompadre's ScalarTaylorPolynomial coefficients: after
    the constant and the ``dim`` linear terms."""
    return 1 + dim


# layout-check clouds per dimension: points per side and the window in spacings (interior
# points exist and order 5 is well posed there)
_CHECK_CLOUD = {2: (16, 3.9), 3: (8, 2.9)}


def _check_layout(order: int, dim: int = 2) -> None:
    """On a jittered cloud, f_xx of ``1.5 x² + x y (+ y z)`` must be 3 and its Laplacian
    ``3 (+ 0)`` at interior points (coefficient layout and target as assumed)."""
    if (order, dim) in _LAYOUT_OK:
        return
    if dim not in _CHECK_CLOUD:
        raise ValueError(f"the pycompadre peer is wired for dim in {PYCOMPADRE_DIMS}, not {dim}")
    from mmsph_core import Box, find_neighbors, jitter, lattice
    n, sup = _CHECK_CLOUD[dim]
    wp = jitter(lattice(n, dim), 0.2, 1 / n, np.random.default_rng(0))
    wre = sup / n
    g, h, _ = gmls_build(wp, wre, order, gmls_lists(find_neighbors(wp, radius=wre)))
    f = 1.5 * wp[:, 0] ** 2 + wp[:, 0] * wp[:, 1] + (wp[:, 1] * wp[:, 2] if dim == 3 else 0.0)
    op = GMLSOperator(g, h, PYCOMPADRE_TARGETS, {})
    inner = Box.unit(dim).distance_to_wall(wp) > wre
    ok_fxx = np.allclose(op.apply("fxx", f)[inner], 3.0, rtol=1e-6)
    ok_lap = np.allclose(op.apply("lap", f)[inner], 3.0, rtol=1e-6)
    del g, h, op
    if not ok_fxx:
        raise RuntimeError(f"unexpected pycompadre coefficient layout in {dim}-D "
                           f"(f_xx is not c[:, {fxx_column(dim)}] / re^2)")
    if not ok_lap:
        raise RuntimeError(f"pycompadre's Laplacian target is not exact on a quadratic in {dim}-D")
    _LAYOUT_OK.add((order, dim))


def warm_up(order: int, dim: int) -> float:
    """Start Kokkos and check the layout at this order and dimension (once per process);
    returns the seconds it took (0.0 when done before). Call it before timing anything."""
    if _KOKKOS is not None and (order, dim) in _LAYOUT_OK:
        return 0.0
    t0 = time.perf_counter()
    _pc()
    _check_layout(order, dim)
    return time.perf_counter() - t0


class GMLSOperator(Operator):
    """pycompadre's stencils as an :class:`mmsph_core.operator.Operator`: they live in
    pycompadre (no sparse matrices on mmx's side, ``matrices`` is empty), :meth:`apply`
    hands the values to pycompadre's own stencil application."""

    def __init__(self, gmls, helper, targets, timings, dim=None):
        self._g, self._h = gmls, helper
        dim = int(dim) if dim is not None else int(np.asarray(helper.getTargetSites()).shape[1])
        super().__init__(method="pycompadre", dim=dim, n_moments=1, matrices={}, offsets={}, timings=timings)
        self._targets = tuple(targets)

    @property
    def targets(self) -> tuple[str, ...]:
        return self._targets

    def apply(self, target: str, moments: np.ndarray) -> np.ndarray:
        pc = _pc()
        m = np.asarray(moments, dtype=np.float64)
        if m.ndim == 2 and m.shape[0] == 1:
            m = m[0]
        if m.ndim != 1:
            raise ValueError(f"the pycompadre operator takes values of shape (N,) or (1, N); got shape {m.shape}")
        # pycompadre reads the buffer as contiguous doubles: a strided view would be misread
        f = np.ascontiguousarray(m)
        if target == "lap":
            return np.asarray(self._h.applyStencil(f, pc.TargetOperation.LaplacianOfScalarPointEvaluation))
        if target == "fxx":
            c = np.asarray(self._h.getPolynomialCoefficients(f))
            return c[:, fxx_column(self.dim)] / self._h.getWindowSizes() ** 2
        raise KeyError(f"pycompadre peer gives only {PYCOMPADRE_TARGETS}, not {target!r}")


def gmls_operator(pts: np.ndarray, targets, order: int, re, nb) -> GMLSOperator:
    """pycompadre's f_xx / Laplacian operator on mmx's neighbour lists ``nb`` (window ``re``:
    one radius, or one per point such as ``nb.radius`` of k-nearest lists)."""
    bad = [t for t in targets if t not in PYCOMPADRE_TARGETS]
    if bad:
        raise ValueError(f"pycompadre peer gives only {PYCOMPADRE_TARGETS}, not {bad}")
    if pts.shape[1] not in PYCOMPADRE_DIMS:
        raise ValueError(f"the pycompadre peer is wired for dim in {PYCOMPADRE_DIMS}, not {pts.shape[1]}")
    warm_up(order, pts.shape[1])
    t0 = time.perf_counter()
    lists = gmls_lists(nb)
    t_lists = time.perf_counter() - t0
    g, h, t_build = gmls_build(pts, re, order, lists)
    return GMLSOperator(g, h, targets, {"neighbors": t_lists, "weights": t_build}, dim=pts.shape[1])


@dataclass(frozen=True)
class Pycompadre(Method):
    """The pycompadre peer as a method: GMLS with a scalar Taylor basis and point samples,
    the same order, weight and neighbour lists as ``lsq`` (so errors agree by construction
    and only the time differs). Needs the optional package; 2-D and 3-D; f_xx and the
    Laplacian only; the quadratic weight only."""

    uses_neighbors: bool = True
    walls: bool = False
    dims: tuple[int, ...] = PYCOMPADRE_DIMS
    min_order: int = 2
    settings_type = LeastSquaresSettings

    def unavailable(self):
        return None if have_pycompadre() else f"pycompadre is not installed ({PYCOMPADRE_HINT})"

    def settings_problem(self, settings):
        if settings.weight != "quadratic":
            return "the pycompadre peer is wired for the quadratic weight only"
        return None

    def why_not(self, target, dim, order):
        # not even its own data: the peer's operators are pycompadre's targets only
        if dim not in self.dims:
            return f"the pycompadre peer is wired for dim = {' and '.join(map(str, self.dims))} only"
        if order < self.min_order:
            return f"the pycompadre peer needs order >= {self.min_order}"
        try:
            key = canonical_target(target, dim)
        except ValueError as e:
            return str(e)
        if key not in {canonical_target(t, dim) for t in PYCOMPADRE_TARGETS}:
            return f"the pycompadre peer gives only {', '.join(PYCOMPADRE_TARGETS)}"
        deg = max(sum(a) for a, _ in key)
        if deg > order:
            return f"pycompadre of order {order} gives derivatives up to order {order}; {target} needs {deg}"
        return None

    def expected_order(self, target, dim, order):
        return float(order + 1 - max(sum(a) for a in parse_target(target, dim)))

    def warm_up(self, dim, order):
        return warm_up(order, dim) if order >= 2 and dim in PYCOMPADRE_DIMS and have_pycompadre() else 0.0

    def build(self, points, targets, settings=None):
        settings = self.settings() if settings is None else settings
        if settings.boundary is not None:
            raise ValueError("the pycompadre peer is not wired for mirror walls")
        for t in targets:
            why = self.why_not(t, points.shape[1], settings.order)
            if why:
                raise ValueError(f"pycompadre cannot give {t!r}: {why}")
        nb = settings.neighborhood(points)
        return gmls_operator(points, list(targets), settings.order, nb.radius, nb)


register_method(Pycompadre("pycompadre", "pycompadre GMLS (the peer of the benchmarks)", "peer: B-a"))
