"""``mmx bench``: the benchmarks (time against error, measured), one subcommand each.

The measurements live in :mod:`pipeline.bench` (one module per family); this module is only
their command line: each subcommand turns its options into typed values (comma-separated
lists into numbers, method labels into :class:`~pipeline.bench.build.Variant`) and calls the
family's ``run`` function. Every CSV goes to ``results/bench/`` by default (timings are not
recomputable, so they are not stored tables and ``mmx check`` does not read them).
"""
from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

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


@contextmanager
def _errors(name: str) -> Iterator[None]:
    """A bad value (a malformed list, an unknown label or case, a missing spec or checkout) is
    one line and exit 2; a failed measurement subprocess one paragraph and exit 1."""
    from pipeline.bench.fresh import MeasurementError

    try:
        yield
    except (ValueError, FileNotFoundError) as e:
        typer.echo(f"mmx bench {name}: error: {e}", err=True)
        raise typer.Exit(2)
    except MeasurementError as e:
        typer.echo(f"mmx bench {name}: {e}", err=True)
        raise typer.Exit(1)


def _list(option: str, text: str, parse: Callable = str, what: str = "") -> tuple:
    """``"a,b"`` as a tuple of ``parse(item)`` (``ValueError`` naming the option and the bad item)."""
    out = []
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        try:
            out.append(parse(item))
        except ValueError:
            raise ValueError(f"{option}: {item!r} is not {what}") from None
    return tuple(out)


def _variants(option: str, text: str) -> tuple:
    """Method labels (``lsq_k27``, ...) as :class:`~pipeline.bench.build.Variant`."""
    from pipeline.bench.build import Variant

    try:
        return tuple(Variant.parse(s.strip()) for s in text.split(",") if s.strip())
    except ValueError as e:
        raise ValueError(f"{option}: {e}") from None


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
    from pipeline.bench import derivatives as family

    with _errors("derivatives"):
        variants = (_variants("--methods", methods) if methods else
                    family.default_variants_2d(_list("--extra-supports", extra_supports, float, "a number"),
                                               _list("--knn", knn, int, "a whole number")))
        family.run_2d(n=n, repeats=repeats, variants=variants, out=out)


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
    from pipeline.bench import derivatives as family

    with _errors("derivatives3d"):
        ns, orders_ = _list("--n", n, int, "a whole number"), _list("--orders", orders, int, "a whole number")
        unknown = [o for o in orders_ if o not in family.VARIANTS_3D and not methods]
        if unknown:
            raise ValueError(f"--orders: no default methods for order {unknown[0]} (there are for "
                             f"{', '.join(map(str, family.VARIANTS_3D))}); give --methods")
        family.run_3d(ns=ns, orders=orders_, repeats=repeats,
                      variants=_variants("--methods", methods) if methods else None,
                      peer_max_points=peer_max_points or None, label=label, out=out)


@bench_app.command("pair")
def pair(spec: str = typer.Option("experiments/bench_3d.toml", help="the sweep to run in several copies"),
         copies: int = typer.Option(2, callback=_positive, help="copies started together"),
         repeats: int = typer.Option(5, **REPEATS),
         checkout: str = typer.Option("", help="run the mmx of this folder (default: this checkout)"),
         label: str = typer.Option("", help="written to the CSV (e.g. a commit)"),
         out: str = typer.Option("results/bench/bench_pair.csv", help="appended to")) -> None:
    """Oversubscription: copies of a sweep at once, against OPENBLAS_NUM_THREADS=1 set by hand."""
    from pipeline.bench import pair as family

    with _errors("pair"):
        family.run(spec=spec, copies=copies, repeats=repeats, checkout=checkout or None, label=label, out=out)


@bench_app.command("warm")
def warm(cases: str = typer.Option("", help="cases, comma separated (default: all of pipeline.bench.warm.WARM_CASES)"),
         repeats: int = typer.Option(3, **REPEATS),
         checkout: str = typer.Option("", help="run the mmx of this folder (default: this checkout)"),
         label: str = typer.Option(""),
         out: str = typer.Option("results/bench/bench_warm.csv", help="appended to")) -> None:
    """The same case twice in one fresh process: the first (compiling) and the warm timings."""
    from pipeline.bench import warm as family

    with _errors("warm"):
        family.run(cases=_list("--cases", cases) or tuple(family.WARM_CASES), repeats=repeats,
                   checkout=checkout or None, label=label, out=out)


@bench_app.command("core")
def core(n: int = typer.Option(320, callback=_positive, help="points per side"),
         repeats: int = typer.Option(3, **REPEATS),
         recompile: bool = typer.Option(False, help="drop numba's cache first (to time the compile)"),
         out: str = typer.Option("results/bench/bench_core.csv")) -> None:
    """Build times of the lsq and mado operators: numba or numpy, targets, QR against Cholesky."""
    from pipeline.bench import core as family

    with _errors("core"):
        family.run(n=n, repeats=repeats, recompile=recompile, out=out)


@bench_app.command("reach")
def reach(target: float = typer.Option(1e-8, help="the err_fxx to reach"),
          ns: str = typer.Option("40,56,80,112,160,224,320,448", help="points per side to try, comma separated"),
          mado_supports: str = typer.Option("2.0,2.2,2.4,2.6,2.8,3.0,3.3,3.6,3.9"),
          lsq_supports: str = typer.Option("3.0,3.3,3.6,3.9,4.2,4.6"),
          repeats: int = typer.Option(3, **REPEATS),
          out: str = typer.Option("results/bench/bench_reach.csv")) -> None:
    """The n and support at which lsq and mado first reach an error, and their times there."""
    from pipeline.bench import reach as family

    with _errors("reach"):
        family.run(target=target, ns=_list("--ns", ns, int, "a whole number"),
                   mado_supports=_list("--mado-supports", mado_supports, float, "a number"),
                   lsq_supports=_list("--lsq-supports", lsq_supports, float, "a number"), repeats=repeats, out=out)


@bench_app.command("profile")
def profile(cases: str = typer.Option("", help="cases, comma separated (default: all of "
                                               "pipeline.bench.profile.PROFILE_CASES)"),
            label: str = typer.Option("current", help="code version written to the CSV (e.g. a commit)"),
            repeats: int = typer.Option(1, **REPEATS),
            out: str = typer.Option("results/bench/bench_profile.csv")) -> None:
    """Where the time goes (neighbours, stencils, assembly, solve, apply, io) per scene."""
    from pipeline.bench import profile as family

    with _errors("profile"):
        family.run(cases=_list("--cases", cases) or tuple(family.PROFILE_CASES), label=label, repeats=repeats,
                   out=out)


@bench_app.command("convection")
def convection(cases: str = typer.Option("", help="cases, comma separated (default: u10-defaults, u100-reset, "
                                                  "lagrangian-p0.04; also fig2_3)"),
               repeats: int = typer.Option(3, **REPEATS),
               label: str = typer.Option("", help="written to the CSV (e.g. a commit)"),
               set_: list[str] = typer.Option([], "--set", help="KEY=VALUE (a TOML value) set on both sides of "
                                                              "every case, e.g. --set n=16; repeatable"),
               out: str = typer.Option("results/bench/bench_convection_ratio.csv", help="appended to")) -> None:
    """IDO-SPH's time loop against grid IDO's: each side in a fresh process, warm, the ratio per repeat."""
    from pipeline.bench import convection as family

    with _errors("convection"):
        chosen = _list("--cases", cases) or family.DEFAULT_CASES
        family.run(cases=chosen, repeats=repeats, label=label, out=out, overrides=family.overrides(set_))


@bench_app.command("dask")
def dask(repeats: int = typer.Option(3, **REPEATS),
         workers: int = typer.Option(2, callback=_positive, help="worker processes"),
         n: int = typer.Option(160, callback=_positive, help="particles per side"),
         order: int = typer.Option(6, callback=_positive, help="Taylor order"),
         keep: str = typer.Option("", help="keep the run folders here (default: a temporary folder)")) -> None:
    """An 8-case sweep serial against a local Dask cluster, alternating."""
    from pipeline.bench import dask_sweep as family

    with _errors("dask"):
        family.run(repeats=repeats, workers=workers, n=n, order=order, keep=keep or None)
