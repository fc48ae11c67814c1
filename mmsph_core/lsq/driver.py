"""``fit``: checks its arguments, finds the neighbours, solves the targets in chunks on the
worker threads, retries the bad ones with a larger radius and assembles the operators."""
from __future__ import annotations

import numbers
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .. import threads
from ..basis import multi_indices
from ..neighbors import KNearest, Neighborhood, check_points, find_neighbors
from ..operator import FitDiagnostics, FitError, Operator
from ..walls import Mirror
from ..weights import weight as get_weight
from .assemble import Assembler
from .compiled import use_compiled
from .dense import exact_top, solve_chunk
from .options import Fallback, FitOptions, LeastSquaresSettings, Nearest, Radius, whole_number_neighbors
from .sampling import Problem, canonical, entries, samplings, target_table

__all__ = ["fit"]

_NEIGHBORS_ALLOWED = ("Radius(re) (or a float re: the absolute support radius), Nearest(k) "
                      "or a precomputed Neighborhood")
#: the settings given by name that must be of a type, and what is allowed
_TYPES = {"boundary": ((Mirror, type(None)), "a Mirror(box, parity) or None"),
          "fallback": (Fallback, "a Fallback(policy='enlarge'|'error', cond_max, grow, max_grow)"),
          "options": (FitOptions, "a FitOptions(...)")}


def _neighbors(neighbors) -> Radius | Nearest | Neighborhood:
    """``neighbors=`` as a Radius, Nearest or Neighborhood (a float is a Radius; a whole
    number is refused: a count or a radius?)."""
    if isinstance(neighbors, (Radius, Nearest, Neighborhood)):
        return neighbors
    if isinstance(neighbors, numbers.Integral) and not isinstance(neighbors, bool):
        raise TypeError(whole_number_neighbors(neighbors))
    if isinstance(neighbors, numbers.Real) and not isinstance(neighbors, bool):
        return Radius(float(neighbors))
    if neighbors is None:
        raise TypeError(f"fit needs neighbors=: {_NEIGHBORS_ALLOWED}")
    hint = " (wrap a per-target array of radii as Radius(array))" if isinstance(neighbors, (np.ndarray, list, tuple)) else ""
    raise TypeError(f"neighbors must be {_NEIGHBORS_ALLOWED}; got {type(neighbors).__name__}{hint}")


def fit(points: np.ndarray, targets, order: int | None = None, sampling: str = "value", *,
        settings: LeastSquaresSettings | None = None, target_points: np.ndarray | None = None,
        method: str | None = None, **given) -> Operator:
    """Fit least-squares derivative operators of order ``p`` on a point cloud.

    Minimises eq 8 (``sampling="value"``, LSQ-FD/LSQ-SPH, eqs 7-14) or eq 24
    (``sampling="value+gradient"``, MADO, eqs 21-33) for every target point and returns
    one sparse matrix per requested target derivative (see :mod:`mmsph_core.lsq` for the
    formulas, the scaling and the solver).

    Parameters
    ----------
    points : (N, d) source points, d = 1, 2, 3
    targets : target names (``"fx"``, ``"fxx"``, ``"fxy"``, ``"lap"``, ``"fxxx"``, ...), or one name;
        only these are computed
    order : Taylor order p ≥ 1 (≥ 2 for value+gradient); None: ``settings.order``
    sampling : ``"value"`` or ``"value+gradient"`` (aliases ``"lsq"``, ``"mado"``)
    settings : a :class:`LeastSquaresSettings` (neighbours, weight, walls, fallback, fit
        options, ``only``); its fields may instead, or also, be given by name:
    neighbors : :class:`Radius` (absolute support radius ``re``, scalar or per target),
        :class:`Nearest` (the k nearest sources) or a precomputed
        :class:`~mmsph_core.neighbors.Neighborhood` (must match the points, the targets and
        the boundary); a float is a ``Radius``, a whole number is refused (a count or a
        radius?)
    weight : weight function name (:data:`mmsph_core.weights.WEIGHTS`)
    boundary : a :class:`~mmsph_core.walls.Mirror` (box and parity): sources are mirrored
        across the box walls with these rules; the operators are then affine (``offsets``)
    fallback : :class:`Fallback`: policy for ill-conditioned targets, ``cond_max``, ``grow``, ``max_grow``
    options : :class:`FitOptions`: solver, threads, compiled kernels, chunks, ``exact_cond``
    only : (anchored fits with a :class:`Radius`) fit just the targets at these source
        indices, with their radii (``Radius`` per point, or one radius); every other row of
        the operators is zero and its diagnostics NaN (to refit a few stencils, e.g. with a
        larger radius, and put their rows into an operator fitted before)
    target_points : evaluate at these points instead of at the sources (unanchored fit)
    method : name recorded on the operator (default ``"lsq"`` or ``"mado"`` by sampling)

    Returns
    -------
    Operator
    """
    s = _settings(order, settings, given)
    # mmx's pool owns the cores while it runs: the BLAS library's threads (LAPACK's QR) stay
    # at one, also with a single thread (see mmsph_core.threads)
    with threads.single_blas():
        job = _Fit(points, targets, s, sampling, target_points)
        job.search()
        job.solve()
        return job.operator(method)


def _settings(order, settings, given) -> LeastSquaresSettings:
    """The fit's settings: ``settings`` (or the defaults) with the fields ``given`` by name
    and the ``order``; a name that is not a field is refused naming the fields."""
    fields = set(LeastSquaresSettings.__dataclass_fields__)
    unknown = sorted(set(given) - fields)
    if unknown:
        raise TypeError(f"fit() got unknown argument(s) {unknown}; the settings it takes by name: "
                        f"{', '.join(sorted(fields - {'order'}))}")
    if settings is not None and not isinstance(settings, LeastSquaresSettings):
        raise TypeError(f"settings must be a LeastSquaresSettings; got {type(settings).__name__}")
    if "neighbors" in given or settings is None:
        given = {**given, "neighbors": _neighbors(given.get("neighbors"))}
    for name, (kind, allowed) in _TYPES.items():
        if name in given and not isinstance(given[name], kind):
            raise TypeError(f"{name} must be {allowed}; got {type(given[name]).__name__} {given[name]!r}")
    if order is not None:
        given = {**given, "order": order}
    s = settings.with_(**given) if settings is not None else LeastSquaresSettings(**given)
    if s.neighbors is None:
        raise TypeError(f"fit needs neighbors=: {_NEIGHBORS_ALLOWED}")
    if not isinstance(s.order, (int, np.integer)) or isinstance(s.order, bool) or s.order < 1:
        raise ValueError(f"order must be an integer >= 1, got {s.order!r}")
    return s


class _Fit:
    """One call of :func:`fit`: the problem (:class:`~.dense.Problem`), the neighbours
    (:meth:`search`), the chunked solves with their retries (:meth:`solve`) and the
    operator they assemble (:meth:`operator`)."""

    def __init__(self, points, targets, s: LeastSquaresSettings, sampling: str, target_points):
        self.pts = pts = check_points(points, "points")
        self.n_src, dim = pts.shape
        targets = tuple(dict.fromkeys((targets,) if isinstance(targets, str) else targets))
        if not targets:
            raise ValueError("no targets requested")
        self.targets, self.s = targets, s
        self.sampling = canonical(sampling)
        smps = samplings(self.sampling, dim)
        self.multi = multi = len(smps) > 1
        if multi and s.order < 2:
            raise ValueError("value+gradient sampling needs order >= 2 (orders 0 and 1 are data)")
        self.anchored = target_points is None
        self.tgt = pts if self.anchored else check_points(target_points, "target_points")
        self.n_t = len(self.tgt)
        alphas = multi_indices(dim, s.order, (2 if multi else 1) if self.anchored else 0)
        C0, self.direct = target_table(targets, dim, s.order, alphas, self._known(dim))
        limit = min(s.fallback.cond_max, 1e7) if s.options.solver == "cholesky" else s.fallback.cond_max
        self.problem = Problem(alphas, tuple(smps), get_weight(s.weight), C0, s.options.solver, limit,
                               use_compiled(s.options), s.options.lanes_max_rows)
        self.mirror = s.boundary is not None
        self.box = s.boundary.box if self.mirror else None
        self.parity = s.boundary.parity if self.mirror else None
        self.timings = {"neighbors": 0.0, "weights": 0.0}

    def _known(self, dim):
        """The unknowns that anchored data fix: the value, and the gradient when sampled."""
        known = {}
        if self.anchored:
            known[(0,) * dim] = 0
            if self.multi:
                for kax in range(dim):
                    e = [0] * dim
                    e[kax] = 1
                    known[tuple(e)] = 1 + kax
        return known

    @property
    def dim(self) -> int:
        return self.pts.shape[1]

    def search(self):
        """The neighbour lists of the targets (or, for the k nearest without images, a
        search done chunk by chunk on the worker threads: :class:`KNearest`)."""
        t0 = time.perf_counter()
        nbr, pts, only = self.s.neighbors, self.pts, self.s.only
        # k nearest without images and without given lists: searched chunk by chunk on the
        # worker threads (KNearest), never all at once
        self.stream = isinstance(nbr, Nearest) and not self.mirror
        others = None if self.anchored else self.tgt
        if only is not None:
            nb = self._only_lists(nbr, only)
        elif isinstance(nbr, Neighborhood):
            nb = nbr
            if nb.n_targets != self.n_t or nb.n_sources != self.n_src:
                raise ValueError("the neighborhood given does not match the points and targets")
        elif self.stream:
            nb = KNearest(pts, others, k=nbr.k)
        elif isinstance(nbr, Nearest):
            nb = find_neighbors(pts, others, k=nbr.k, box=self.box, mirror=self.mirror)
        else:
            nb = find_neighbors(pts, others, radius=nbr.value, box=self.box, mirror=self.mirror)
        self.nb = nb
        self.timings["neighbors"] += time.perf_counter() - t0

    def _only_lists(self, nbr, only):
        """The lists of the targets ``only`` (a refit of a few stencils at their radii)."""
        if not (self.anchored and isinstance(nbr, Radius)):
            raise ValueError("only= refits targets at source points: it needs an anchored fit (no target_points) and "
                             "neighbors=Radius(...)")
        only = np.unique(np.asarray(only, dtype=np.int64))
        if only.size and (only[0] < 0 or only[-1] >= self.n_src):
            raise ValueError(f"only= lists point indices outside 0..{self.n_src - 1}")
        r = np.asarray(nbr.value, dtype=float)
        if r.ndim and r.shape != (self.n_src,):
            raise ValueError(f"only= with a per-point Radius needs one radius per point ({self.n_src}), got {r.shape}")
        self.only = only
        return find_neighbors(self.pts, self.pts[only], radius=r[only] if r.ndim else float(r), box=self.box,
                              mirror=self.mirror, exclude_self=True, target_ids=only)

    def solve(self):
        """Every target in chunks on the worker threads, then the failures again with a
        larger radius (the fallback), until all are well conditioned or it gives up."""
        t0 = time.perf_counter()
        nb, n_t, opts = self.nb, self.n_t, self.s.options
        only = self.s.only
        self.t_retry = self.t_search = 0.0  # retries; chunk searches of a stream, summed over the threads
        self.conds, self.npos = np.full(n_t, np.inf), np.zeros(n_t, int)
        if only is not None:
            self.radius_used = np.full(n_t, np.nan)
            self.radius_used[self.only] = nb.radius
        else:
            self.radius_used = np.full(n_t, np.nan) if self.stream else nb.radius.copy()
        self.asm = Assembler(self.n_src, n_t, self.dim, len(self.targets), self.problem.smps, self.parity,
                             self.anchored, self.multi)
        self.workers = threads.workers(opts.workers)
        chunk = opts.chunk
        if chunk is None:
            counts = np.full(n_t, nb.kk) if self.stream else nb.counts()
            chunk = _chunk_size(counts, len(self.problem.smps), self.workers, opts.chunk_rows)
        self.pool = ThreadPoolExecutor(self.workers) if self.workers > 1 and n_t > chunk else None
        self.rounds = []  # (neighbourhood, targets) of every pass
        try:
            self._passes(np.arange(n_t) if only is None else self.only, chunk)
        finally:
            if self.pool is not None:
                self.pool.shutdown()
        self.t_solve = time.perf_counter() - t0

    def _passes(self, pending, chunk):
        cur, step, limit, fb = self.nb, 0, self.problem.limit, self.s.fallback
        while True:
            self.rounds.append((cur, pending))
            self._pass(cur, pending, chunk)
            if self.stream and step == 0:
                self.base_radius = self.radius_used.copy()
            failed = pending[~(self.conds[pending] <= limit)]
            if len(failed) == 0:
                return
            if fb.policy == "error" or step >= fb.max_grow:
                raise self._failure(failed)
            step += 1
            t1 = time.perf_counter()
            cur = find_neighbors(self.pts, self.tgt[failed], radius=self.radius_used[failed] * fb.grow, box=self.box,
                                 mirror=self.mirror, exclude_self=self.anchored,
                                 target_ids=failed if self.anchored else None)
            self.t_retry += time.perf_counter() - t1
            pending = failed

    def _pass(self, cur, pending, chunk):
        """One pass over the targets ``pending`` with the lists ``cur``."""
        if isinstance(cur, KNearest):  # counts are known only after the search: blocks in order
            cnt = None
            blocks = [np.arange(a, min(a + chunk, len(pending))) for a in range(0, len(pending), chunk)]
        else:
            cnt = cur.counts()
            blocks = _chunks(cnt, chunk, self.s.options.sort_by_count)

        def job(sel):
            return self._job(cur, cnt, pending, sel)

        results = self.pool.map(job, blocks) if self.pool is not None and len(blocks) > 1 else map(job, blocks)
        for sel, cnd, npz, rad, part, ts in results:
            if isinstance(cur, KNearest):
                self.t_search += ts
            tids = pending[sel]
            self.conds[tids], self.npos[tids], self.radius_used[tids] = cnd, npz, rad
            self.asm.append(part)

    def _job(self, cur, cnt, pending, sel):
        """Solve the block ``sel`` of the targets ``pending``; its well-conditioned stencils
        become a part of the operator."""
        ts = time.perf_counter()
        if isinstance(cur, KNearest):
            sub = cur.lists(pending[sel])
            locs, c = np.arange(len(sel)), sub.counts()
            offs = sub.offsets
        else:
            sub, locs, c = cur, sel, cnt[sel]
            offs = cur.offsets[entries(cur.indptr, sel, cnt)]
        ts = time.perf_counter() - ts
        coef, cnd, npz = solve_chunk(self.problem, offs, sub.radius[locs], c)
        good = cnd <= self.problem.limit
        part = self.asm.part(coef[good], sub, locs[good], pending[sel][good]) if good.any() else None
        return sel, cnd, npz, sub.radius[locs], part, ts

    def _failure(self, failed) -> FitError:
        s, p = self.s, self.problem
        first = int(failed[0])
        what = ("Fallback(policy='error')" if s.fallback.policy == "error"
                else f"Fallback(policy='enlarge'), even after enlarging the radius {s.fallback.max_grow} times by "
                     f"{s.fallback.grow}")
        return FitError(
            f"{len(failed)} of {self.n_t} points have a degenerate or ill-conditioned neighbourhood for "
            f"{self.sampling} least squares of order {s.order} in {self.dim}-D ({len(p.alphas)} unknowns, "
            f"{len(p.smps)} sample(s) per neighbour, cond limit {p.limit:.1e}) with {what}; first: point {first} at "
            f"{self.tgt[first].tolist()} with {int(self.npos[first])} neighbour(s), cond = {self.conds[first]:.3g}, "
            f"radius = {self.radius_used[first]:.4g}")

    def operator(self, method: str | None) -> Operator:
        """The assembled operators, their diagnostics and timings."""
        t0 = time.perf_counter()
        n_t, only = self.n_t, self.s.only
        if only is not None:
            base_radius = np.full(n_t, np.nan)
            base_radius[self.only] = self.nb.radius
            self.conds[np.setdiff1d(np.arange(n_t), self.only)] = np.nan
        elif not self.stream:
            base_radius = self.nb.radius
        else:
            base_radius = self.base_radius
        # a stream's searches ran on the worker threads, interleaved with the fits: their
        # share of the wall time is their summed time over the threads that ran them
        t_stream = self.t_search / (self.workers if self.pool is not None else 1)
        self.timings["neighbors"] += self.t_retry + t_stream
        if self.s.options.exact_cond and only is None:  # a refit of a few targets keeps the estimates
            exact_top(self.conds, self.rounds, self.problem)
        n_mom = 1 + self.dim if self.multi else 1
        matrices, offsets = self.asm.finish(self.targets, n_mom, self.direct)
        self.timings["weights"] += self.t_solve + time.perf_counter() - t0 - self.t_retry - t_stream
        diag = FitDiagnostics(n_neighbors=self.npos, cond=self.conds, radius=self.radius_used,
                              radius_factor=self.radius_used / base_radius, n_unknowns=len(self.problem.alphas))
        return Operator(method=method or ("mado" if self.multi else "lsq"), dim=self.dim, n_moments=n_mom,
                        matrices=matrices, offsets=offsets, diagnostics=diag, timings=self.timings)


def _chunk_size(counts, n_samplings: int, workers: int, chunk_rows: int) -> int:
    """Targets per chunk: about ``chunk_rows`` rows of design matrices (measured at 102,400
    points, p = 5, 2 threads, 100,000 rows: lsq with 45 neighbours 0.75 s at 2048 targets
    against 1.00 s at 512; mado, 135 rows per target, 1.9 s at 512–1024 and 2.2 s at 2048),
    but at least two chunks per thread so that small clouds still use every thread."""
    n = len(counts)
    rows = max(1.0, float(np.mean(counts)) * n_samplings) if n else 1.0
    size = int(np.clip(chunk_rows / rows, 128, 4096))
    return max(16, min(size, -(-n // (2 * max(1, workers)))))


def _chunks(counts, chunk, sort_by_count=True):
    """Target blocks of at most ``chunk``; with ``sort_by_count`` the targets are ordered by
    neighbour count first (a stable sort), so each block pads few slots."""
    n = len(counts)
    if chunk < 1:
        raise ValueError(f"chunk must be >= 1, got {chunk}")
    if sort_by_count and n > chunk:
        order = np.argsort(counts, kind="stable")
    else:
        order = np.arange(n)
    return [order[a:a + chunk] for a in range(0, n, chunk)]
