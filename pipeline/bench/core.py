"""``mmx bench core``: build times of mmx's own least-squares operators, each choice against the other.

In one table (``results/bench/bench_core.csv``), each row a ``what``:

* ``numba_first_call_compile`` / ``_cache_load``: the first fit of a fresh process, with
  numba's cache dropped first (``recompile``) or loaded from it;
* ``build_lsq``, ``build_mado`` (and ``_numpy``): neighbours, weights and total of the
  f_xx and Laplacian operators on ``n²`` jittered points, numba kernels against numpy;
* ``targets_lsq``, ``targets_mado``: the weights for f_xx alone against every derivative of
  order ≤ p (alternating, same run): only the requested targets are solved;
* ``solver_qr``, ``solver_cholesky``: order 6 on a tight stencil (κ₂ ~ 1e6-1e8), the max
  relative error of f_xx on a degree-6 polynomial and the time, in this process;
* ``build_lsq_qr``, ``build_lsq_cholesky``: the same two solvers at the benchmark size
  (time, accuracy on sin sin).

Every build but the solver rows is a :class:`~pipeline.bench.build.Build` in a fresh process;
medians over ``repeats``.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from mmsph_core import Fallback, FitOptions, LeastSquaresSettings, Radius, get_method
from pipeline.bench.build import ORDER, Build, Variant
from pipeline.bench.fresh import measure
from pipeline.bench.report import median, write_csv

__all__ = ["COLUMNS", "qr_against_cholesky", "run"]

# the rows are of several kinds (first call, builds, targets, solvers): each fills its own columns
COLUMNS = ("what", "time_median", "n_points", "time_neighbors_median", "time_weights_median",
           "peak_rss_mb_median", "workers", "numba", "err_fxx", "time_fxx_only", "time_all_orders_le_p",
           "n_targets_all", "ratio_all_to_fxx", "order", "radius_spacings", "max_rel_err_fxx", "cond_median",
           "cond_max", "n_fallback", "err_fxx_interior")


def qr_against_cholesky(repeats: int) -> list[dict]:
    """Order 6 on a tight stencil (κ₂ ~ 1e6-1e8): fxx of a degree-6 random polynomial."""
    from mmsph_core.fields import Polynomial
    from mmsph_core.points import jitter, lattice

    n = 20
    pts = jitter(lattice(n, 2), 0.3, 1.0 / n, np.random.default_rng(0))
    P = Polynomial(2, 6, np.random.default_rng(4))
    ref = P.target(pts, "fxx")
    rows = []
    for solver in ("qr", "cholesky"):
        settings = LeastSquaresSettings(order=6, neighbors=Radius(5.0 / n), fallback=Fallback(cond_max=1e12),
                                 options=FitOptions(solver=solver))
        times, op = [], None
        for _ in range(repeats):
            t0 = time.perf_counter()
            op = get_method("lsq").build(pts, ["fxx"], settings)
            times.append(time.perf_counter() - t0)
        err = float(np.max(np.abs(op.apply("fxx", P(pts)) - ref)) / np.abs(ref).max())
        rows.append({"what": f"solver_{solver}", "n_points": len(pts), "order": 6, "radius_spacings": 5.0,
                     "max_rel_err_fxx": err, "time_median": float(np.median(times)),
                     "cond_median": float(np.median(op.diagnostics.cond)), "cond_max": op.diagnostics.max_cond,
                     "n_fallback": op.diagnostics.n_fallback})
    return rows


def run(n: int = 320, repeats: int = 3, recompile: bool = False, out: str | Path | None = None) -> list[dict]:
    """``mmx bench core``: the rows of the module docstring, written to ``out`` (replaced)."""
    from mmsph_core.basis import target_names
    from mmsph_core.lsq import compiled

    rows = []
    # first call in a fresh process: numba compile (no cache) / cache load
    have_numba = compiled.kernels() is not None
    if have_numba:
        cache_dir = Path(compiled.__file__).parent / "__pycache__"  # numba's cache of mmsph_core/lsq/kernels.py
        stale = list(cache_dir.glob("kernels.*.nb*")) if cache_dir.exists() else []
        for f in stale if recompile else []:
            f.unlink()
        rec = measure(Build(Variant("lsq"), 12))
        rows.append({"what": "numba_first_call" + ("_compile" if recompile else "_cache_load"),
                     "time_median": rec["time_warmup"]})
        print(f"numba first call ({'compile' if recompile else 'from cache'}): {rec['time_warmup']:.2f} s")
    for method in ("lsq", "mado"):
        for numba_ in ([True, False] if have_numba else [False]):
            recs = [measure(Build(Variant(method), n, numba=numba_)) for _ in range(repeats)]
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
    alln = tuple(target_names(2, ORDER))
    for method in ("lsq", "mado"):
        a, b = [], []
        for _ in range(repeats):
            a.append(measure(Build(Variant(method), n, targets=("fxx",)))["time_weights"])
            b.append(measure(Build(Variant(method), n, targets=alln))["time_weights"])
        row = {"what": f"targets_{method}", "time_fxx_only": float(np.median(a)),
               "time_all_orders_le_p": float(np.median(b)), "n_targets_all": len(alln),
               "ratio_all_to_fxx": float(np.median(b) / np.median(a))}
        rows.append(row)
        print(f"{method}: weights for fxx alone {row['time_fxx_only']:.3f} s, for all {len(alln)} derivatives "
              f"{row['time_all_orders_le_p']:.3f} s (x{row['ratio_all_to_fxx']:.2f})")
    for row in qr_against_cholesky(repeats):
        rows.append(row)
        print(f"{row['what']:16s} max rel err fxx {row['max_rel_err_fxx']:.2e}  time {row['time_median']:.4f} s  "
              f"cond median {row['cond_median']:.1e} max {row['cond_max']:.1e}")
    # QR against Cholesky at the benchmark size (time, accuracy on sin sin)
    for solver in ("qr", "cholesky"):
        recs = [measure(Build(Variant("lsq"), n, solver=solver)) for _ in range(repeats)]
        rows.append({"what": f"build_lsq_{solver}", "time_weights_median": median(recs, "time_weights"),
                     "err_fxx": recs[0]["err_fxx"], "err_fxx_interior": recs[0]["err_fxx_interior"]})
        print(f"lsq {solver:8s} at n={n}: weights {rows[-1]['time_weights_median']:.3f} s  "
              f"err_fxx {recs[0]['err_fxx']:.3e}")
    if out:
        print(f"wrote {write_csv(out, rows, COLUMNS, optional=COLUMNS[1:])}")
    return rows
