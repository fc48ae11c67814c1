"""``mmx bench dask``: speed-up of ``mmx sweep --workers K`` against the serial sweep (a measurement, not a test).

Runs an 8-case ``derivatives`` sweep (method lsq/mado x 4 jitter seeds, n = 160 per side,
Taylor order 6: each case about 1-3 s) as ``mmx sweep`` subprocesses into fresh run folders, serial and
with ``--workers K`` alternately, and prints the wall-clock time of each run (including
interpreter start and, for ``--workers``, starting the local cluster), the medians and
their ratio. It also checks that both give the same summary (timings aside) and
reports how many cores are free (other work on the machine makes the ratio meaningless)::

    mmx bench dask [--repeats 3] [--workers 2] [--n 160] [--keep DIR]

It prints its results and writes no CSV.
"""
from __future__ import annotations

import shutil
import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from pipeline.bench.fresh import Checkout, measure_together

__all__ = ["Spin", "free_cores", "run"]

# the sweep: data of a spec file (TOML), written into the run folder
SPEC = """\
name = "bench_dask"
scene = "derivatives"
description = "8 cases for timing mmx sweep --workers against the serial sweep"
[sweep]
method = ["lsq", "mado"]
seed = [0, 1, 2, 3]
[params]
n = {n}
order = {order}
"""


@dataclass(frozen=True)
class Spin:
    """A CPU-bound loop in a fresh process: its seconds (full speed on a free core)."""

    count: int = 30_000_000

    def run(self) -> dict:
        t = time.perf_counter()
        sum(range(self.count))
        return {"seconds": time.perf_counter() - t}


def free_cores(k: int) -> float:
    """How many of ``k`` CPU-bound processes run at full speed side by side right now
    (k if the machine is idle; less if other work competes for the cores)."""
    def spin(n: int) -> float:
        return max(rec["seconds"] for rec in measure_together([Spin()] * n))

    one = spin(1)
    return k * one / spin(k)


def _sweep(spec: Path, out: Path, extra: list[str]) -> float:
    here = Checkout.of(None)
    env = here.env()
    env.setdefault("DASK_TEMPORARY_DIRECTORY", str(out.parent / "dask-scratch"))  # next to the runs, not in /tmp
    t0 = time.perf_counter()
    here.run("sweep", spec, "--out", out, *extra, env=env)
    return time.perf_counter() - t0


def _comparable(path: Path):
    import xarray as xr

    from pipeline.registry import SCENES

    ds = xr.load_dataset(path)
    scene = SCENES[ds.attrs["scene"]]
    ds = ds.drop_vars([v for v in ds.data_vars
                       if (m := scene.meta(str(v))) is not None and m.timing])
    ds.attrs.pop("date", None)
    return ds


def run(repeats: int = 3, workers: int = 2, n: int = 160, order: int = 6, keep: str | Path | None = None) -> list[dict]:
    """``mmx bench dask``: one row per run (mode, repeat, seconds); the summary is printed."""
    import xarray as xr

    if repeats < 1 or workers < 1:
        raise ValueError("repeats and workers must be >= 1")
    base = Path(tempfile.mkdtemp(prefix="mmx-bench-")) if not keep else Path(keep).resolve()
    base.mkdir(parents=True, exist_ok=True)
    rows = []
    try:
        spec = base / "bench_dask.toml"
        spec.write_text(SPEC.format(n=n, order=order))
        modes = {"serial": [], f"--workers {workers}": []}
        extra = {"serial": [], f"--workers {workers}": ["--workers", str(workers)]}
        print(f"8 cases (lsq/mado x 4 seeds, n = {n}, order {order}); "
              f"{repeats} runs per mode, alternating")
        print(f"free cores now: {free_cores(workers):.2f} of {workers} (CPU-bound "
              "processes side by side at full speed)", flush=True)
        for r in range(repeats):
            order_ = list(modes) if r % 2 == 0 else list(modes)[::-1]
            for mode in order_:
                out = base / f"{mode.strip('-').replace(' ', '')}_{r}"
                shutil.rmtree(out, ignore_errors=True)
                t = _sweep(spec, out, extra[mode])
                modes[mode].append(t)
                rows.append({"mode": mode, "repeat": r, "seconds": t})
                print(f"  run {r + 1} {mode:>12}: {t:6.2f} s", flush=True)
        cpu = [float(xr.load_dataset(base / f"serial_{r}" / "summary.nc")["time_total"].sum())
               for r in range(repeats)]
        same = [_comparable(base / f"serial_{r}" / "summary.nc").identical(
                    _comparable(base / f"workers{workers}_{r}" / "summary.nc"))
                for r in range(repeats)]
        med = {m: statistics.median(ts) for m, ts in modes.items()}
        s, d = med["serial"], med[f"--workers {workers}"]
        print(f"median of the serial runs' summed per-case time_total: "
              f"{statistics.median(cpu):.2f} s")
        print(f"median serial: {s:.2f} s, median --workers {workers}: {d:.2f} s, "
              f"speed-up {s / d:.2f}x")
        print(f"free cores at the end: {free_cores(workers):.2f} of {workers}")
        print("summary of each --workers run identical to that of the serial run next to it "
              f"(timings aside): {', '.join('yes' if x else 'NO' for x in same)}")
    finally:
        if not keep:
            shutil.rmtree(base, ignore_errors=True)
    return rows
