"""``mmx bench profile``: where the time of a case goes, by category, under cProfile.

Each case of :data:`PROFILE_CASES` runs once small (warm-up), then under cProfile together
with writing its case file; the seconds of each category are the inclusive times of the
functions named in :data:`CATEGORIES` (neighbours, stencils, assembly, solve, apply,
advect, io); the neighbour searches a stencil build makes itself are moved from
``stencils`` to ``neighbours``; ``other`` is the rest (reference solution, scoring,
bookkeeping). The repeats run in this process, one after the other; the rows are appended
to the CSV with the ``label`` of the code version measured.
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

from pipeline.bench.report import write_csv

__all__ = ["CATEGORIES", "COLUMNS", "PROFILE_CASES", "ProfileCase", "profile_case", "run"]


class ProfileCase(NamedTuple):
    """One profiled case: a scene and the parameters that differ from its defaults."""

    scene: str
    params: dict


PROFILE_CASES = {
    "derivatives-lsq": ProfileCase("derivatives", {"method": "lsq", "n": 320, "h": 1.3, "noise": 0.2, "order": 5,
                                                   "targets": ["fxx", "lap"]}),
    "derivatives-mado": ProfileCase("derivatives", {"method": "mado", "n": 320, "h": 1.3, "noise": 0.2, "order": 5,
                                                    "targets": ["fxx", "lap"]}),
    "convection-mado": ProfileCase("convection", {"method": "mado", "n": 64, "peclet": 100.0, "moving": True,
                                                  "dt": 2.5e-4, "output_times": [0.1, 0.3]}),
}
# (file suffix, function name) of the functions whose inclusive time makes each category
CATEGORIES = {
    "neighbours": [("neighbors.py", "find_neighbors")],
    "stencils": [("lsq/driver.py", "fit"), ("sph.py", "sph_operators"), ("grid/fd.py", "fd_operators"),
                 ("grid/ido.py", "ido_operators")],
    "assembly": [("convection/rhs.py", "semi_discrete")],
    "solve": [("linsolve.py", "solve")],
    "apply": [("operator.py", "apply")],
    "advect": [("convection/flow.py", "advect")],
    "io": [("store.py", "write_atomic")],
}
COLUMNS = ("label", "case", "repeat", "category", "seconds")


def profile_case(scene_name: str, params: dict) -> dict:
    """Run one case under cProfile (and write its case file); seconds per category, ``other`` and ``total``."""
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
    for cat, names in CATEGORIES.items():
        out[cat] = sum(v[3] for k, v in st.items() if match(k, names))
    builders = CATEGORIES["stencils"]
    for k, v in st.items():
        callers = v[4]
        if match(k, CATEGORIES["neighbours"]):
            out["stencils"] -= sum(c[3] for ck, c in callers.items() if match(ck, builders))
    out["other"] = total - sum(out.values())
    out["total"] = total
    return out


def run(cases: Sequence[str] = tuple(PROFILE_CASES), label: str = "current", repeats: int = 1,
        out: str | Path = "results/bench/bench_profile.csv") -> list[dict]:
    """``mmx bench profile``: each case ``repeats`` times; one row per (case, repeat, category),
    appended to ``out``."""
    unknown = [c for c in cases if c not in PROFILE_CASES]
    if unknown:
        raise ValueError(f"unknown profile case(s) {unknown}: the cases are {', '.join(PROFILE_CASES)}")
    rows = []
    for name in cases:
        scene_name, params = PROFILE_CASES[name]
        for r in range(repeats):
            res = profile_case(scene_name, params)
            for cat, sec in res.items():
                rows.append({"label": label, "case": name, "repeat": r, "category": cat, "seconds": round(sec, 4)})
            print(name, label, " ".join(f"{k}={v:.2f}" for k, v in res.items()), flush=True)
    print(f"appended to {write_csv(out, rows, COLUMNS, append=True)}")
    return rows
