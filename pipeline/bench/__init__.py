"""Benchmarks of the least-squares operators: against a peer (pycompadre) and of the core build.

Usage (``mmx bench --help``; each subcommand has ``--help``)::

    mmx bench derivatives [--n 320] [--repeats 5] [--out results/bench/bench_peer.csv]
    mmx bench derivatives3d [--n 24,40] [--orders 4,5] [--repeats 3] [--out results/bench/bench_3d.csv]
    mmx bench pair [--spec experiments/bench_3d.toml] [--copies 2] [--repeats 5] [--checkout DIR]
    mmx bench warm [--repeats 3] [--checkout DIR]
    mmx bench core [--n 320] [--repeats 3] [--out results/bench/bench_core.csv]
    mmx bench reach [--target 1e-8] [--out results/bench/bench_reach.csv]
    mmx bench profile [--cases derivatives-lsq,...] [--label COMMIT] [--out results/bench/bench_profile.csv]

``derivatives``: on ``jitter(lattice(n, 2), 0.2, 1/n, default_rng(0))`` build, at Taylor order
p = 5 with the quadratic weight ``(1 − r/re)²`` and ``re = 3.9/n`` (h = 1.3 spacings, support 3),
the f_xx and Laplacian operators of mmx ``lsq`` and ``mado`` and of pycompadre's GMLS (scalar
Taylor polynomial, point samples; pycompadre's weighting ``Power`` with parameters (2, 1) is the
same weight). pycompadre has no f_xx target: its f_xx is the x² coefficient of the reconstructed
polynomial (``keep_coefficients=True``), ``f_xx = c_x²/re²`` (its basis is ``(x/h)^a (y/h)^b/(a! b!)``;
checked on a quadratic before use). Two pycompadre neighbourhoods: ``pycompadre`` gets mmx's
radius lists (the same neighbours, plus the target itself, which GMLS fits as an unknown) and
window ``re``, so the errors are comparable by construction and its time excludes a search;
``pycompadre_knn`` runs its own k-d tree search (32 neighbours × ε = 1.22, about the same
radius on average) and its time includes it. mmx times are reported as total (neighbours +
weights) and weights only.

Each measurement runs in a fresh subprocess (``python -m pipeline.bench _one``): the peak memory
is that process's ``ru_maxrss`` (peak resident set, includes the interpreter and the libraries;
``rss_base_mb`` is the resident set just before the build). Every process warms up first (a small
fit: numba kernels load from their cache; pycompadre/Kokkos initialise) so that the time is the
build alone. Methods alternate within each repeat (mmx, pycompadre, mmx, ...); medians are over
the repeats and the ratio mmx/pycompadre is of the medians of the same run.

Errors: relative L2 (eq 38) of f_xx (and of the Laplacian) on ``f = sin πx sin πy`` over all
points (``err_fxx``) and over the points farther than ``re`` from every wall (``err_fxx_interior``).

If pycompadre is not installed the peer rows are skipped with a message (exit status 0).

The CSVs go to ``results/bench/`` (not ``results/tables/``: every CSV there must be an mmx
sweep table that ``mmx check`` can recompute, and timings are not reproducible).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from pipeline.bench.report import median, write_csv

PI = np.pi
ORDER = 5
NOISE = 0.2
SUPPORT = 3.9  # re in spacings (h = 1.3, support 3)
KNN_EPS = 1.22


# ----------------------------------------------------------------------------- helpers
def points(n: int, noise: float = NOISE, seed: int = 0, dim: int = 2) -> np.ndarray:
    from mmsph_core import jitter, lattice
    return jitter(lattice(n, dim), noise, 1.0 / n, np.random.default_rng(seed))


def sinsin(pts):
    """``f = Π_k sin πx_k`` (2-D: eq 37, :class:`mmsph_core.fields.SinSin`): the moments
    ``[f, ∇f]``, f_xx and the Laplacian."""
    from mmsph_core.fields import SinSin
    field = SinSin(pts.shape[1])
    return field.moments(pts, 1 + pts.shape[1]), field.target(pts, "fxx"), field.target(pts, "lap")


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _errors(pts, re, fxx, lap):
    from mmsph_core import Box
    from mmsph_core.diagnostics import rel_l2
    _, fxx_ex, lap_ex = sinsin(pts)
    inner = Box.unit(pts.shape[1]).distance_to_wall(pts) > re
    return {"err_fxx": rel_l2(fxx, fxx_ex), "err_fxx_interior": rel_l2(fxx[inner], fxx_ex[inner]),
            "err_lap": rel_l2(lap, lap_ex), "err_lap_interior": rel_l2(lap[inner], lap_ex[inner])}


# ----------------------------------------------------------------------------- one measurement
def _load() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


def _mmx(spec):
    from mmsph_core import Nearest, fit, find_neighbors
    from mmsph_core import lsq, threads
    options = lsq.FitOptions(solver=spec.get("solver", "qr"),
                             workers=int(spec["workers"]) if spec.get("workers") else None,
                             compiled=bool(spec["numba"]) if "numba" in spec else None,
                             chunk=int(spec["chunk"]) if spec.get("chunk") else None)
    n, dim = spec["n"], spec.get("dim", 2)
    load0 = _load()
    pts = points(n, spec.get("noise", NOISE), dim=dim)
    re = spec.get("support", SUPPORT) / n
    inner_re = spec.get("interior", SUPPORT) / n  # the _interior errors: farther than this from every wall
    sampling = spec["method"]  # "lsq" or "mado", the aliases of the samplings
    targets = spec.get("targets", ["fxx", "lap"])
    order = spec.get("order", ORDER)
    t0 = time.perf_counter()
    t_compile = lsq.compile_kernels(options)  # numba: compile or load from the cache, before any timer
    if dim == 2:
        fit(points(12), targets, order, sampling, neighbors=spec.get("support", SUPPORT) / 12,
            options=lsq.FitOptions(solver=options.solver, workers=options.workers, compiled=options.compiled))
    warm = time.perf_counter() - t0
    from pipeline.memory import resident_mb  # here, not at the top: `profile` runs on older checkouts
    base = resident_mb()
    t0 = time.perf_counter()
    if spec.get("k") and not spec.get("prebuilt"):
        # k nearest: fit searches chunk by chunk on its threads (the default of fit(neighbors=Nearest(k)))
        t1 = t0
        op = fit(pts, targets, order, sampling, neighbors=Nearest(spec["k"]), options=options)
    else:
        nb = find_neighbors(pts, k=spec["k"]) if spec.get("k") else find_neighbors(pts, radius=re)
        t1 = time.perf_counter()
        op = fit(pts, targets, order, sampling, neighbors=nb, options=options)
    t2 = time.perf_counter()
    out = {"time": t2 - t0, "time_neighbors": (t1 - t0) + op.timings["neighbors"], "time_weights": op.timings["weights"],
           "time_warmup": warm, "time_compile": t_compile, "rss_base_mb": base, "peak_rss_mb": _peak_mb(),
           "n_points": len(pts), "radius": float(np.median(op.diagnostics.radius)), "mean_neighbors": float(op.diagnostics.n_neighbors.mean()),
           "max_cond": op.diagnostics.max_cond, "n_fallback": op.diagnostics.n_fallback,
           "workers": threads.workers(options.workers), "numba": lsq.use_compiled(options), "blas_threads_outside": threads.blas_threads(),
           "loadavg_start": load0, "loadavg_end": _load()}
    if "fxx" in op.matrices and "lap" in op.matrices:
        mom, _, _ = sinsin(pts)
        out.update(_errors(pts, inner_re, op.apply("fxx", mom[: op.n_moments]), op.apply("lap", mom[: op.n_moments])))
    return out


def _pycompadre(spec):
    from mmsph_core import find_neighbors, threads
    from pipeline import peers
    n, dim = spec["n"], spec.get("dim", 2)
    order = spec.get("order", ORDER)
    knn = spec["method"] == "pycompadre_knn"
    load0 = _load()
    pts = points(n, spec.get("noise", NOISE), dim=dim)
    re = spec.get("support", SUPPORT) / n
    inner_re = spec.get("interior", SUPPORT) / n
    # warm-up (Kokkos up) and a check of the coefficient layout on a quadratic, before any timer
    t0 = time.perf_counter()
    peers.warm_up(order, dim)
    warm = time.perf_counter() - t0
    lists = None
    t_lists = 0.0
    if not knn:
        t0 = time.perf_counter()
        lists = peers.gmls_lists(find_neighbors(pts, radius=re))
        t_lists = time.perf_counter() - t0
    from pipeline.memory import resident_mb  # here, not at the top: `profile` runs on older checkouts
    base = resident_mb()
    g, h, t_build = peers.gmls_build(pts, re, order, lists, spec.get("knn_eps", KNN_EPS) if knn else None)
    op = peers.GMLSOperator(g, h, ("fxx", "lap"), {}, dim=dim)
    mom, _, _ = sinsin(pts)
    lap = op.apply("lap", mom[0])
    fxx = op.apply("fxx", mom[0])
    wsz = h.getWindowSizes()
    nl = h.getNeighborLists()
    mean_nb = nl.getTotalNeighborsOverAllLists() / len(pts) - 1  # without the target itself
    out = {"time": t_build, "time_neighbors": (0.0 if not knn else float("nan")), "time_weights": t_build,
           "time_lists_outside": t_lists, "time_warmup": warm, "time_compile": warm, "rss_base_mb": base,
           "peak_rss_mb": _peak_mb(), "n_points": len(pts), "radius": float(np.median(wsz)),
           "mean_neighbors": float(mean_nb),
           "workers": int(os.environ.get("OMP_NUM_THREADS", threads.available_cores())),
           "loadavg_start": load0, "loadavg_end": _load()}
    out.update(_errors(pts, inner_re, fxx, lap))
    del g, h, nl, op
    return out


def _one(spec):
    if spec["method"].startswith("pycompadre"):
        return _pycompadre(spec)
    return _mmx(spec)


def measure(spec: dict) -> dict:
    """Run one measurement in a fresh interpreter; returns its JSON record."""
    env = dict(os.environ)
    env.setdefault("OMP_PROC_BIND", "false")
    proc = subprocess.run([sys.executable, "-m", "pipeline.bench", "_one", json.dumps(spec)],
                          capture_output=True, text=True, env=env)
    for line in reversed(proc.stdout.splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    raise RuntimeError(f"measurement {spec} failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}")


# ----------------------------------------------------------------------------- reports
def _write(rows, out, columns, optional=()):
    if out:
        print(f"wrote {write_csv(out, rows, columns, optional=optional)}")


def _spec_of(label, n):
    """'lsq', 'mado' (support 3.9), 'lsq_s3.0' (another support), 'lsq_k27' (the 27 nearest,
    as pycompadre's k-NN run; fit searches chunk by chunk), 'lsq_k27_lists' (the same from
    lists found first by find_neighbors), 'pycompadre', 'pycompadre_knn'."""
    if label.startswith("pycompadre"):
        return {"method": label, "n": n}
    if "_k" in label:
        method, _, k = label.partition("_k")
        k, _, lists = k.partition("_")
        return {"method": method, "n": n, "k": int(k), "prebuilt": lists == "lists"}
    method, _, sup = label.partition("_s")
    spec = {"method": method, "n": n}
    if sup:
        spec["support"] = float(sup)
    return spec


PEER_RATIOS = ("ratio_total_to_pycompadre", "ratio_weights_to_pycompadre", "ratio_total_to_pycompadre_knn")
PEER_COLUMNS = ("method", "n", "n_points", "order", "noise", "radius", "mean_neighbors", "repeats", "time_median",
                "time_neighbors_median", "time_weights_median", "time_min", "time_max", "peak_rss_mb_median",
                "rss_base_mb", "workers", "numba", "err_fxx", "err_fxx_interior", "err_lap", "err_lap_interior",
                "memory") + PEER_RATIOS


def cmd_derivatives(args):
    from pipeline.peers import have_pycompadre
    peer = have_pycompadre()
    if not peer:
        print("pycompadre is not installed (pip install pycompadre, or the 'peers' extra): "
              "the peer is skipped, only mmx is measured.")
    if args.methods:
        labels = [m for m in args.methods.split(",") if m]
        mmx = [m for m in labels if not m.startswith("pycompadre")]
        peers = [m for m in labels if m.startswith("pycompadre")] if peer else []
    else:
        mmx = (["lsq", "mado"] + [f"{m}_s{s}" for s in args.extra_supports.split(",") if s for m in ("lsq", "mado")]
               + [f"lsq_k{k}" for k in args.knn.split(",") if k])
        peers = ["pycompadre", "pycompadre_knn"] if peer else []
    methods = mmx + peers
    # alternate mmx and pycompadre runs, the order rotated every repeat
    order = []
    for i, m in enumerate(mmx):
        order.append(m)
        if peers:
            order.append(peers[i % len(peers)])
    order += [p for p in peers if p not in order]
    recs = {m: [] for m in methods}
    for r in range(args.repeats):
        seq = order[r % len(order):] + order[: r % len(order)]
        for m in seq:
            rec = measure(_spec_of(m, args.n))
            recs[m].append(rec)
            print(f"  repeat {r + 1}/{args.repeats} {m:15s} {rec['time']:7.3f} s  err_fxx {rec['err_fxx']:.3e}  "
                  f"peak {rec['peak_rss_mb']:.0f} MB", flush=True)
    rows = []
    for m in methods:
        rs = recs[m]
        row = {"method": m, "n": args.n, "n_points": rs[0]["n_points"], "order": ORDER, "noise": NOISE,
               "radius": rs[0]["radius"], "mean_neighbors": rs[0]["mean_neighbors"], "repeats": len(rs),
               "time_median": median(rs, "time"), "time_neighbors_median": median(rs, "time_neighbors"),
               "time_weights_median": median(rs, "time_weights"), "time_min": min(x["time"] for x in rs),
               "time_max": max(x["time"] for x in rs), "peak_rss_mb_median": median(rs, "peak_rss_mb"),
               "rss_base_mb": median(rs, "rss_base_mb"), "workers": rs[0].get("workers"),
               "numba": rs[0].get("numba", ""),
               **{k: rs[0][k] for k in ("err_fxx", "err_fxx_interior", "err_lap", "err_lap_interior")},
               "memory": "peak RSS (ru_maxrss) of one subprocess per measurement"}
        rows.append(row)
    if peers:
        ref = {r["method"]: r for r in rows}
        for r in rows:
            if not r["method"].startswith("pycompadre"):
                if "pycompadre" in ref:
                    r["ratio_total_to_pycompadre"] = r["time_median"] / ref["pycompadre"]["time_median"]
                    r["ratio_weights_to_pycompadre"] = r["time_weights_median"] / ref["pycompadre"]["time_median"]
                if "pycompadre_knn" in ref:
                    r["ratio_total_to_pycompadre_knn"] = r["time_median"] / ref["pycompadre_knn"]["time_median"]
    print(f"\n{'method':15s} {'nbrs':>5s} {'total s':>8s} {'weights s':>9s} {'peak MB':>8s} {'err_fxx':>10s} "
          f"{'err_fxx_int':>11s} {'/pc':>6s} {'/pc_knn':>7s}")
    for r in rows:
        ratio = r.get("ratio_total_to_pycompadre", float("nan"))
        ratio2 = r.get("ratio_total_to_pycompadre_knn", float("nan"))
        print(f"{r['method']:15s} {r['mean_neighbors']:5.1f} {r['time_median']:8.3f} {r['time_weights_median']:9.3f} "
              f"{r['peak_rss_mb_median']:8.0f} {r['err_fxx']:10.3e} {r['err_fxx_interior']:11.3e} {ratio:6.3f} "
              f"{ratio2:7.3f}")
    _write(rows, args.out, PEER_COLUMNS, optional=PEER_RATIOS)
    return rows


# 3-D: per order, the mmx runs (the k nearest, or a radius in spacings) and pycompadre with its own
# k-nearest rule (its minimum neighbour count, the basis size, times KNN_EPS_3D per axis)
KNN_EPS_3D = 1.6
METHODS_3D = {
    4: ["lsq_k70", "lsq_k141", "mado_k30", "lsq_s2.6", "mado_s2.1", "pycompadre_knn"],
    5: ["lsq_k110", "lsq_k229", "mado_k30", "lsq_s3.0", "mado_s2.1", "pycompadre_knn"],
}
# pycompadre's peak memory grows with points × neighbours × basis size: at 13,824 points it
# took 1.5 GB (p = 4, 140 neighbours) and 3.2 GB (p = 5, 206); at 64,000 points p = 5 would
# need about 15 GB, so by default the peer runs up to these sizes (--peer-max-points)
PEER_MAX_POINTS = {4: 64_000, 5: 14_000}
COLUMNS_3D = ("method", "dim", "n", "n_points", "order", "noise", "mean_neighbors", "radius_median", "repeats",
              "time_median", "time_min", "time_max", "time_neighbors_median", "time_weights_median",
              "time_compile_median", "peak_rss_mb_median", "rss_base_mb", "ratio_to_pycompadre_knn", "err_lap",
              "err_lap_interior", "err_fxx", "err_fxx_interior", "max_cond", "n_fallback", "workers",
              "loadavg_1min_median", "loadavg_1min_max", "label")


def cmd_derivatives3d(args):
    """3-D build benchmark: lsq and mado at orders 4 and 5 on ``jitter(lattice(n, 3), 0.2)``
    with the k nearest (``lsq_k70``) and with a radius (``lsq_s2.6``: re = 2.6 dx), against
    pycompadre's GMLS with its own k-nearest search (``pycompadre_knn``). Targets f_xx and
    the Laplacian of ``f = sin πx sin πy sin πz``; errors over all points and over the points
    farther than 3.9 dx from every wall. Each measurement is a fresh process; the methods
    alternate (order rotated every repeat); medians over the repeats."""
    from pipeline.peers import have_pycompadre
    peer = have_pycompadre()
    if not peer:
        print("pycompadre is not installed (pip install pycompadre, or the 'peers' extra): "
              "the peer is skipped, only mmx is measured.")
    ns = [int(v) for v in str(args.n).split(",") if v]
    rows = []
    for n in ns:
        for order in [int(v) for v in args.orders.split(",") if v]:
            labels = [m for m in (args.methods.split(",") if args.methods else METHODS_3D[order]) if m]
            cap = args.peer_max_points or PEER_MAX_POINTS.get(order, 64_000)
            if peer and n**3 > cap and any(m.startswith("pycompadre") for m in labels):
                print(f"n={n} p={order}: pycompadre skipped ({n**3} points > {cap}, its memory; --peer-max-points)")
            if not peer or n**3 > cap:
                labels = [m for m in labels if not m.startswith("pycompadre")]
            recs = {m: [] for m in labels}
            for r in range(args.repeats):
                seq = labels[r % len(labels):] + labels[: r % len(labels)]
                for m in seq:
                    spec = {**_spec_of(m, n), "dim": 3, "order": order, "interior": SUPPORT,
                            "knn_eps": KNN_EPS_3D}
                    rec = measure(spec)
                    recs[m].append(rec)
                    print(f"  n={n} p={order} repeat {r + 1}/{args.repeats} {m:15s} {rec['time']:7.3f} s  "
                          f"err_lap {rec['err_lap']:.2e} (interior {rec['err_lap_interior']:.2e})  "
                          f"nbrs {rec['mean_neighbors']:.1f}  peak {rec['peak_rss_mb']:.0f} MB  "
                          f"load {rec['loadavg_start'][0]:.2f}", flush=True)
            pc_time = median(recs["pycompadre_knn"], "time") if "pycompadre_knn" in recs else float("nan")
            for m in labels:
                rs = recs[m]
                rows.append({
                    "method": m, "dim": 3, "n": n, "n_points": rs[0]["n_points"], "order": order, "noise": NOISE,
                    "mean_neighbors": rs[0]["mean_neighbors"], "radius_median": rs[0]["radius"],
                    "repeats": len(rs), "time_median": median(rs, "time"),
                    "time_min": min(x["time"] for x in rs), "time_max": max(x["time"] for x in rs),
                    "time_neighbors_median": median(rs, "time_neighbors"),
                    "time_weights_median": median(rs, "time_weights"),
                    "time_compile_median": median(rs, "time_compile"),
                    "peak_rss_mb_median": median(rs, "peak_rss_mb"), "rss_base_mb": median(rs, "rss_base_mb"),
                    "ratio_to_pycompadre_knn": median(rs, "time") / pc_time,
                    **{k: rs[0][k] for k in ("err_lap", "err_lap_interior", "err_fxx", "err_fxx_interior")},
                    "max_cond": rs[0].get("max_cond", float("nan")), "n_fallback": rs[0].get("n_fallback", 0),
                    "workers": rs[0].get("workers"),
                    "loadavg_1min_median": float(np.median([x["loadavg_start"][0] for x in rs])),
                    "loadavg_1min_max": float(max(max(x["loadavg_start"][0], x["loadavg_end"][0]) for x in rs)),
                    "label": args.label,
                })
    print(f"\n{'n':>3s} {'p':>2s} {'method':15s} {'nbrs':>6s} {'time s':>8s} {'min-max':>15s} {'peak MB':>8s} "
          f"{'err_lap':>9s} {'interior':>9s} {'/pc_knn':>7s} {'load':>5s}")
    for r in rows:
        print(f"{r['n']:3d} {r['order']:2d} {r['method']:15s} {r['mean_neighbors']:6.1f} {r['time_median']:8.3f} "
              f"{r['time_min']:7.2f}-{r['time_max']:<7.2f} {r['peak_rss_mb_median']:8.0f} {r['err_lap']:9.2e} "
              f"{r['err_lap_interior']:9.2e} {r['ratio_to_pycompadre_knn']:7.3f} {r['loadavg_1min_median']:5.2f}")
    _write(rows, args.out, COLUMNS_3D)
    return rows


def _run_copies(cmd, copies, env, out_dirs, cwd):
    """Start ``copies`` processes of ``cmd + [--out dir]`` at once (in ``cwd``: ``python -m``
    puts the working folder first on the path); seconds each took, and the wall time until
    the last finished."""
    t0 = time.perf_counter()
    procs = []
    for d in out_dirs[:copies]:
        procs.append((subprocess.Popen(cmd + ["--out", d], env=env, cwd=cwd, stdout=subprocess.DEVNULL,
                                       stderr=subprocess.PIPE, text=True), time.perf_counter()))
    took = []
    for proc, start in procs:
        _, err = proc.communicate()
        took.append(time.perf_counter() - start)
        if proc.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed (exit {proc.returncode}):\n{err[-3000:]}")
    return took, time.perf_counter() - t0


def _commit(root) -> str:
    try:
        return subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


PAIR_HEAD = ("label", "checkout", "commit", "variant", "repeat", "copies", "wall_s", "each_s", "loadavg_start",
             "loadavg_end")
PAIR_TAIL = ("median_wall_default_s", "median_wall_openblas1_s", "ratio_default_to_openblas1")


def cmd_pair(args):
    """Copies of one sweep at the same time, with and without ``OPENBLAS_NUM_THREADS=1`` set by
    hand, alternating; the wall time until both finished. ``--checkout DIR`` runs another
    checkout of mmx (e.g. the code before a change, ``git archive COMMIT | tar -x -C DIR``)."""
    import shutil
    import tempfile
    spec = str(Path(args.spec).resolve())
    root = str(Path(args.checkout).resolve()) if args.checkout else str(Path(__file__).resolve().parents[2])
    cmd = [sys.executable, "-m", "pipeline.cli", "sweep", spec]
    base = {k: v for k, v in os.environ.items()
            if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "MMX_WORKERS")}
    base["PYTHONPATH"] = root
    variants = {"default": dict(base), "openblas1": {**base, "OPENBLAS_NUM_THREADS": "1"}}
    rows = []
    tmp = Path(tempfile.mkdtemp(prefix="mmx_pair_"))
    try:
        for r in range(args.repeats):
            names = list(variants) if r % 2 == 0 else list(variants)[::-1]
            for name in names:
                dirs = [str(tmp / f"{name}_{r}_{i}") for i in range(args.copies)]
                load0 = _load()
                took, wall = _run_copies(cmd, args.copies, variants[name], dirs, root)
                load1 = _load()
                times = {}
                try:  # per-case time_total of the first copy (the summary of this checkout's format)
                    import xarray as xr
                    with xr.open_dataset(Path(dirs[0]) / "summary.nc") as ds:
                        for m in ds["method"].values:
                            times[f"time_total_{m}"] = float(ds["time_total"].sel({"method": m}))
                            times[f"time_build_{m}"] = float(ds["time_build"].sel({"method": m}))
                except Exception:  # noqa: BLE001 - informative only
                    pass
                rows.append({"label": args.label, "checkout": root, "commit": _commit(root), "variant": name, "repeat": r,
                             "copies": args.copies, "wall_s": wall, "each_s": " ".join(f"{t:.2f}" for t in took),
                             "loadavg_start": load0[0], "loadavg_end": load1[0], **times})
                print(f"  repeat {r + 1}/{args.repeats} {name:9s} {args.copies} copies: {wall:7.2f} s "
                      f"(each {' '.join(f'{t:.1f}' for t in took)})  load {load0[0]:.2f} -> {load1[0]:.2f}", flush=True)
                for d in dirs:
                    shutil.rmtree(d, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    med = {v: float(np.median([x["wall_s"] for x in rows if x["variant"] == v])) for v in variants}
    print(f"median wall time of {args.copies} copies: default {med['default']:.2f} s, "
          f"OPENBLAS_NUM_THREADS=1 {med['openblas1']:.2f} s, ratio {med['default'] / med['openblas1']:.2f} "
          f"(target <= 1.5)")
    for x in rows:
        x["median_wall_default_s"], x["median_wall_openblas1_s"] = med["default"], med["openblas1"]
        x["ratio_default_to_openblas1"] = med["default"] / med["openblas1"]
    if args.out:
        per_case = [k for k in dict.fromkeys(k for x in rows for k in x) if k.startswith(("time_total_", "time_build_"))]
        print(f"appended to {write_csv(args.out, rows, PAIR_HEAD + tuple(per_case) + PAIR_TAIL, append=True)}")
    return rows


# the same case twice in one fresh process: the first pays the one-off compilation (time_compile
# after this change), the second is warm; runs on older checkouts too (run_case only)
WARM_CASES = {
    "3d-mado-p3-n8": {"method": "mado", "dim": 3, "n": 8, "order": 3},
    "3d-lsq-p5-n12": {"method": "lsq", "dim": 3, "n": 12, "order": 5},
    "2d-lsq-p5-n20": {"method": "lsq", "dim": 2, "n": 20, "order": 5},
}
WARM_COLUMNS = ("label", "checkout", "case", "repeat", "time_import", "wall_1", "time_build_1", "time_total_1",
                "time_weights_1", "time_neighbors_1", "time_compile_1", "err_lap", "wall_2", "time_build_2",
                "time_total_2", "time_weights_2", "time_neighbors_2", "time_compile_2", "loadavg_start", "loadavg_end")
_WARM_SCRIPT = """
import json, sys, time
t0 = time.perf_counter()
try:
    from pipeline.cases import run_case
    from pipeline.registry import SCENES
except ImportError:  # a checkout from before the pipeline's split by role
    from pipeline.runner import run_case
    from pipeline.scenes import SCENES
t_import = time.perf_counter() - t0
case = {k: p.default for k, p in SCENES["derivatives"].params.items()}
case.update(json.loads(sys.argv[1]))
out = {"time_import": t_import}
for i in (1, 2):
    t0 = time.perf_counter()
    ds = run_case("derivatives", case)
    out[f"wall_{i}"] = time.perf_counter() - t0
    for k in ("time_build", "time_total", "time_weights", "time_neighbors"):
        out[f"{k}_{i}"] = float(ds[k])
    out[f"time_compile_{i}"] = float(ds.attrs.get("time_compile", float("nan")))
    out["err_lap"] = float(ds["err_lap"])
print(json.dumps(out))
"""


def cmd_warm(args):
    """Each case of :data:`WARM_CASES` twice in one fresh process (``run_case``), ``--repeats``
    processes alternating over the cases: time_build / time_total of the first and the second
    call, and the case attribute time_compile (NaN before it existed)."""
    root = str(Path(args.checkout).resolve()) if args.checkout else str(Path(__file__).resolve().parents[2])
    env = {**os.environ, "PYTHONPATH": root}
    rows = []
    names = [c for c in args.cases.split(",") if c]
    for r in range(args.repeats):
        for name in names:
            load0 = _load()
            proc = subprocess.run([sys.executable, "-c", _WARM_SCRIPT, json.dumps(WARM_CASES[name])], cwd=root,
                                  env=env, capture_output=True, text=True)
            line = [x for x in proc.stdout.splitlines() if x.startswith("{")]
            if proc.returncode != 0 or not line:
                raise RuntimeError(f"warm case {name} failed:\n{proc.stderr[-3000:]}")
            rec = {"label": args.label, "checkout": root, "case": name, "repeat": r, **json.loads(line[-1]),
                   "loadavg_start": load0[0], "loadavg_end": _load()[0]}
            rows.append(rec)
            print(f"  {name:15s} first: build {rec['time_build_1']:7.3f} s total {rec['time_total_1']:7.3f} s "
                  f"compile {rec['time_compile_1']:.3f} s | second: build {rec['time_build_2']:7.3f} s total "
                  f"{rec['time_total_2']:7.3f} s compile {rec['time_compile_2']:.3f} s  load {load0[0]:.2f}", flush=True)
    for name in names:
        rs = [x for x in rows if x["case"] == name]
        print(f"{name:15s} medians: first build {median(rs, 'time_build_1'):.3f} total {median(rs, 'time_total_1'):.3f} "
              f"(compile {median(rs, 'time_compile_1'):.3f}); second build {median(rs, 'time_build_2'):.3f} "
              f"total {median(rs, 'time_total_2'):.3f}")
    if args.out:
        print(f"appended to {write_csv(args.out, rows, WARM_COLUMNS, append=True)}")
    return rows


def _qr_vs_cholesky(repeats):
    """Order 6 on a tight stencil (κ₂ ~ 1e6-1e8): fxx of a degree-6 random polynomial."""
    from mmsph_core import Fallback, FitOptions, fit, jitter, lattice
    from mmsph_core.fields import Polynomial
    n = 20
    pts = jitter(lattice(n, 2), 0.3, 1.0 / n, np.random.default_rng(0))
    P = Polynomial(2, 6, np.random.default_rng(4))
    ref = P.target(pts, "fxx")
    rows = []
    for solver in ("qr", "cholesky"):
        times, op = [], None
        for _ in range(repeats):
            t0 = time.perf_counter()
            op = fit(pts, ["fxx"], 6, neighbors=5.0 / n, fallback=Fallback(cond_max=1e12),
                     options=FitOptions(solver=solver))
            times.append(time.perf_counter() - t0)
        err = float(np.max(np.abs(op.apply("fxx", P(pts)) - ref)) / np.abs(ref).max())
        rows.append({"what": f"solver_{solver}", "n_points": len(pts), "order": 6, "radius_spacings": 5.0,
                     "max_rel_err_fxx": err, "time_median": float(np.median(times)),
                     "cond_median": float(np.median(op.diagnostics.cond)), "cond_max": op.diagnostics.max_cond,
                     "n_fallback": op.diagnostics.n_fallback})
    # the same comparison at the benchmark size: time (and accuracy on sin sin) at p = 5
    return rows


# the rows are of several kinds (first call, builds, targets, solvers): each fills its own columns
CORE_COLUMNS = ("what", "time_median", "n_points", "time_neighbors_median", "time_weights_median",
                "peak_rss_mb_median", "workers", "numba", "err_fxx", "time_fxx_only", "time_all_orders_le_p",
                "n_targets_all", "ratio_all_to_fxx", "order", "radius_spacings", "max_rel_err_fxx", "cond_median",
                "cond_max", "n_fallback", "err_fxx_interior")


def cmd_core(args):
    rows = []
    # first call in a fresh process: numba compile (no cache) / cache load
    from mmsph_core.lsq import compiled
    have_numba = compiled.kernels() is not None
    if have_numba:
        cache_dir = Path(compiled.__file__).parent / "__pycache__"  # numba's cache of mmsph_core/lsq/kernels.py
        stale = list(cache_dir.glob("kernels.*.nb*")) if cache_dir.exists() else []
        for f in stale if args.recompile else []:
            f.unlink()
        rec = measure({"method": "lsq", "n": 12})
        rows.append({"what": "numba_first_call" + ("_compile" if args.recompile else "_cache_load"),
                     "time_median": rec["time_warmup"]})
        print(f"numba first call ({'compile' if args.recompile else 'from cache'}): {rec['time_warmup']:.2f} s")
    for method in ("lsq", "mado"):
        for numba_ in ([True, False] if have_numba else [False]):
            recs = [measure({"method": method, "n": args.n, "numba": numba_}) for _ in range(args.repeats)]
            row = {"what": f"build_{method}" + ("" if numba_ else "_numpy"), "n_points": recs[0]["n_points"],
                   "time_median": median(recs, "time"), "time_neighbors_median": median(recs, "time_neighbors"),
                   "time_weights_median": median(recs, "time_weights"),
                   "peak_rss_mb_median": median(recs, "peak_rss_mb"), "workers": recs[0]["workers"],
                   "numba": recs[0]["numba"], "err_fxx": recs[0].get("err_fxx")}
            rows.append(row)
            print(f"{row['what']:18s} neighbours {row['time_neighbors_median']:.3f} s  weights "
                  f"{row['time_weights_median']:.3f} s  total {row['time_median']:.3f} s  "
                  f"peak {row['peak_rss_mb_median']:.0f} MB  (workers {row['workers']}, numba {row['numba']})")
    # targets: f_xx alone against every derivative of order <= p (alternating, same run)
    from mmsph_core.basis import target_names
    alln = target_names(2, ORDER)
    for method in ("lsq", "mado"):
        a, b = [], []
        for _ in range(args.repeats):
            a.append(measure({"method": method, "n": args.n, "targets": ["fxx"]})["time_weights"])
            b.append(measure({"method": method, "n": args.n, "targets": alln})["time_weights"])
        row = {"what": f"targets_{method}", "time_fxx_only": float(np.median(a)),
               "time_all_orders_le_p": float(np.median(b)), "n_targets_all": len(alln),
               "ratio_all_to_fxx": float(np.median(b) / np.median(a))}
        rows.append(row)
        print(f"{method}: weights for fxx alone {row['time_fxx_only']:.3f} s, for all {len(alln)} derivatives "
              f"{row['time_all_orders_le_p']:.3f} s (x{row['ratio_all_to_fxx']:.2f})")
    for row in _qr_vs_cholesky(args.repeats):
        rows.append(row)
        print(f"{row['what']:16s} max rel err fxx {row['max_rel_err_fxx']:.2e}  time {row['time_median']:.4f} s  "
              f"cond median {row['cond_median']:.1e} max {row['cond_max']:.1e}")
    # QR against Cholesky at the benchmark size (time, accuracy on sin sin)
    for solver in ("qr", "cholesky"):
        recs = [measure({"method": "lsq", "n": args.n, "solver": solver}) for _ in range(args.repeats)]
        rows.append({"what": f"build_lsq_{solver}", "time_weights_median": median(recs, "time_weights"),
                     "err_fxx": recs[0]["err_fxx"], "err_fxx_interior": recs[0]["err_fxx_interior"]})
        print(f"lsq {solver:8s} at n={args.n}: weights {rows[-1]['time_weights_median']:.3f} s  "
              f"err_fxx {recs[0]['err_fxx']:.3e}")
    _write(rows, args.out, CORE_COLUMNS, optional=CORE_COLUMNS[1:])
    return rows


# how `reach` treats each method: mado at its smallest support that fits every point without
# enlargement; lsq at every support, enlarged where it must be (its default)
REACH_POLICY = {"mado": {"fallback": "error", "first_only": True},
                "lsq": {"fallback": "enlarge", "first_only": False}}


# rows per (method, n, support) tried, then one per winner (what = "winner"), each with its own columns
REACH_COLUMNS = ("method", "n", "support", "well_conditioned", "n_fallback", "err_fxx", "time_inprocess", "max_cond",
                 "mean_neighbors", "what", "time_median", "repeats")


def cmd_reach(args):
    """Smallest n at which each method reaches err_fxx <= target, and the build time there.

    mado at its smallest well-conditioned support (the smallest of ``--mado-supports`` that fits
    every point with ``fallback="error"``); lsq at each of ``--lsq-supports`` (with the default
    ``fallback="enlarge"``), the fastest that reaches the target. The winners are then re-timed
    alternately in fresh subprocesses (``--repeats``; total = neighbours + weights).
    """
    from mmsph_core import Fallback, FitError, fit
    from mmsph_core.diagnostics import rel_l2
    rows, first = [], {}
    ns = [int(v) for v in args.ns.split(",")]
    sup_of = {"mado": [float(v) for v in args.mado_supports.split(",")],
              "lsq": [float(v) for v in args.lsq_supports.split(",")]}
    for method in ("mado", "lsq"):
        for n in ns:
            pts = points(n)
            mom, fxx_ex, _ = sinsin(pts)
            hits = []
            for sup in sup_of[method]:
                t0 = time.perf_counter()
                try:
                    op = fit(pts, ["fxx"], ORDER, method, neighbors=sup / n,
                             fallback=Fallback(REACH_POLICY[method]["fallback"]))
                except FitError:
                    rows.append({"method": method, "n": n, "support": sup, "well_conditioned": False})
                    continue
                dt = time.perf_counter() - t0
                err = rel_l2(op.apply("fxx", mom[: op.n_moments]), fxx_ex)
                d = op.diagnostics
                rows.append({"method": method, "n": n, "support": sup, "well_conditioned": d.n_fallback == 0,
                             "n_fallback": d.n_fallback, "err_fxx": err, "time_inprocess": dt,
                             "max_cond": d.max_cond, "mean_neighbors": float(d.n_neighbors.mean())})
                print(f"{method} n={n:4d} support {sup:.2f}: err_fxx {err:.3e}  {dt:6.3f} s  "
                      f"fallback {d.n_fallback}", flush=True)
                if err <= args.target:
                    hits.append(rows[-1])
                if REACH_POLICY[method]["first_only"]:
                    break  # its smallest well-conditioned support only
            if hits:
                first[method] = min(hits, key=lambda r: r["time_inprocess"])
                break
        print(f"{method}: first reaches {args.target:g} at {first.get(method)}")
    if len(first) == 2:
        times = {m: [] for m in first}
        for _ in range(args.repeats):
            for m in ("mado", "lsq"):
                r = first[m]
                times[m].append(measure({"method": m, "n": r["n"], "support": r["support"],
                                         "targets": ["fxx"]})["time"])
        for m in first:
            rows.append({"method": m, "n": first[m]["n"], "support": first[m]["support"], "what": "winner",
                         "err_fxx": first[m]["err_fxx"], "time_median": float(np.median(times[m])),
                         "repeats": args.repeats})
        ratio = np.median(times["mado"]) / np.median(times["lsq"])
        print(f"mado (n={first['mado']['n']}, support {first['mado']['support']}) "
              f"{np.median(times['mado']):.3f} s vs lsq (n={first['lsq']['n']}, support {first['lsq']['support']}) "
              f"{np.median(times['lsq']):.3f} s: ratio mado/lsq {ratio:.2f}")
    _write(rows, args.out, REACH_COLUMNS, optional=REACH_COLUMNS[3:])
    return rows


PROFILE_CASES = {
    "derivatives-lsq": ("derivatives", {"method": "lsq", "n": 320, "h": 1.3, "noise": 0.2, "order": 5, "targets": ["fxx", "lap"]}),
    "derivatives-mado": ("derivatives", {"method": "mado", "n": 320, "h": 1.3, "noise": 0.2, "order": 5, "targets": ["fxx", "lap"]}),
    "convection-mado": ("convection", {"method": "mado", "n": 64, "peclet": 100.0, "moving": True, "dt": 2.5e-4,
                                        "output_times": [0.1, 0.3]}),
}
# (file suffix, function name) of the functions whose inclusive time makes each category
_CATEGORIES = {
    "neighbours": [("neighbors.py", "find_neighbors")],
    "stencils": [("lsq.py", "fit"), ("lsq/driver.py", "fit"), ("sph.py", "sph_operators"), ("grid.py", "fd_operators"), ("grid.py", "ido_operators")],
    "assembly": [("convection.py", "_assemble"), ("model.py", "_assemble")],
    "solve": [("integrators.py", "solve")],
    "apply": [("lsq.py", "apply"), ("operator.py", "apply")],
    "advect": [("convection.py", "advect"), ("model.py", "advect")],
    "io": [("store.py", "write_atomic")],
}


def _profile_one(scene_name: str, params: dict) -> dict:
    """Run one case under cProfile (and write its case file); seconds per category.

    Categories are inclusive times of named functions; the neighbour searches a stencil
    build makes itself are moved from ``stencils`` to ``neighbours``; ``other`` is the rest
    (reference solution, scoring, bookkeeping).
    Works on older checkouts too (it uses only ``run_case`` and ``write_atomic``).
    """
    import cProfile
    import pstats
    import tempfile

    from pipeline.cases import run_case
    from pipeline.registry import SCENES
    from pipeline.store import write_atomic

    scene = SCENES[scene_name]
    case = {k: p.default for k, p in scene.params.items()}
    case.update({k: v for k, v in params.items() if k in scene.params})
    run_case(scene_name, {**case, **({"n": 16} if "n" in case else {}),
                          **({"output_times": [0.001]} if "output_times" in case else {})})  # warm-up
    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    ds = run_case(scene_name, case)
    with tempfile.TemporaryDirectory() as tmp:
        write_atomic(ds, Path(tmp) / "case.nc")
    prof.disable()
    total = time.perf_counter() - t0
    st = pstats.Stats(prof).stats  # {(file, line, func): (cc, nc, tt, ct, callers)}

    def match(key, names):
        return any(key[0].endswith(f) and key[2] == fn for f, fn in names)

    out = {}
    for cat, names in _CATEGORIES.items():
        out[cat] = sum(v[3] for k, v in st.items() if match(k, names))
    builders = _CATEGORIES["stencils"]
    for k, v in st.items():
        callers = v[4]
        if match(k, _CATEGORIES["neighbours"]):
            out["stencils"] -= sum(c[3] for ck, c in callers.items() if match(ck, builders))
    out["other"] = total - sum(out.values())
    out["total"] = total
    return out


PROFILE_COLUMNS = ("label", "case", "repeat", "category", "seconds")


def cmd_profile(args):
    rows = []
    for name in args.cases.split(","):
        scene_name, params = PROFILE_CASES[name]
        for r in range(args.repeats):
            res = _profile_one(scene_name, params)
            for cat, sec in res.items():
                rows.append({"label": args.label, "case": name, "repeat": r, "category": cat, "seconds": round(sec, 4)})
            print(name, args.label, " ".join(f"{k}={v:.2f}" for k, v in res.items()), flush=True)
    print(f"appended to {write_csv(args.out, rows, PROFILE_COLUMNS, append=True)}")


def main(argv=None):
    """``python -m pipeline.bench _one SPEC_JSON``: one measurement in this (fresh) process,
    printed as JSON. The front door is ``mmx bench`` (:mod:`pipeline.cli_bench`)."""
    ap = argparse.ArgumentParser(prog="python -m pipeline.bench", description=main.__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("_one").add_argument("spec")
    args = ap.parse_args(argv)
    print(json.dumps(_one(json.loads(args.spec))), flush=True)
    return 0

