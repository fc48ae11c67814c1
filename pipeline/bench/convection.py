"""``mmx bench convection``: IDO-SPH's time loop against grid IDO's on the same convection problem.

Each case of :data:`CONVECTION_CASES` is a pair of ``convection`` cases, the particle method
and grid IDO (:class:`Pair`), both scored against the same Galerkin reference. A
measurement (:class:`ConvectionRun`) runs one side in a fresh process: a small warm-up case
first (the kernels compiled or loaded, the caches of the process filled), then the case
itself, whose ``time_run`` (the simulation alone: the automatic step's probe included,
the reference and the scoring not) is the time compared. Within a repeat the two sides run
back to back, the particle method first, so the ratio ``time_run / grid time_run`` of a
repeat is measured under one load; the summary gives the medians of the times and of those
ratios over the repeats, with the errors at the last output time (``err_T``, ``err_nu``,
the same in every repeat).
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from pipeline.bench.fresh import load_average, measure
from pipeline.bench.report import median, write_csv

__all__ = ["COLUMNS", "CONVECTION_CASES", "DEFAULT_CASES", "ConvectionRun", "Pair", "overrides", "run"]


class Pair(NamedTuple):
    """One comparison: the parameters both sides share and what each side sets on top."""

    shared: dict
    particles: dict
    grid: dict


CONVECTION_CASES = {
    # U = 10, n = 32, to t = 0.6, every default (IDO-SPH reset every half strain time)
    "u10-defaults": Pair({"peclet": 10.0, "n": 32, "output_times": [0.05, 0.3, 0.6]},
                         {"method": "mado"}, {"method": "ido"}),
    # U = 100, to t = 0.3, defaults; IDO-SPH (reset) at n = 48, grid IDO at n = 32: about equal err_T
    "u100-reset": Pair({"peclet": 100.0, "output_times": [0.05, 0.3]},
                       {"method": "mado", "n": 48}, {"method": "ido", "n": 32}),
    # the reversing flow U = 100, P = 0.04, n = 32, outputs at P/2 and P; IDO-SPH purely
    # Lagrangian (the sector test on)
    "lagrangian-p0.04": Pair({"peclet": 100.0, "n": 32, "period": 0.04, "label": "disk", "time_unit": "period",
                              "output_times": [0.5, 1.0]},
                             {"method": "mado", "regularise": "none"}, {"method": "ido"}),
    # Figs. 2-3: U = 100, n = 32, to t = 0.3; IDO-SPH purely Lagrangian from the lattice
    "fig2_3": Pair({"peclet": 100.0, "n": 32, "order": 5, "output_times": [0.005, 0.01, 0.02, 0.05, 0.3]},
                   {"method": "mado", "remesh": 0.0}, {"method": "ido"}),
}
#: the cases run when none are named (fig2_3 takes minutes)
DEFAULT_CASES = ("u10-defaults", "u100-reset", "lagrangian-p0.04")
SIDES = ("particles", "grid")
_WARM_UP = {"n": 8, "output_times": [0.002]}
COLUMNS = ("label", "case", "side", "method", "n", "repeat", "time_run", "time_total", "time_weights", "time_solve",
           "time_dt", "n_steps", "n_refits", "gmres_iterations", "err_T", "err_nu", "ratio", "loadavg_start",
           "loadavg_end")


def overrides(items) -> dict:
    """``["n=16", "output_times=[0.01]"]`` as ``{"n": 16, "output_times": [0.01]}`` (each value
    read as TOML); a key the convection scene does not have, or a value TOML cannot read,
    is a ``ValueError`` naming it."""
    import tomllib

    from pipeline.registry import SCENES
    from pipeline.spec_values import SpecError, coerce

    params = SCENES["convection"].params
    out = {}
    for item in items:
        key, eq, text = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise ValueError(f"--set {item!r}: give KEY=VALUE, e.g. n=16")
        if key not in params:
            raise ValueError(f"--set {item!r}: the convection scene has no parameter {key!r} (mmx scenes convection)")
        try:
            value = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            raise ValueError(f"--set {item!r}: {text.strip()!r} is not a TOML value (a number, true/false, "
                             f"\"text\", [list])") from None
        try:
            out[key] = coerce(params[key], value, key, None, SCENES["convection"])
        except SpecError as e:
            raise ValueError(f"--set {item!r}: {e}") from None
    return out


def _case(name: str, side: str, overrides=()) -> dict:
    """The full parameters of one side of a case: the scene's defaults, the pair's shared
    ones, the side's, then ``overrides`` (``(key, value)`` pairs)."""
    from pipeline.registry import SCENES

    pair = CONVECTION_CASES[name]
    return dict(SCENES["convection"].case({**pair.shared, **getattr(pair, side), **dict(overrides)}))


@dataclass(frozen=True)
class ConvectionRun:
    """One side (``particles`` or ``grid``) of the case ``case`` of :data:`CONVECTION_CASES`
    (with ``overrides``: ``(key, value)`` pairs on top), after a warm-up, in this process."""

    case: str
    side: str
    overrides: tuple = ()

    def run(self) -> dict:
        from pipeline.cases import run_case

        case = _case(self.case, self.side, self.overrides)
        run_case("convection", {**case, **_WARM_UP, "period": 0.0, "label": False, "time_unit": "absolute"})
        ds = run_case("convection", case)
        out = {k: float(ds[k]) for k in ("time_run", "time_total", "time_weights", "time_solve", "time_dt",
                                         "n_steps", "n_refits", "gmres_iterations")}
        out["err_T"] = float(ds["err_T"].values[-1])
        out["err_nu"] = float(ds["err_nu"].values[-1])
        return out


def run(cases: Sequence[str] = DEFAULT_CASES, repeats: int = 3,
        label: str = "", out: str | Path | None = "results/bench/bench_convection_ratio.csv",
        overrides: dict | None = None) -> list[dict]:
    """``mmx bench convection``: one row per (repeat, case, side), appended to ``out``; the
    particle side's row carries the ratio of its ``time_run`` to the grid side's of the same
    repeat. ``overrides``: parameters set on both sides of every case (e.g. a smaller n)."""
    pairs = tuple(sorted((overrides or {}).items()))
    unknown = [c for c in cases if c not in CONVECTION_CASES]
    if unknown:
        raise ValueError(f"unknown convection case(s) {unknown}: the cases are {', '.join(CONVECTION_CASES)}")
    rows = []
    for r in range(repeats):
        for name in cases:
            got = {}
            for side in SIDES:
                case = _case(name, side, pairs)
                load0 = load_average()
                t0 = time.perf_counter()
                rec = measure(ConvectionRun(name, side, pairs))
                got[side] = rec = {"label": label, "case": name, "side": side, "method": case["method"],
                                   "n": case["n"], "repeat": r, **rec, "ratio": float("nan"),
                                   "loadavg_start": load0[0], "loadavg_end": load_average()[0]}
                print(f"  {name:17s} {side:9s} {case['method']:4s} n = {case['n']:3d}: time_run {rec['time_run']:8.2f} s"
                      f"  err_T {rec['err_T']:.3g}  err_nu {rec['err_nu']:.3g}  (process {time.perf_counter() - t0:.1f} s,"
                      f" load {load0[0]:.2f})", flush=True)
            got["particles"]["ratio"] = got["particles"]["time_run"] / got["grid"]["time_run"]
            rows += [got[s] for s in SIDES]
    for name in cases:
        p = [x for x in rows if x["case"] == name and x["side"] == "particles"]
        g = [x for x in rows if x["case"] == name and x["side"] == "grid"]
        print(f"{name:17s} medians: particles {median(p, 'time_run'):.2f} s (err_T {median(p, 'err_T'):.3g}, "
              f"err_nu {median(p, 'err_nu'):.3g}), grid IDO {median(g, 'time_run'):.2f} s (err_T "
              f"{median(g, 'err_T'):.3g}, err_nu {median(g, 'err_nu'):.3g}); ratio {median(p, 'ratio'):.2f}x "
              f"over {len(p)} repeat(s)")
    if out:
        print(f"appended to {write_csv(out, rows, COLUMNS, append=True)}")
    return rows
