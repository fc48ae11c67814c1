"""Peer implementations for side-by-side benchmarks (optional: ``pip install -e '.[peers]'``).

pycompadre (Sandia's GMLS toolkit) computes the Laplacian and f_xx of point data with a
Taylor polynomial of the same order, the same weight and, when given them, the same
neighbour lists as mmx's ``lsq``, so errors match by construction and only the time
differs. It has no f_xx target: f_xx is the x² coefficient of the reconstructed
polynomial (``keep_coefficients``), ``f_xx = c[:, 3] / re²`` (its basis is
``(x/re)^a (y/re)^b / (a! b!)``; :func:`gmls_operator` checks that layout on a quadratic
before first use and refuses to run if it differs).

Not part of ``mmsph_core`` (which depends on numpy and scipy only).
"""
from __future__ import annotations

import time

import numpy as np

__all__ = ["PeerUnavailable", "have_pycompadre", "PYCOMPADRE_TARGETS", "PYCOMPADRE_HINT", "GMLSOperator",
           "gmls_build", "gmls_lists", "gmls_operator"]

PYCOMPADRE_TARGETS = ("fxx", "lap")
PYCOMPADRE_HINT = "install the optional peer with `pip install -e '.[peers]'` (builds pycompadre with cmake, ~2 min)"

_KOKKOS = None  # pycompadre's Kokkos runtime: initialised once per process, kept alive
_LAYOUT_OK = False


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


def _check_layout(order: int) -> None:
    """f_xx of 1.5 x² + x y must be 3 at interior points (coefficient layout as assumed)."""
    global _LAYOUT_OK
    if _LAYOUT_OK:
        return
    from mmsph_core import Box, find_neighbors, jitter, lattice
    wp = jitter(lattice(16, 2), 0.2, 1 / 16, np.random.default_rng(0))
    wre = 3.9 / 16
    g, h, _ = gmls_build(wp, wre, order, gmls_lists(find_neighbors(wp, radius=wre)))
    c = h.getPolynomialCoefficients(1.5 * wp[:, 0] ** 2 + wp[:, 0] * wp[:, 1])
    inner = Box.unit(2).distance_to_wall(wp) > wre
    ok = np.allclose((c[:, 3] / h.getWindowSizes() ** 2)[inner], 3.0, rtol=1e-6)
    del g, h, c
    if not ok:
        raise RuntimeError("unexpected pycompadre coefficient layout (f_xx is not c[:, 3] / re^2)")
    _LAYOUT_OK = True


class GMLSOperator:
    """pycompadre's stencils behind the part of :class:`mmsph_core.lsq.Operator` the scenes use."""

    n_moments = 1
    diagnostics = None

    def __init__(self, gmls, helper, targets, timings):
        self._g, self._h = gmls, helper
        self.targets = tuple(targets)
        self.timings = timings
        self.method = "pycompadre"

    def apply(self, target: str, moments: np.ndarray) -> np.ndarray:
        pc = _pc()
        f = np.asarray(moments)[0] if np.ndim(moments) == 2 else np.asarray(moments)
        if target == "lap":
            return np.asarray(self._h.applyStencil(f, pc.TargetOperation.LaplacianOfScalarPointEvaluation))
        if target == "fxx":
            return np.asarray(self._h.getPolynomialCoefficients(f))[:, 3] / self._h.getWindowSizes() ** 2
        raise KeyError(f"pycompadre peer gives only {PYCOMPADRE_TARGETS}, not {target!r}")


def gmls_operator(pts: np.ndarray, targets, order: int, re, nb) -> GMLSOperator:
    """pycompadre's f_xx / Laplacian operator on mmx's neighbour lists ``nb`` (window ``re``:
    one radius, or one per point such as ``nb.radius`` of k-nearest lists)."""
    bad = [t for t in targets if t not in PYCOMPADRE_TARGETS]
    if bad:
        raise ValueError(f"pycompadre peer gives only {PYCOMPADRE_TARGETS}, not {bad}")
    if pts.shape[1] != 2:
        raise ValueError("the pycompadre peer is wired for 2-D points only")
    _check_layout(order)
    t0 = time.perf_counter()
    lists = gmls_lists(nb)
    t_lists = time.perf_counter() - t0
    g, h, t_build = gmls_build(pts, re, order, lists)
    return GMLSOperator(g, h, targets, {"neighbors": t_lists, "weights": t_build})
