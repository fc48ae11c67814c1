"""The peer benchmarks ``mmx bench derivatives`` (2-D) and ``derivatives3d``: mmx's builds against pycompadre's.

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

Each measurement is a :class:`~pipeline.bench.build.Build` in a fresh process (what it
measures: :mod:`pipeline.bench.build`). Methods alternate within each repeat (mmx,
pycompadre, mmx, ...); medians are over the repeats and the ratio mmx/pycompadre is of the
medians of the same run.

``derivatives3d``: lsq and mado at orders 4 and 5 on ``jitter(lattice(n, 3), 0.2)`` with the
k nearest (``lsq_k70``) and with a radius (``lsq_s2.6``: re = 2.6 dx), against pycompadre's
GMLS with its own k-nearest search (``pycompadre_knn``: its minimum neighbour count, the basis
size, times :data:`KNN_EPS_3D`). Targets f_xx and the Laplacian of ``f = sin πx sin πy sin πz``;
errors over all points and over the points farther than 3.9 dx from every wall. The methods
alternate (order rotated every repeat); medians over the repeats.

If pycompadre is not installed the peer rows are skipped with a message (exit status 0).
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pipeline.bench.build import NOISE, ORDER, SUPPORT, Build, Variant
from pipeline.bench.fresh import measure
from pipeline.bench.report import median, write_csv

__all__ = ["COLUMNS_2D", "COLUMNS_3D", "KNN_EPS_3D", "PEER_MAX_POINTS", "VARIANTS_3D", "default_variants_2d",
           "run_2d", "run_3d"]

RATIOS_2D = ("ratio_total_to_pycompadre", "ratio_weights_to_pycompadre", "ratio_total_to_pycompadre_knn")
COLUMNS_2D = ("method", "n", "n_points", "order", "noise", "radius", "mean_neighbors", "repeats", "time_median",
              "time_neighbors_median", "time_weights_median", "time_min", "time_max", "peak_rss_mb_median",
              "rss_base_mb", "workers", "numba", "err_fxx", "err_fxx_interior", "err_lap", "err_lap_interior",
              "memory") + RATIOS_2D
ERRORS = ("err_fxx", "err_fxx_interior", "err_lap", "err_lap_interior")

# 3-D: per order, the mmx runs (the k nearest, or a radius in spacings) and pycompadre with its own
# k-nearest rule (its minimum neighbour count, the basis size, times KNN_EPS_3D per axis)
KNN_EPS_3D = 1.6
VARIANTS_3D = {
    4: (Variant("lsq", k=70), Variant("lsq", k=141), Variant("mado", k=30), Variant("lsq", support=2.6),
        Variant("mado", support=2.1), Variant("pycompadre", own_search=True)),
    5: (Variant("lsq", k=110), Variant("lsq", k=229), Variant("mado", k=30), Variant("lsq", support=3.0),
        Variant("mado", support=2.1), Variant("pycompadre", own_search=True)),
}
# pycompadre's peak memory grows with points × neighbours × basis size: at 13,824 points it
# took 1.5 GB (p = 4, 140 neighbours) and 3.2 GB (p = 5, 206); at 64,000 points p = 5 would
# need about 15 GB, so by default the peer runs up to these sizes (peer_max_points)
PEER_MAX_POINTS = {4: 64_000, 5: 14_000}
COLUMNS_3D = ("method", "dim", "n", "n_points", "order", "noise", "mean_neighbors", "radius_median", "repeats",
              "time_median", "time_min", "time_max", "time_neighbors_median", "time_weights_median",
              "time_compile_median", "peak_rss_mb_median", "rss_base_mb", "ratio_to_pycompadre_knn", "err_lap",
              "err_lap_interior", "err_fxx", "err_fxx_interior", "max_cond", "n_fallback", "workers",
              "loadavg_1min_median", "loadavg_1min_max", "label")


def default_variants_2d(supports: Sequence[float] = (3.0,), knn: Sequence[int] = (27,)) -> list[Variant]:
    """lsq and mado at 3.9 spacings and at each of ``supports``, lsq on each ``knn`` nearest,
    and the two pycompadre runs."""
    return ([Variant("lsq"), Variant("mado")] + [Variant(m, support=s) for s in supports for m in ("lsq", "mado")]
            + [Variant("lsq", k=k) for k in knn] + [Variant("pycompadre"), Variant("pycompadre", own_search=True)])


def _available(variants: Sequence[Variant]) -> list[Variant]:
    """``variants`` without the peer when it is not installed (said once)."""
    from mmsph_core import get_method

    missing = list(dict.fromkeys(v for v in variants if get_method(v.method).unavailable()))
    if missing:
        print(f"{get_method(missing[0].method).unavailable()}: the peer is skipped, only mmx is measured.")
    return [v for v in variants if v not in missing]


def run_2d(n: int = 320, repeats: int = 5, variants: Sequence[Variant] | None = None,
           out: str | Path | None = None) -> list[dict]:
    """``mmx bench derivatives``: each variant (default :func:`default_variants_2d`) built
    ``repeats`` times on ``n²`` points, mmx and pycompadre alternating; one row per variant,
    written to ``out`` (replaced)."""
    variants = _available(default_variants_2d() if variants is None else variants)
    mmx = [v for v in variants if not v.is_peer]
    peers = [v for v in variants if v.is_peer]
    variants = mmx + peers
    if not variants:
        print("nothing to measure")
        return []
    # alternate mmx and pycompadre runs, the order rotated every repeat
    order = []
    for i, v in enumerate(mmx):
        order.append(v)
        if peers:
            order.append(peers[i % len(peers)])
    order += [p for p in peers if p not in order]
    recs = {v: [] for v in variants}
    for r in range(repeats):
        for v in order[r % len(order):] + order[: r % len(order)]:
            rec = measure(Build(v, n))
            recs[v].append(rec)
            print(f"  repeat {r + 1}/{repeats} {v.label:15s} {rec['time']:7.3f} s  err_fxx {rec['err_fxx']:.3e}  "
                  f"peak {rec['peak_rss_mb']:.0f} MB", flush=True)
    rows = []
    for v in variants:
        rs = recs[v]
        rows.append({"method": v.label, "n": n, "n_points": rs[0]["n_points"], "order": ORDER, "noise": NOISE,
                     "radius": rs[0]["radius"], "mean_neighbors": rs[0]["mean_neighbors"], "repeats": len(rs),
                     "time_median": median(rs, "time"), "time_neighbors_median": median(rs, "time_neighbors"),
                     "time_weights_median": median(rs, "time_weights"), "time_min": min(x["time"] for x in rs),
                     "time_max": max(x["time"] for x in rs), "peak_rss_mb_median": median(rs, "peak_rss_mb"),
                     "rss_base_mb": median(rs, "rss_base_mb"), "workers": rs[0].get("workers"),
                     "numba": rs[0].get("numba", ""), **{k: rs[0][k] for k in ERRORS},
                     "memory": "peak RSS (ru_maxrss) of one subprocess per measurement"})
    if peers:
        ref = {r["method"]: r for r in rows}
        for v, r in zip(variants, rows):
            if v.is_peer:
                continue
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
    if out:
        print(f"wrote {write_csv(out, rows, COLUMNS_2D, optional=RATIOS_2D)}")
    return rows


def run_3d(ns: Sequence[int] = (24, 40), orders: Sequence[int] = (4, 5), repeats: int = 3,
           variants: Sequence[Variant] | None = None, peer_max_points: int | None = None, label: str = "",
           out: str | Path | None = None) -> list[dict]:
    """``mmx bench derivatives3d``: for each n and order, each variant (default
    :data:`VARIANTS_3D` of the order) ``repeats`` times, alternating; pycompadre only up to
    ``peer_max_points`` points (default :data:`PEER_MAX_POINTS` of the order). One row per
    (n, order, variant), written to ``out`` (replaced)."""
    candidates = {order: list(VARIANTS_3D[order] if variants is None else variants) for order in orders}
    runnable = set(_available([v for vs in candidates.values() for v in vs]))
    rows = []
    for n in ns:
        for order in orders:
            chosen = [v for v in candidates[order] if v in runnable]
            cap = peer_max_points or PEER_MAX_POINTS.get(order, 64_000)
            if n**3 > cap and any(v.is_peer for v in chosen):
                print(f"n={n} p={order}: pycompadre skipped ({n**3} points > {cap}, its memory; --peer-max-points)")
                chosen = [v for v in chosen if not v.is_peer]
            if not chosen:
                print(f"n={n} p={order}: nothing to measure")
                continue
            recs = {v: [] for v in chosen}
            for r in range(repeats):
                for v in chosen[r % len(chosen):] + chosen[: r % len(chosen)]:
                    rec = measure(Build(v, n, dim=3, order=order, interior=SUPPORT, knn_eps=KNN_EPS_3D))
                    recs[v].append(rec)
                    print(f"  n={n} p={order} repeat {r + 1}/{repeats} {v.label:15s} {rec['time']:7.3f} s  "
                          f"err_lap {rec['err_lap']:.2e} (interior {rec['err_lap_interior']:.2e})  "
                          f"nbrs {rec['mean_neighbors']:.1f}  peak {rec['peak_rss_mb']:.0f} MB  "
                          f"load {rec['loadavg_start'][0]:.2f}", flush=True)
            knn = Variant("pycompadre", own_search=True)
            pc_time = median(recs[knn], "time") if knn in recs else float("nan")
            for v in chosen:
                rs = recs[v]
                rows.append({
                    "method": v.label, "dim": 3, "n": n, "n_points": rs[0]["n_points"], "order": order,
                    "noise": NOISE, "mean_neighbors": rs[0]["mean_neighbors"], "radius_median": rs[0]["radius"],
                    "repeats": len(rs), "time_median": median(rs, "time"),
                    "time_min": min(x["time"] for x in rs), "time_max": max(x["time"] for x in rs),
                    "time_neighbors_median": median(rs, "time_neighbors"),
                    "time_weights_median": median(rs, "time_weights"),
                    "time_compile_median": median(rs, "time_compile"),
                    "peak_rss_mb_median": median(rs, "peak_rss_mb"), "rss_base_mb": median(rs, "rss_base_mb"),
                    "ratio_to_pycompadre_knn": median(rs, "time") / pc_time,
                    **{k: rs[0][k] for k in ERRORS},
                    "max_cond": rs[0].get("max_cond", float("nan")), "n_fallback": rs[0].get("n_fallback", 0),
                    "workers": rs[0].get("workers"),
                    "loadavg_1min_median": float(np.median([x["loadavg_start"][0] for x in rs])),
                    "loadavg_1min_max": float(max(max(x["loadavg_start"][0], x["loadavg_end"][0]) for x in rs)),
                    "label": label,
                })
    print(f"\n{'n':>3s} {'p':>2s} {'method':15s} {'nbrs':>6s} {'time s':>8s} {'min-max':>15s} {'peak MB':>8s} "
          f"{'err_lap':>9s} {'interior':>9s} {'/pc_knn':>7s} {'load':>5s}")
    for r in rows:
        print(f"{r['n']:3d} {r['order']:2d} {r['method']:15s} {r['mean_neighbors']:6.1f} {r['time_median']:8.3f} "
              f"{r['time_min']:7.2f}-{r['time_max']:<7.2f} {r['peak_rss_mb_median']:8.0f} {r['err_lap']:9.2e} "
              f"{r['err_lap_interior']:9.2e} {r['ratio_to_pycompadre_knn']:7.3f} {r['loadavg_1min_median']:5.2f}")
    if out and rows:  # no rows: the file is left as it is
        print(f"wrote {write_csv(out, rows, COLUMNS_3D)}")
    return rows
