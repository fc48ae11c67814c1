"""``mmx bench reach``: the smallest n at which lsq and mado reach an f_xx error, and their build times there.

mado at its smallest well-conditioned support (the smallest of ``mado_supports`` that fits
every point with ``Fallback("error")``); lsq at each of ``lsq_supports`` (with the default
``Fallback("enlarge")``), the fastest that reaches the target. The search builds in this
process (``time_inprocess``); the winners are then re-timed alternately in fresh
subprocesses (``repeats``; total = neighbours + weights).
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mmsph_core import Fallback, FitError, LeastSquaresSettings, Radius, get_method
from mmsph_core.diagnostics import rel_l2
from pipeline.bench.build import ORDER, Build, Variant, points, sinsin
from pipeline.bench.fresh import measure
from pipeline.bench.report import write_csv

__all__ = ["COLUMNS", "NS", "MADO", "LSQ", "Policy", "run"]

# rows per (method, n, support) tried, then one per winner (what = "winner"), each with its own columns
COLUMNS = ("method", "n", "support", "well_conditioned", "n_fallback", "err_fxx", "time_inprocess", "max_cond",
           "mean_neighbors", "what", "time_median", "repeats")
NS = (40, 56, 80, 112, 160, 224, 320, 448)


@dataclass(frozen=True)
class Policy:
    """How ``reach`` treats a method (``method``: its registered name).

    Attributes:
        fallback: its ``Fallback`` policy (``"error"``: a support that needs enlarging does not count).
        first_only: only its smallest well-conditioned support is tried at each n.
    """

    method: str
    fallback: str
    first_only: bool


# mado at its smallest support that fits every point without enlargement; lsq at every
# support, enlarged where it must be (its default); the pair the benchmark compares
MADO, LSQ = Policy("mado", "error", first_only=True), Policy("lsq", "enlarge", first_only=False)


def run(target: float = 1e-8, ns: Sequence[int] = NS,
        mado_supports: Sequence[float] = (2.0, 2.2, 2.4, 2.6, 2.8, 3.0, 3.3, 3.6, 3.9),
        lsq_supports: Sequence[float] = (3.0, 3.3, 3.6, 3.9, 4.2, 4.6), repeats: int = 3,
        out: str | Path | None = None) -> list[dict]:
    """``mmx bench reach`` (see the module docstring): the rows of every support tried and
    of the two winners, written to ``out`` (replaced)."""
    rows, first = [], {}
    for policy, supports in ((MADO, list(mado_supports)), (LSQ, list(lsq_supports))):
        method = policy.method
        for n in ns:
            pts = points(n)
            mom, fxx_ex, _ = sinsin(pts)
            hits = []
            for sup in supports:
                settings = LeastSquaresSettings(order=ORDER, neighbors=Radius(sup / n), fallback=Fallback(policy.fallback))
                t0 = time.perf_counter()
                try:
                    op = get_method(method).build(pts, ["fxx"], settings)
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
                if err <= target:
                    hits.append(rows[-1])
                if policy.first_only:
                    break  # its smallest well-conditioned support only
            if hits:
                first[method] = min(hits, key=lambda r: r["time_inprocess"])
                break
        print(f"{method}: first reaches {target:g} at {first.get(method)}")
    if len(first) == 2:
        times = {m: [] for m in first}
        for _ in range(repeats):
            for m in (MADO.method, LSQ.method):
                r = first[m]
                times[m].append(measure(Build(Variant(m, support=r["support"]), r["n"], targets=("fxx",)))["time"])
        for m in first:
            rows.append({"method": m, "n": first[m]["n"], "support": first[m]["support"], "what": "winner",
                         "err_fxx": first[m]["err_fxx"], "time_median": float(np.median(times[m])),
                         "repeats": repeats})
        ratio = np.median(times["mado"]) / np.median(times["lsq"])
        print(f"mado (n={first['mado']['n']}, support {first['mado']['support']}) "
              f"{np.median(times['mado']):.3f} s vs lsq (n={first['lsq']['n']}, support {first['lsq']['support']}) "
              f"{np.median(times['lsq']):.3f} s: ratio mado/lsq {ratio:.2f}")
    if out:
        print(f"wrote {write_csv(out, rows, COLUMNS, optional=COLUMNS[3:])}")
    return rows
