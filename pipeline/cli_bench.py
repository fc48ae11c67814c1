"""``mmx bench``: the benchmarks (time against error, measured), one subcommand each.

The measurements live in :mod:`pipeline.bench`; this module is only their command line.
Every CSV goes to ``results/bench/`` by default (timings are not recomputable, so they are
not stored tables and ``mmx check`` does not read them).
"""
from __future__ import annotations

from types import SimpleNamespace

import typer

bench_app = typer.Typer(
    name="bench",
    help="Benchmarks: build times against errors, the pycompadre peer, threads, warm timings, profiles. "
         "Each measurement runs in a fresh process; medians over --repeats; CSVs to results/bench/.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
    rich_markup_mode=None,
)


def _run(name: str, **args) -> None:
    from pipeline import bench

    try:
        getattr(bench, f"cmd_{name}")(SimpleNamespace(**args))
    except (ValueError, FileNotFoundError) as e:  # a malformed list, a missing spec or checkout
        typer.echo(f"mmx bench {name}: error: {e}", err=True)
        raise typer.Exit(2)


def _positive(value: int) -> int:
    if value < 1:
        raise typer.BadParameter(f"must be at least 1, got {value}")
    return value


REPEATS = dict(callback=_positive, help="fresh processes per measurement (the median is reported)")


@bench_app.command("derivatives")
def derivatives(n: int = typer.Option(320, callback=_positive, help="points per side (n² points)"),
                repeats: int = typer.Option(5, **REPEATS),
                extra_supports: str = typer.Option("3.0", help="more mmx supports besides 3.9 spacings, comma separated"),
                knn: str = typer.Option("27", help="mmx lsq on the k nearest, comma separated"),
                methods: str = typer.Option("", help="exactly these labels instead (lsq, mado, lsq_s3.0, lsq_k27, "
                                                     "lsq_k27_lists, pycompadre, pycompadre_knn)"),
                out: str = typer.Option("results/bench/bench_peer.csv")) -> None:
    """2-D: mmx lsq and mado against pycompadre on the same jittered points (p = 5)."""
    _run("derivatives", n=n, repeats=repeats, extra_supports=extra_supports, knn=knn, methods=methods, out=out)


@bench_app.command("derivatives3d")
def derivatives3d(n: str = typer.Option("24,40", help="points per side, comma separated (40: 64,000 points)"),
                  peer_max_points: int = typer.Option(0, help="run pycompadre only up to this many points "
                                                               "(0: the default per order)"),
                  orders: str = typer.Option("4,5", help="Taylor orders, comma separated"),
                  repeats: int = typer.Option(3, **REPEATS),
                  methods: str = typer.Option("", help="these labels instead of the defaults per order "
                                                       "(lsq_k70: the 70 nearest; mado_s1.9: radius 1.9 dx; "
                                                       "pycompadre_knn)"),
                  label: str = typer.Option("", help="written to the CSV (e.g. 'alone', 'two copies')"),
                  out: str = typer.Option("results/bench/bench_3d.csv")) -> None:
    """3-D: lsq and mado at p = 4 and 5 against pycompadre, k nearest and radius."""
    _run("derivatives3d", n=n, peer_max_points=peer_max_points, orders=orders, repeats=repeats, methods=methods,
         label=label, out=out)


@bench_app.command("pair")
def pair(spec: str = typer.Option("experiments/bench_3d.toml", help="the sweep to run in several copies"),
         copies: int = typer.Option(2, callback=_positive, help="copies started together"),
         repeats: int = typer.Option(5, **REPEATS),
         checkout: str = typer.Option("", help="run the mmx of this folder (default: this checkout)"),
         label: str = typer.Option("", help="written to the CSV (e.g. a commit)"),
         out: str = typer.Option("results/bench/bench_pair.csv", help="appended to")) -> None:
    """Oversubscription: copies of a sweep at once, against OPENBLAS_NUM_THREADS=1 set by hand."""
    _run("pair", spec=spec, copies=copies, repeats=repeats, checkout=checkout, label=label, out=out)


@bench_app.command("warm")
def warm(cases: str = typer.Option("", help="cases, comma separated (default: all of pipeline.bench.WARM_CASES)"),
         repeats: int = typer.Option(3, **REPEATS),
         checkout: str = typer.Option("", help="run the mmx of this folder (default: this checkout)"),
         label: str = typer.Option(""),
         out: str = typer.Option("results/bench/bench_warm.csv", help="appended to")) -> None:
    """The same case twice in one fresh process: the first (compiling) and the warm timings."""
    from pipeline.bench import WARM_CASES

    _run("warm", cases=cases or ",".join(WARM_CASES), repeats=repeats, checkout=checkout, label=label, out=out)


@bench_app.command("core")
def core(n: int = typer.Option(320, callback=_positive, help="points per side"),
         repeats: int = typer.Option(3, **REPEATS),
         recompile: bool = typer.Option(False, help="drop numba's cache first (to time the compile)"),
         out: str = typer.Option("results/bench/bench_core.csv")) -> None:
    """Build times of the lsq and mado operators: numba or numpy, targets, QR against Cholesky."""
    _run("core", n=n, repeats=repeats, recompile=recompile, out=out)


@bench_app.command("reach")
def reach(target: float = typer.Option(1e-8, help="the err_fxx to reach"),
          ns: str = typer.Option("40,56,80,112,160,224,320,448", help="points per side to try, comma separated"),
          mado_supports: str = typer.Option("2.0,2.2,2.4,2.6,2.8,3.0,3.3,3.6,3.9"),
          lsq_supports: str = typer.Option("3.0,3.3,3.6,3.9,4.2,4.6"),
          repeats: int = typer.Option(3, **REPEATS),
          out: str = typer.Option("results/bench/bench_reach.csv")) -> None:
    """The n and support at which lsq and mado first reach an error, and their times there."""
    _run("reach", target=target, ns=ns, mado_supports=mado_supports, lsq_supports=lsq_supports, repeats=repeats,
         out=out)


@bench_app.command("profile")
def profile(cases: str = typer.Option("", help="cases, comma separated (default: all of pipeline.bench.PROFILE_CASES)"),
            label: str = typer.Option("current", help="code version written to the CSV (e.g. a commit)"),
            repeats: int = typer.Option(1, **REPEATS),
            out: str = typer.Option("results/bench/bench_profile.csv")) -> None:
    """Where the time goes (neighbours, stencils, assembly, solve, apply, io) per scene."""
    from pipeline.bench import PROFILE_CASES

    _run("profile", cases=cases or ",".join(PROFILE_CASES), label=label, repeats=repeats, out=out)


@bench_app.command("dask")
def dask(repeats: int = typer.Option(3, **REPEATS),
         workers: int = typer.Option(2, callback=_positive, help="worker processes"),
         n: int = typer.Option(160, callback=_positive, help="particles per side"),
         order: int = typer.Option(6, callback=_positive, help="Taylor order"),
         keep: str = typer.Option("", help="keep the run folders here (default: a temporary folder)")) -> None:
    """An 8-case sweep serial against a local Dask cluster, alternating."""
    from pipeline import bench_dask

    argv = ["--repeats", str(repeats), "--workers", str(workers), "--n", str(n), "--order", str(order)]
    raise typer.Exit(bench_dask.main(argv + (["--keep", keep] if keep else [])))
