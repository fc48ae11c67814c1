"""``mmx bench warm``: the same case twice in one fresh process, the first (compiling) and the warm timings.

Each case of :data:`WARM_CASES` is a ``derivatives`` case run twice by ``run_case`` in one
fresh process (a :class:`WarmCase` task), ``repeats`` processes alternating over the cases:
``time_build`` / ``time_total`` / ``time_weights`` / ``time_neighbors`` of the first and the
second call, the case attribute ``time_compile`` (the one-off compilation the case records
apart) and ``time_import`` (seconds from starting the interpreter until ``run_case`` is
imported). ``checkout`` times another checkout of mmx: its own ``mmx bench warm`` is run
(``python -m pipeline.cli bench warm`` in that folder) and appends to the same CSV.
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from pipeline.bench.fresh import Checkout, load_average, measure, seconds_since_start
from pipeline.bench.report import median, write_csv

__all__ = ["COLUMNS", "WARM_CASES", "WarmCase", "run"]

# the same case twice in one fresh process: the first pays the one-off compilation (recorded
# apart as the case attribute time_compile), the second is warm
WARM_CASES = {
    "3d-mado-p3-n8": {"method": "mado", "dim": 3, "n": 8, "order": 3},
    "3d-lsq-p5-n12": {"method": "lsq", "dim": 3, "n": 12, "order": 5},
    "2d-lsq-p5-n20": {"method": "lsq", "dim": 2, "n": 20, "order": 5},
}
COLUMNS = ("label", "checkout", "case", "repeat", "time_import", "wall_1", "time_build_1", "time_total_1",
           "time_weights_1", "time_neighbors_1", "time_compile_1", "err_lap", "wall_2", "time_build_2",
           "time_total_2", "time_weights_2", "time_neighbors_2", "time_compile_2", "loadavg_start", "loadavg_end")


@dataclass(frozen=True)
class WarmCase:
    """The ``derivatives`` case of :data:`WARM_CASES` named ``case``, twice in this process.

    Attributes:
        case: a key of :data:`WARM_CASES`.
    """

    case: str

    def run(self) -> dict:
        from pipeline.cases import run_case  # imported here: the import is timed
        from pipeline.registry import SCENES

        out = {"time_import": seconds_since_start()}
        case = {k: p.default for k, p in SCENES["derivatives"].params.items()}
        case.update(WARM_CASES[self.case])
        for i in (1, 2):
            t0 = time.perf_counter()
            ds = run_case("derivatives", case)
            out[f"wall_{i}"] = time.perf_counter() - t0
            for k in ("time_build", "time_total", "time_weights", "time_neighbors"):
                out[f"{k}_{i}"] = float(ds[k])
            out[f"time_compile_{i}"] = float(ds.attrs["time_compile"])
            out["err_lap"] = float(ds["err_lap"])
        return out


def run(cases: Sequence[str] = tuple(WARM_CASES), repeats: int = 3, checkout: str | Path | None = None,
        label: str = "", out: str | Path | None = "results/bench/bench_warm.csv") -> list[dict]:
    """``mmx bench warm``: one row per (repeat, case), appended to ``out``. With another
    ``checkout`` that checkout's ``mmx bench warm`` measures (and appends); nothing is returned."""
    unknown = [c for c in cases if c not in WARM_CASES]
    if unknown:
        raise ValueError(f"unknown warm case(s) {unknown}: the cases are {', '.join(WARM_CASES)}")
    there = Checkout.of(checkout)
    if not there.is_this:
        if not out:
            raise ValueError("timing another checkout needs --out (its rows are appended there)")
        there.run("bench", "warm", "--cases", ",".join(cases), "--repeats", str(repeats), "--label", label,
                  "--out", str(Path(out).resolve()), capture=False)
        return []
    rows = []
    for r in range(repeats):
        for name in cases:
            load0 = load_average()
            rec = {"label": label, "checkout": str(there.root), "case": name, "repeat": r,
                   **measure(WarmCase(name)), "loadavg_start": load0[0], "loadavg_end": load_average()[0]}
            rows.append(rec)
            print(f"  {name:15s} first: build {rec['time_build_1']:7.3f} s total {rec['time_total_1']:7.3f} s "
                  f"compile {rec['time_compile_1']:.3f} s | second: build {rec['time_build_2']:7.3f} s total "
                  f"{rec['time_total_2']:7.3f} s compile {rec['time_compile_2']:.3f} s  load {load0[0]:.2f}", flush=True)
    for name in cases:
        rs = [x for x in rows if x["case"] == name]
        print(f"{name:15s} medians: first build {median(rs, 'time_build_1'):.3f} "
              f"total {median(rs, 'time_total_1'):.3f} (compile {median(rs, 'time_compile_1'):.3f}); "
              f"second build {median(rs, 'time_build_2'):.3f} "
              f"total {median(rs, 'time_total_2'):.3f}")
    if out:
        print(f"appended to {write_csv(out, rows, COLUMNS, append=True)}")
    return rows
