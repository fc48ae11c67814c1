"""One operator build, measured in a fresh process: the record the build benchmarks are made of.

:class:`Variant` names what is built (a registered method and its neighbourhood); a
:class:`Build` task builds it on ``jitter(lattice(n, dim), noise, 1/n, default_rng(0))``
and measures it; ``derivatives``, ``derivatives3d``, ``core`` and ``reach`` run these tasks
through :func:`pipeline.bench.fresh.measure`, one fresh process each.

Each measurement runs in a fresh subprocess: the peak memory is that process's ``ru_maxrss``
(peak resident set, includes the interpreter and the libraries; ``rss_base_mb`` is the
resident set just before the build). Every process warms up first (a small fit: numba
kernels load from their cache; pycompadre/Kokkos initialise) so that the time is the build
alone. mmx times are reported as total (neighbours + weights) and weights only.

Errors: relative L2 (eq 38) of f_xx (and of the Laplacian) on ``f = sin πx sin πy`` (in 3-D
``Π sin πx_k``) over all points (``err_fxx``) and over the points farther than
``interior / n`` from every wall (``err_fxx_interior``).
"""
from __future__ import annotations

import os
import re
import resource
import time
from dataclasses import dataclass

import numpy as np

from mmsph_core import Box, FitOptions, LeastSquaresSettings, Nearest, Radius, get_method
from mmsph_core.diagnostics import rel_l2
from mmsph_core.fields import SinSin
from mmsph_core.points import jitter, lattice
from pipeline.bench.fresh import load_average
from pipeline.memory import resident_mb
from pipeline.peers import Pycompadre

__all__ = ["Build", "KNN_EPS", "NOISE", "ORDER", "SUPPORT", "Variant", "errors", "points", "sinsin"]

ORDER = 5
NOISE = 0.2
SUPPORT = 3.9  # re in spacings (h = 1.3, support 3)
KNN_EPS = 1.22  # pycompadre's own k-nearest search: its minimum neighbour count times this
# the labels of Variant: METHOD, METHOD_knn, METHOD_kK, METHOD_kK_lists, METHOD_sSUPPORT
_LABEL = re.compile(r"(?P<method>[a-z0-9]+)"
                    r"(?:_(?:(?P<knn>knn)|k(?P<k>[0-9]+)(?P<lists>_lists)?|s(?P<s>[0-9]+(?:\.[0-9]*)?)))?")


@dataclass(frozen=True)
class Variant:
    """What one measurement builds: a registered method and its neighbourhood.

    Its :attr:`label` is the ``method`` column of the CSVs and the ``--methods`` spelling of
    ``mmx bench``: ``lsq``, ``mado`` (radius 3.9 spacings), ``lsq_s3.0`` (another radius),
    ``lsq_k27`` (the 27 nearest, searched chunk by chunk inside the fit), ``lsq_k27_lists``
    (the same from lists found first by ``find_neighbors``), ``pycompadre`` (the peer on
    mmx's radius lists), ``pycompadre_knn`` (the peer's own k-d tree search).

    Attributes:
        method: a registered method (:func:`mmsph_core.get_method`): ``lsq``, ``mado``, ``pycompadre``.
        support: the support radius in spacings (None: :data:`SUPPORT`).
        k: the k nearest neighbours instead of a radius.
        lists_first: with ``k``: the lists are found first (``find_neighbors``), not inside the fit.
        own_search: the pycompadre peer searches its own k nearest (its minimum count × ``knn_eps``).
    """

    method: str
    support: float | None = None
    k: int | None = None
    lists_first: bool = False
    own_search: bool = False

    def __post_init__(self):
        try:
            method = get_method(self.method)
        except KeyError as e:
            raise ValueError(str(e.args[0])) from None
        if not method.uses_neighbors:
            raise ValueError(f"{self.method}: the build benchmarks measure the methods that fit on neighbours "
                             f"(lsq, mado and the pycompadre peer)")
        if (self.support is not None and not self.support > 0) or (self.k is not None and self.k < 1):
            raise ValueError(f"{self.method}: the support must be > 0 and k >= 1")
        if self.support is not None and self.k is not None:
            raise ValueError(f"{self.method}: a support radius or the k nearest, not both")
        if self.lists_first and self.k is None:
            raise ValueError(f"{self.method}: lists found first is a choice of the k nearest")
        if self.own_search and not self.is_peer:
            raise ValueError(f"{self.method}: only the pycompadre peer has its own search")
        if self.own_search and (self.support is not None or self.k is not None):
            raise ValueError(f"{self.method}: its own search takes neither a support nor k")

    @property
    def is_peer(self) -> bool:
        """The pycompadre peer (optional; skipped with a message when it is not installed)."""
        return isinstance(get_method(self.method), Pycompadre)

    @property
    def label(self) -> str:
        if self.own_search:
            return f"{self.method}_knn"
        if self.k is not None:
            return f"{self.method}_k{self.k}" + ("_lists" if self.lists_first else "")
        if self.support is not None:
            return f"{self.method}_s{float(self.support)!r}"
        return self.method

    @classmethod
    def parse(cls, label: str) -> "Variant":
        """The variant a :attr:`label` names (``ValueError`` for any other text)."""
        m = _LABEL.fullmatch(label)
        if m is None:
            raise ValueError(f"unknown method label {label!r}: allowed are METHOD, METHOD_sSUPPORT, METHOD_kK, "
                             f"METHOD_kK_lists and pycompadre_knn (e.g. lsq, mado_s3.0, lsq_k27, lsq_k27_lists)")
        return cls(m["method"], support=float(m["s"]) if m["s"] else None, k=int(m["k"]) if m["k"] else None,
                   lists_first=bool(m["lists"]), own_search=bool(m["knn"]))


# ----------------------------------------------------------------------------- the test problem
def points(n: int, noise: float = NOISE, seed: int = 0, dim: int = 2) -> np.ndarray:
    return jitter(lattice(n, dim), noise, 1.0 / n, np.random.default_rng(seed))


def sinsin(pts):
    """``f = Π_k sin πx_k`` (2-D: eq 37, :class:`mmsph_core.fields.SinSin`): the moments
    ``[f, ∇f]``, f_xx and the Laplacian."""
    field = SinSin(pts.shape[1])
    return field.moments(pts, 1 + pts.shape[1]), field.target(pts, "fxx"), field.target(pts, "lap")


def errors(pts, re, fxx, lap) -> dict:
    """``err_fxx``, ``err_lap`` over all points and ``*_interior`` farther than ``re`` from every wall."""
    _, fxx_ex, lap_ex = sinsin(pts)
    inner = Box.unit(pts.shape[1]).distance_to_wall(pts) > re
    return {"err_fxx": rel_l2(fxx, fxx_ex), "err_fxx_interior": rel_l2(fxx[inner], fxx_ex[inner]),
            "err_lap": rel_l2(lap, lap_ex), "err_lap_interior": rel_l2(lap[inner], lap_ex[inner])}


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# ----------------------------------------------------------------------------- the task
@dataclass(frozen=True)
class Build:
    """Build ``variant``'s operators of ``targets`` on ``n`` points per side and measure it
    (:meth:`run`, in the fresh process of :func:`pipeline.bench.fresh.measure`).

    Attributes:
        variant: what is built.
        n: points per side (``n**dim`` points).
        dim: 2 or 3.
        order: Taylor order p.
        noise: jitter in spacings.
        targets: the operators built (the errors need ``fxx`` and ``lap``).
        interior: the ``_interior`` errors are over the points farther than ``interior / n`` from every wall.
        knn_eps: the factor of pycompadre's own search.
        solver, workers, numba, chunk: the :class:`~mmsph_core.FitOptions` of mmx's fits
            (``numba`` is its ``compiled``; None: the defaults).
    """

    variant: Variant
    n: int
    dim: int = 2
    order: int = ORDER
    noise: float = NOISE
    targets: tuple[str, ...] = ("fxx", "lap")
    interior: float = SUPPORT
    knn_eps: float = KNN_EPS
    solver: str = "qr"
    workers: int | None = None
    numba: bool | None = None
    chunk: int | None = None

    def run(self) -> dict:
        return self._peer() if self.variant.is_peer else self._mmx()

    def _mmx(self) -> dict:
        from mmsph_core import lsq, threads

        v, method = self.variant, get_method(self.variant.method)
        options = FitOptions(solver=self.solver, workers=self.workers, compiled=self.numba, chunk=self.chunk)
        load0 = load_average()
        pts = points(self.n, self.noise, dim=self.dim)
        support = SUPPORT if v.support is None else v.support
        settings = LeastSquaresSettings(order=self.order, options=options)
        t0 = time.perf_counter()
        t_compile = lsq.compile_kernels(options)  # numba: compile or load from the cache, before any timer
        if self.dim == 2:
            method.build(points(12), self.targets, settings.with_(
                neighbors=Radius(support / 12), options=FitOptions(solver=self.solver, workers=self.workers,
                                                                   compiled=self.numba)))
        warm = time.perf_counter() - t0
        base = resident_mb()
        t0 = time.perf_counter()
        if v.k is not None and not v.lists_first:
            # k nearest: the fit searches chunk by chunk on its threads (the default of neighbors=Nearest(k))
            t1 = t0
            op = method.build(pts, self.targets, settings.with_(neighbors=Nearest(v.k)))
        else:
            near = Nearest(v.k) if v.k is not None else Radius(support / self.n)
            nb = settings.with_(neighbors=near).neighborhood(pts)
            t1 = time.perf_counter()
            op = method.build(pts, self.targets, settings.with_(neighbors=nb))
        t2 = time.perf_counter()
        d = op.diagnostics
        out = {"time": t2 - t0, "time_neighbors": (t1 - t0) + op.timings["neighbors"],
               "time_weights": op.timings["weights"], "time_warmup": warm, "time_compile": t_compile,
               "rss_base_mb": base, "peak_rss_mb": _peak_mb(), "n_points": len(pts),
               "radius": float(np.median(d.radius)), "mean_neighbors": float(d.n_neighbors.mean()),
               "max_cond": d.max_cond, "n_fallback": d.n_fallback, "workers": threads.workers(options.workers),
               "numba": lsq.use_compiled(options), "blas_threads_outside": threads.blas_threads(),
               "loadavg_start": load0, "loadavg_end": load_average()}
        if "fxx" in op.matrices and "lap" in op.matrices:
            mom, _, _ = sinsin(pts)
            out.update(errors(pts, self.interior / self.n, op.apply("fxx", mom[: op.n_moments]),
                              op.apply("lap", mom[: op.n_moments])))
        return out

    def _peer(self) -> dict:
        from mmsph_core import threads
        from pipeline import peers

        v, method = self.variant, get_method(self.variant.method)
        load0 = load_average()
        pts = points(self.n, self.noise, dim=self.dim)
        re = (SUPPORT if v.support is None else v.support) / self.n
        # warm-up (Kokkos up) and a check of the coefficient layout on a quadratic, before any timer
        t0 = time.perf_counter()
        method.warm_up(self.dim, self.order)
        warm = time.perf_counter() - t0
        targets = ("fxx", "lap")
        if v.own_search:
            # pycompadre's own k-d tree search is not a neighbourhood of LeastSquaresSettings (the
            # registered peer builds on mmx's lists): its build is called directly
            base = resident_mb()
            g, h, t_build = peers.gmls_build(pts, re, self.order, None, self.knn_eps)
            op = peers.GMLSOperator(g, h, targets, {}, dim=self.dim)
            t_lists, radius = 0.0, float(np.median(h.getWindowSizes()))
            mean_nb = h.getNeighborLists().getTotalNeighborsOverAllLists() / len(pts) - 1  # without the target
            del g, h
        else:
            t0 = time.perf_counter()
            nb = LeastSquaresSettings(neighbors=Nearest(v.k) if v.k is not None else Radius(re)).neighborhood(pts)
            t_search = time.perf_counter() - t0
            base = resident_mb()
            op = method.build(pts, targets, LeastSquaresSettings(order=self.order, neighbors=nb))
            t_build = op.timings["weights"]
            t_lists = t_search + op.timings["neighbors"]  # the search and the lists in pycompadre's layout
            radius, mean_nb = float(np.median(nb.radius)), float(nb.counts().mean())
        mom, _, _ = sinsin(pts)
        lap, fxx = op.apply("lap", mom[0]), op.apply("fxx", mom[0])
        out = {"time": t_build, "time_neighbors": float("nan") if v.own_search else 0.0, "time_weights": t_build,
               "time_lists_outside": t_lists, "time_warmup": warm, "time_compile": warm, "rss_base_mb": base,
               "peak_rss_mb": _peak_mb(), "n_points": len(pts), "radius": radius, "mean_neighbors": float(mean_nb),
               "workers": int(os.environ.get("OMP_NUM_THREADS", threads.available_cores())),
               "loadavg_start": load0, "loadavg_end": load_average()}
        out.update(errors(pts, self.interior / self.n, fxx, lap))
        del op
        return out
