"""``mmx bench pair``: oversubscription, copies of one sweep at once with and without ``OPENBLAS_NUM_THREADS=1``.

``copies`` runs of ``mmx sweep SPEC`` are started together, with the environment as it is
("default", the thread settings below removed) and with ``OPENBLAS_NUM_THREADS=1`` set by
hand ("openblas1"), alternating over ``repeats``; the wall time until the last copy
finished, the seconds of each, and the per-method ``time_total`` / ``time_build`` of the
first copy's summary. ``checkout`` runs the sweeps of another checkout of mmx (e.g. the code
before a change, ``git archive COMMIT | tar -x -C DIR``) through its own command line.
"""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from pipeline.bench.fresh import Checkout, load_average, run_together
from pipeline.bench.report import write_csv

__all__ = ["HEAD", "TAIL", "run"]

HEAD = ("label", "checkout", "commit", "variant", "repeat", "copies", "wall_s", "each_s", "loadavg_start",
        "loadavg_end")
# between HEAD and TAIL: time_total_<method>, time_build_<method> per method of the sweep
TAIL = ("median_wall_default_s", "median_wall_openblas1_s", "ratio_default_to_openblas1")
_THREAD_SETTINGS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "MMX_WORKERS")


def _case_times(summary: Path) -> dict:
    """``time_total_<m>`` and ``time_build_<m>`` per method of a sweep's summary (none if it
    does not sweep the method)."""
    import xarray as xr

    with xr.open_dataset(summary) as ds:
        if "method" not in ds.dims:
            return {}
        times = {}
        for m in ds["method"].values:
            times[f"time_total_{m}"] = float(ds["time_total"].sel({"method": m}))
            times[f"time_build_{m}"] = float(ds["time_build"].sel({"method": m}))
        return times


def run(spec: str | Path = "experiments/bench_3d.toml", copies: int = 2, repeats: int = 5,
        checkout: str | Path | None = None, label: str = "",
        out: str | Path | None = "results/bench/bench_pair.csv") -> list[dict]:
    """``mmx bench pair``: one row per (repeat, variant), appended to ``out``."""
    spec = Path(spec).resolve()
    if not spec.is_file():
        raise FileNotFoundError(f"no spec {spec}")
    there = Checkout.of(checkout)
    base = there.env({k: v for k, v in os.environ.items() if k not in _THREAD_SETTINGS})
    variants = {"default": base, "openblas1": {**base, "OPENBLAS_NUM_THREADS": "1"}}
    commit = there.commit()
    rows = []
    tmp = Path(tempfile.mkdtemp(prefix="mmx_pair_"))
    try:
        for r in range(repeats):
            names = list(variants) if r % 2 == 0 else list(variants)[::-1]
            for name in names:
                dirs = [tmp / f"{name}_{r}_{i}" for i in range(copies)]
                load0 = load_average()
                took, wall = run_together(there, [["sweep", spec, "--out", d] for d in dirs], variants[name])
                load1 = load_average()
                rows.append({"label": label, "checkout": str(there.root), "commit": commit, "variant": name,
                             "repeat": r, "copies": copies, "wall_s": wall,
                             "each_s": " ".join(f"{t:.2f}" for t in took), "loadavg_start": load0[0],
                             "loadavg_end": load1[0], **_case_times(dirs[0] / "summary.nc")})
                print(f"  repeat {r + 1}/{repeats} {name:9s} {copies} copies: {wall:7.2f} s "
                      f"(each {' '.join(f'{t:.1f}' for t in took)})  load {load0[0]:.2f} -> {load1[0]:.2f}", flush=True)
                for d in dirs:
                    shutil.rmtree(d, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    med = {v: float(np.median([x["wall_s"] for x in rows if x["variant"] == v])) for v in variants}
    print(f"median wall time of {copies} copies: default {med['default']:.2f} s, "
          f"OPENBLAS_NUM_THREADS=1 {med['openblas1']:.2f} s, ratio {med['default'] / med['openblas1']:.2f} "
          f"(target <= 1.5)")
    for x in rows:
        x["median_wall_default_s"], x["median_wall_openblas1_s"] = med["default"], med["openblas1"]
        x["ratio_default_to_openblas1"] = med["default"] / med["openblas1"]
    if out:
        per_case = tuple(k for k in dict.fromkeys(k for x in rows for k in x) if k not in HEAD + TAIL)
        print(f"appended to {write_csv(out, rows, HEAD + per_case + TAIL, append=True)}")
    return rows
