"""Speed-up of ``mmx sweep --workers K`` against the serial sweep (a measurement, not a test).

Runs an 8-case ``derivatives`` sweep (method lsq/mado x 4 jitter seeds, n = 160 per side,
Taylor order 6: each case about 1-3 s) as ``mmx sweep`` subprocesses into fresh run folders, serial and
with ``--workers K`` alternately, and prints the wall-clock time of each run (including
interpreter start and, for ``--workers``, starting the local cluster), the medians and
their ratio. It also checks that both give the same summary (timings aside) and
reports how many cores are free (other work on the machine makes the ratio meaningless)::

    mmx bench dask [--repeats 3] [--workers 2] [--n 160] [--keep DIR]
"""
from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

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


def _sweep(spec: Path, out: Path, extra: list[str]) -> float:
    cmd = [sys.executable, "-m", "pipeline.cli", "sweep", str(spec), "--out", str(out), *extra]
    # the local cluster's scratch space goes next to the runs, not into /tmp
    env = {"DASK_TEMPORARY_DIRECTORY": str(out.parent / "dask-scratch"), **os.environ}
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, env=env)
    elapsed = time.perf_counter() - t0
    if res.returncode != 0:
        sys.exit(f"bench_dask: {' '.join(cmd)} failed ({res.returncode}):\n{res.stderr}")
    return elapsed


_SPIN = "import time; t = time.perf_counter(); sum(range(30_000_000)); print(time.perf_counter() - t)"


def _free_cores(k: int) -> float:
    """How many of ``k`` CPU-bound processes run at full speed side by side right now
    (k if the machine is idle; less if other work competes for the cores)."""
    def spin(n: int) -> float:
        procs = [subprocess.Popen([sys.executable, "-c", _SPIN], stdout=subprocess.PIPE,
                                  text=True) for _ in range(n)]
        return max(float(p.communicate()[0]) for p in procs)

    one = spin(1)
    return k * one / spin(k)


def _comparable(path: Path):
    import xarray as xr

    from pipeline.registry import SCENES

    ds = xr.load_dataset(path)
    scene = SCENES[ds.attrs["scene"]]
    ds = ds.drop_vars([v for v in ds.data_vars
                       if (m := scene.meta(str(v))) is not None and m.timing])
    ds.attrs.pop("date", None)
    return ds


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline.bench_dask", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3, help="runs of each mode (default 3)")
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--n", type=int, default=160, help="particles per side (default 160)")
    ap.add_argument("--order", type=int, default=6, help="Taylor order (default 6)")
    ap.add_argument("--keep", type=Path, default=None,
                    help="keep the run folders here (default: a temporary folder)")
    args = ap.parse_args(argv)
    if args.repeats < 1 or args.workers < 1:
        ap.error("--repeats and --workers must be >= 1")

    import xarray as xr

    base = Path(tempfile.mkdtemp(prefix="mmx-bench-")) if args.keep is None else args.keep
    base.mkdir(parents=True, exist_ok=True)
    try:
        spec = base / "bench_dask.toml"
        spec.write_text(SPEC.format(n=args.n, order=args.order))
        modes = {"serial": [], f"--workers {args.workers}": []}
        extra = {"serial": [], f"--workers {args.workers}": ["--workers", str(args.workers)]}
        print(f"8 cases (lsq/mado x 4 seeds, n = {args.n}, order {args.order}); "
              f"{args.repeats} runs per mode, alternating")
        print(f"free cores now: {_free_cores(args.workers):.2f} of {args.workers} (CPU-bound "
              "processes side by side at full speed)", flush=True)
        for r in range(args.repeats):
            order = list(modes) if r % 2 == 0 else list(modes)[::-1]
            for mode in order:
                out = base / f"{mode.strip('-').replace(' ', '')}_{r}"
                shutil.rmtree(out, ignore_errors=True)
                t = _sweep(spec, out, extra[mode])
                modes[mode].append(t)
                print(f"  run {r + 1} {mode:>12}: {t:6.2f} s", flush=True)
        cpu = [float(xr.load_dataset(base / f"serial_{r}" / "summary.nc")["time_total"].sum())
               for r in range(args.repeats)]
        same = [_comparable(base / f"serial_{r}" / "summary.nc").identical(
                    _comparable(base / f"workers{args.workers}_{r}" / "summary.nc"))
                for r in range(args.repeats)]
        med = {m: statistics.median(ts) for m, ts in modes.items()}
        s, d = med["serial"], med[f"--workers {args.workers}"]
        print(f"median of the serial runs' summed per-case time_total: "
              f"{statistics.median(cpu):.2f} s")
        print(f"median serial: {s:.2f} s, median --workers {args.workers}: {d:.2f} s, "
              f"speed-up {s / d:.2f}x")
        print(f"free cores at the end: {_free_cores(args.workers):.2f} of {args.workers}")
        print("summary of each --workers run identical to that of the serial run next to it "
              f"(timings aside): {', '.join('yes' if x else 'NO' for x in same)}")
    finally:
        if args.keep is None:
            shutil.rmtree(base, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
