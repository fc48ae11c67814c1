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
from .options import Fallback, FitOptions, Nearest, Radius
from .sampling import canonical, entries, samplings, target_table

__all__ = ["fit"]

_NEIGHBORS_ALLOWED = ("Radius(re) (or a plain float re: the absolute support radius), Nearest(k) "
                      "or a precomputed Neighborhood")


def whole_number_neighbors(k) -> str:
    """Why ``neighbors=k``, a whole number, is refused: it reads as a count but a plain
    number is a radius."""
    return (f"neighbors={k} is a whole number, which could mean {k} neighbours or a support radius of {k}: "
            f"give Nearest({k}) for the {k} nearest neighbours, or Radius({float(k)!r}) (or the float "
            f"{float(k)!r}) for an absolute support radius")


def _neighbors(neighbors) -> Radius | Nearest | Neighborhood:
    """``neighbors=`` as a Radius, Nearest or Neighborhood (a plain float is a Radius; a whole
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


def _check_type(value, kind, name, allowed):
    if not isinstance(value, kind):
        raise TypeError(f"{name} must be {allowed}; got {type(value).__name__} {value!r}")


def fit(points: np.ndarray, targets, order: int, sampling: str = "value", *, neighbors=None,
        weight: str = "quadratic", boundary: Mirror | None = None, fallback: Fallback = Fallback(),
        target_points: np.ndarray | None = None, options: FitOptions = FitOptions(),
        method: str | None = None, only: np.ndarray | None = None) -> Operator:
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
    order : Taylor order p ≥ 1 (≥ 2 for value+gradient)
    sampling : ``"value"`` or ``"value+gradient"`` (aliases ``"lsq"``, ``"mado"``)
    neighbors : :class:`Radius` (absolute support radius ``re``, scalar or per target; a plain
        float means ``Radius(float)``; a whole number is refused, it could be a count),
        :class:`Nearest` (the k nearest sources) or a
        precomputed :class:`~mmsph_core.neighbors.Neighborhood` (must match the points,
        the targets and the boundary)
    weight : weight function name (:data:`mmsph_core.weights.WEIGHTS`)
    boundary : a :class:`~mmsph_core.walls.Mirror` (box and parity): sources are mirrored
        across the box walls with these rules; the operators are then affine (``offsets``)
    fallback : :class:`Fallback`: policy for ill-conditioned targets, ``cond_max``, ``grow``, ``max_grow``
    target_points : evaluate at these points instead of at the sources (unanchored fit)
    options : :class:`FitOptions`: solver, threads, compiled kernels, chunks, ``exact_cond``
    method : name recorded on the operator (default ``"lsq"`` or ``"mado"`` by sampling)
    only : (anchored fits with a :class:`Radius`) fit just the targets at these source
        indices, with their radii (``Radius`` per point, or one radius); every other row of
        the operators is zero and its diagnostics NaN (to refit a few stencils, e.g. with a
        larger radius, and put their rows into an operator fitted before)

    Returns
    -------
    Operator
    """
    nbr = _neighbors(neighbors)
    _check_type(boundary, (Mirror, type(None)), "boundary", "a Mirror(box, parity) or None")
    _check_type(fallback, Fallback, "fallback", "a Fallback(policy='enlarge'|'error', cond_max, grow, max_grow)")
    _check_type(options, FitOptions, "options", "a FitOptions(...)")
    # mmx's pool owns the cores while it runs: the BLAS library's threads (LAPACK's QR) stay
    # at one, also with a single thread (see mmsph_core.threads)
    with threads.single_blas():
        return _fit(points, targets, order, sampling, nbr, weight, boundary, fallback, target_points, options,
                    method, only)


def _fit(points, targets, order, sampling, nbr, weight, boundary, fallback, target_points, options,
         method, only=None) -> Operator:
    pts = check_points(points, "points")
    n_src, dim = pts.shape
    targets = tuple(dict.fromkeys((targets,) if isinstance(targets, str) else targets))
    if not targets:
        raise ValueError("no targets requested")
    if not isinstance(order, (int, np.integer)) or order < 1:
        raise ValueError(f"order must be an integer >= 1, got {order!r}")
    sampling = canonical(sampling)
    smps = samplings(sampling, dim)
    multi = len(smps) > 1
    if multi and order < 2:
        raise ValueError("value+gradient sampling needs order >= 2 (orders 0 and 1 are data)")
    solver = options.solver
    cond_max, grow, max_grow = fallback.cond_max, fallback.grow, fallback.max_grow
    box, parity = (boundary.box, boundary.parity) if boundary is not None else (None, None)
    wfun = get_weight(weight)
    anchored = target_points is None
    tgt = pts if anchored else check_points(target_points, "target_points")
    n_t = len(tgt)
    min_order = (2 if multi else 1) if anchored else 0
    alphas = multi_indices(dim, order, min_order)
    M = len(alphas)
    known = {}
    if anchored:
        known[(0,) * dim] = 0
        if multi:
            for kax in range(dim):
                e = [0] * dim
                e[kax] = 1
                known[tuple(e)] = 1 + kax
    C0, direct = target_table(targets, dim, order, alphas, known)
    n_mom = 1 + dim if multi else 1
    limit = min(cond_max, 1e7) if solver == "cholesky" else cond_max
    accel = use_compiled(options)

    timings = {"neighbors": 0.0, "weights": 0.0}
    t0 = time.perf_counter()
    mirror = boundary is not None
    # k nearest without images and without given lists: searched chunk by chunk on the
    # worker threads (KNearest), never all at once
    stream = isinstance(nbr, Nearest) and not mirror
    if only is not None:
        if not (anchored and isinstance(nbr, Radius)):
            raise ValueError("only= refits targets at source points: it needs an anchored fit (no target_points) and "
                             "neighbors=Radius(...)")
        only = np.unique(np.asarray(only, dtype=np.int64))
        if only.size and (only[0] < 0 or only[-1] >= n_src):
            raise ValueError(f"only= lists point indices outside 0..{n_src - 1}")
        r = np.asarray(nbr.value, dtype=float)
        if r.ndim and r.shape != (n_src,):
            raise ValueError(f"only= with a per-point Radius needs one radius per point ({n_src}), got {r.shape}")
        nb = find_neighbors(pts, pts[only], radius=r[only] if r.ndim else float(r), box=box, mirror=mirror,
                            exclude_self=True, target_ids=only)
    elif isinstance(nbr, Neighborhood):
        nb = nbr
        if nb.n_targets != n_t or nb.n_sources != n_src:
            raise ValueError("the neighborhood given does not match the points and targets")
    elif stream:
        nb = KNearest(pts, None if anchored else tgt, k=nbr.k)
    elif isinstance(nbr, Nearest):
        nb = find_neighbors(pts, None if anchored else tgt, k=nbr.k, box=box, mirror=mirror)
    else:
        nb = find_neighbors(pts, None if anchored else tgt, radius=nbr.value, box=box, mirror=mirror)
    timings["neighbors"] += time.perf_counter() - t0

    t0 = time.perf_counter()
    t_retry = 0.0
    t_search = 0.0  # chunk searches of a stream, summed over the threads
    conds, npos = np.full(n_t, np.inf), np.zeros(n_t, int)
    if only is not None:
        radius_used = np.full(n_t, np.nan)
        radius_used[only] = nb.radius
    else:
        radius_used = np.full(n_t, np.nan) if stream else nb.radius.copy()
    asm = Assembler(n_src, n_t, dim, len(targets), smps, parity, anchored, multi)
    workers = threads.workers(options.workers)
    chunk = options.chunk
    if chunk is None:
        chunk = _chunk_size(np.full(n_t, nb.kk) if stream else nb.counts(), len(smps), workers, options.chunk_rows)
    pool = ThreadPoolExecutor(workers) if workers > 1 and n_t > chunk else None
    # solve all targets in chunks, then retry the failures with a larger radius
    pending = np.arange(n_t) if only is None else only
    cur = nb
    step = 0
    rounds = []  # (neighbourhood, targets) of every pass
    try:
        while True:
            if isinstance(cur, KNearest):  # counts are known only after the search: blocks in order
                cnt = None
                blocks = [np.arange(a, min(a + chunk, len(pending))) for a in range(0, len(pending), chunk)]
            else:
                cnt = cur.counts()
                blocks = _chunks(cnt, chunk, options.sort_by_count)

            def job(sel, cur=cur, cnt=cnt, pending=pending):
                ts = time.perf_counter()
                if isinstance(cur, KNearest):
                    sub = cur.lists(pending[sel])
                    locs, c = np.arange(len(sel)), sub.counts()
                    offs = sub.offsets
                else:
                    sub, locs, c = cur, sel, cnt[sel]
                    offs = cur.offsets[entries(cur.indptr, sel, cnt)]
                ts = time.perf_counter() - ts
                coef, cnd, npz = solve_chunk(offs, sub.radius[locs], c, alphas, smps, wfun, C0, solver, limit,
                                             compiled=accel, lanes_max_rows=options.lanes_max_rows)
                good = cnd <= limit
                part = asm.part(coef[good], sub, locs[good], pending[sel][good]) if good.any() else None
                return sel, cnd, npz, sub.radius[locs], part, ts

            rounds.append((cur, pending))
            for sel, cnd, npz, rad, part, ts in (pool.map(job, blocks) if pool is not None and len(blocks) > 1
                                                 else map(job, blocks)):
                if isinstance(cur, KNearest):
                    t_search += ts
                tids = pending[sel]
                conds[tids], npos[tids], radius_used[tids] = cnd, npz, rad
                asm.append(part)
            if stream and step == 0:
                base_radius = radius_used.copy()
            failed = pending[~(conds[pending] <= limit)]
            if len(failed) == 0:
                break
            if fallback.policy == "error" or step >= max_grow:
                first = int(failed[0])
                what = ("Fallback(policy='error')" if fallback.policy == "error"
                        else f"Fallback(policy='enlarge'), even after enlarging the radius {max_grow} times by {grow}")
                raise FitError(
                    f"{len(failed)} of {n_t} points have a degenerate or ill-conditioned neighbourhood for "
                    f"{sampling} least squares of order {order} in {dim}-D ({M} unknowns, {len(smps)} sample(s) "
                    f"per neighbour, cond limit {limit:.1e}) with {what}; first: point {first} at "
                    f"{tgt[first].tolist()} with {int(npos[first])} neighbour(s), cond = {conds[first]:.3g}, "
                    f"radius = {radius_used[first]:.4g}")
            step += 1
            t1 = time.perf_counter()
            cur = find_neighbors(pts, tgt[failed], radius=radius_used[failed] * grow, box=box, mirror=mirror,
                                 exclude_self=anchored, target_ids=failed if anchored else None)
            t_retry += time.perf_counter() - t1
            pending = failed
    finally:
        if pool is not None:
            pool.shutdown()
    if only is not None:
        base_radius = np.full(n_t, np.nan)
        base_radius[only] = nb.radius
        conds[np.setdiff1d(np.arange(n_t), only)] = np.nan
    elif not stream:
        base_radius = nb.radius
    # a stream's searches ran on the worker threads, interleaved with the fits: their
    # share of the wall time is their summed time over the threads that ran them
    t_stream = t_search / (workers if pool is not None else 1)
    timings["neighbors"] += t_retry + t_stream
    if options.exact_cond and only is None:  # a refit of a few targets keeps the estimates
        exact_top(conds, rounds, alphas, smps, wfun)
    matrices, offsets = asm.finish(targets, n_mom, direct)
    timings["weights"] += time.perf_counter() - t0 - t_retry - t_stream
    diag = FitDiagnostics(n_neighbors=npos, cond=conds, radius=radius_used,
                          radius_factor=radius_used / base_radius, n_unknowns=M)
    return Operator(method=method or ("mado" if multi else "lsq"), dim=dim, n_moments=n_mom,
                    matrices=matrices, offsets=offsets, diagnostics=diag, timings=timings)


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
