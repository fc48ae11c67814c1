"""Figures drawn from stored summaries only (never from solver objects), Agg backend.

Plotting dispatches on the summary's ``scene`` attribute through :data:`PLOTS`; a scene
registers its figure function with ``@register_plot("<scene>")``. A figure function is
``fn(ds, out_dir, stem) -> list[Path]`` and writes each figure as PNG and PDF; the
built-in ones draw through a function returning ``{file name: Figure}``
(:func:`derivatives_figure_set`, :func:`pipeline.plots_convection.convection_figure_set`)
that tests can inspect.

The ``derivatives`` figures are registered here: error vs N (log-log, one line per
combination of the other swept keys, one reference slope line per distinct expected
order, and the observed order in the legend), error vs h when h is swept with more than
one value, and the time-against-error front (:func:`front_figure`, build time of the
operators) when n is swept.
"""
from __future__ import annotations

import itertools
import json
import textwrap
from pathlib import Path
from typing import Any, Callable, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402

from pipeline.store import StoreError, ensure_writable, find_summary, open_summary  # noqa: E402

__all__ = ["PLOTS", "register_plot", "make_figures", "observed_order", "convergence_figure", "front_figure",
           "save_figure", "save_figures", "derivatives_figure_set", "at_roundoff", "order_text",
           "default_figures_dir", "COMMITTED_FIGURES", "PlotError"]

COMMITTED_FIGURES = Path("results") / "figures"
"""The figures committed with the stored results; ``mmx plot DIR --out results/figures``
rewrites them."""
PlotFn = Callable[[xr.Dataset, Path, str], list[Path]]
PLOTS: dict[str, PlotFn] = {}


class PlotError(StoreError):
    """No figures can be drawn for this summary."""


def register_plot(scene: str) -> Callable[[PlotFn], PlotFn]:
    """Decorator: ``@register_plot("convection") def figs(ds, out_dir, stem): ...``."""
    def deco(fn: PlotFn) -> PlotFn:
        PLOTS[scene] = fn
        return fn
    return deco


def default_figures_dir(dir_or_file: str | Path) -> Path:
    """Where :func:`make_figures` writes by default: next to the run, ``DIR/figures/`` for
    a run folder ``DIR`` and ``<folder of the file>/figures/`` for a summary file. The
    committed figures (:data:`COMMITTED_FIGURES`) are rewritten only when asked for."""
    return find_summary(dir_or_file).parent / "figures"


def make_figures(dir_or_file: str | Path, out: str | Path | None = None) -> list[Path]:
    """Draw the figures of a stored summary (run folder or ``.nc`` file) into ``out``
    (default :func:`default_figures_dir`: ``figures/`` next to the summary); returns the
    files written."""
    import pipeline.scenes  # noqa: F401  (scenes may register plots on import)

    ds = open_summary(dir_or_file)
    scene = ds.attrs["scene"]
    fn = PLOTS.get(scene)
    if fn is None:
        raise PlotError(f"no figures are registered for scene {scene!r} "
                        f"(registered: {', '.join(sorted(PLOTS)) or 'none'})")
    folder = ensure_writable(Path(out) if out is not None else default_figures_dir(dir_or_file))
    return fn(ds, folder, str(ds.attrs.get("title", scene)))


def save_figure(fig: plt.Figure, out_dir: Path, name: str) -> list[Path]:
    """Save ``fig`` as ``name.png`` and ``name.pdf``; close it."""
    paths = []
    for ext in ("png", "pdf"):
        p = Path(out_dir) / f"{name}.{ext}"
        fig.savefig(p, dpi=150 if ext == "png" else None, bbox_inches="tight")
        paths.append(p)
    plt.close(fig)
    return paths


def observed_order(x: Sequence[float], err: Sequence[float], last: int = 3) -> float:
    """Observed order ``-s``, where ``s`` is the least-squares slope of ``log err`` against
    ``log x`` over the last ``last`` points with finite positive error (NaN if < 2)."""
    x, e = _fit_points(x, err, last)
    if len(x) < 2:
        return float("nan")
    slope = np.polyfit(np.log(x), np.log(e), 1)[0]
    return float(-slope)


ROUNDOFF = 1e-12
"""Errors at most this large are round-off: their slope is no order of convergence."""
ROUNDOFF_FLOOR = 1e-9
"""Errors that no longer decrease (observed order below 0.5) while this small are taken as
round-off as well (round-off grows like eps / dx^k for a derivative of order k)."""


def _fit_points(x: Sequence[float], err: Sequence[float], last: int) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(x, dtype=float)
    e = np.asarray(err, dtype=float)
    ok = np.isfinite(e) & (e > 0) & np.isfinite(x) & (x > 0)
    return x[ok][-last:], e[ok][-last:]


def at_roundoff(x: Sequence[float], err: Sequence[float], last: int = 3) -> bool:
    """Whether the points :func:`observed_order` fits are at round-off level: all of them
    at most :data:`ROUNDOFF`, or not decreasing (observed order < 0.5) with the smallest
    at most :data:`ROUNDOFF_FLOOR`. A diverging method with large errors is not."""
    xs, es = _fit_points(x, err, last)
    if len(es) == 0:
        return False
    if es.max() <= ROUNDOFF:
        return True
    p = observed_order(x, err, last)
    return bool(np.isfinite(p) and p < 0.5 and es.min() <= ROUNDOFF_FLOOR)


def order_text(x: Sequence[float], err: Sequence[float], last: int = 3) -> str:
    """The legend's note on a line's convergence: ``" (order 4.00)"``, ``" (round-off)"``
    for errors at round-off level (:func:`at_roundoff`), ``""`` when there are too few
    points for an order (never ``"order nan"``)."""
    if at_roundoff(x, err, last):
        return " (round-off)"
    p = observed_order(x, err, last)
    return f" (order {p:.2f})" if np.isfinite(p) else ""


def _fixed(ds: xr.Dataset) -> dict[str, Any]:
    try:
        return json.loads(ds.attrs.get("fixed_params", "{}"))
    except ValueError:
        return {}


def _swept(ds: xr.Dataset) -> list[str]:
    try:
        return list(json.loads(ds.attrs.get("swept_keys", "[]")))
    except ValueError:
        return [d for d in ds.dims]


def _lines(da: xr.DataArray, xdim: str) -> list[tuple[dict[str, Any], xr.DataArray]]:
    """Split ``da`` into 1-d lines along ``xdim``: one per combination of the other dims."""
    others = [d for d in da.dims if d != xdim]
    out = []
    for combo in itertools.product(*(range(da.sizes[d]) for d in others)):
        sel = dict(zip(others, combo))
        line = da.isel(sel)
        coords = {d: line[d].item() for d in others}
        out.append((coords, line))
    return out


def _label(coords: dict[str, Any], varying: set[str]) -> str:
    parts = [f"{k}={v}" for k, v in coords.items() if k in varying]
    return ", ".join(parts) if parts else "all"


def convergence_figure(ds: xr.Dataset, variables: Sequence[str], xdim: str, *,
                       x_of: Callable[[np.ndarray, dict[str, Any]], np.ndarray] | None = None,
                       xlabel: str | None = None, order_of: Callable[[str, dict], float | None]
                       | None = None, last: int = 3, reference: bool = True,
                       show_order: bool = True, xscale: str = "log",
                       title: str = "") -> plt.Figure:
    """One panel per variable (log y; ``xscale`` x): value vs ``x_of(xdim values, line
    coords)`` (default the ``xdim`` values), one line per combination of the other dims.

    The legend gives each line's observed order (:func:`observed_order` against
    ``xdim``; :func:`order_text`: none when there are too few points, "round-off" for
    errors at round-off level). With ``reference``, each panel gets one dashed black
    reference line ``~ xdim^-p`` per distinct expected order ``p = order_of(variable,
    line coords)`` among its lines, each labelled with its order (and, when a panel has
    several, the lines expecting it), anchored below the last point of the first such
    line not at round-off. If no line has an expected order, one line of the rounded
    observed order of the first line that has one is drawn instead."""
    ncols = min(2, len(variables))
    nrows = -(-len(variables) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(6.0 * ncols, 4.6 * nrows), squeeze=False)
    for ax in axes.flat[len(variables):]:
        ax.set_visible(False)
    for ax, var in zip(axes.flat, variables):
        da = ds[var]
        varying = {d for d in da.dims if d != xdim and da.sizes[d] > 1}
        drawn = []  # (label, xs, px, ys, expected order or None, at round-off)
        for k, (coords, line) in enumerate(_lines(da, xdim)):
            xs = np.asarray(line[xdim].values, dtype=float)
            ys = np.asarray(line.values, dtype=float)
            if not np.any(np.isfinite(ys) & (ys > 0)):
                continue
            px = x_of(xs, coords) if x_of else xs
            name = _label(coords, varying)
            label = name + (order_text(xs, ys, last) if show_order else "")
            style = ("-", "--", ":", "-.")[(k // 10) % 4]
            # earlier lines wider, so a line hidden under an identical later one still shows
            ax.plot(px, ys, marker="o", ls=style, ms=4, lw=max(1.2, 4.0 - 1.0 * k), label=label)
            expected = order_of(var, coords) if (order_of and reference) else None
            drawn.append((name, xs, px, ys, expected, at_roundoff(xs, ys, last)))
        if reference:
            _reference_lines(ax, drawn, xdim, last)
        ax.set_xscale(xscale)
        ax.set_yscale("log")
        ax.set_xlabel(xlabel or xdim)
        units = da.attrs.get("units", "")
        ax.set_ylabel(f"{var}{' [' + units + ']' if units not in ('', '1') else ''}")
        ax.set_title(textwrap.fill(str(da.attrs.get("long_name", var)), 60), fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


REFERENCE_STYLES = ("--", "-.", ":", (0, (6, 2, 1, 2, 1, 2)))


def _reference_lines(ax, drawn: list, xdim: str, last: int) -> None:
    """The reference slopes of one panel of :func:`convergence_figure` (see there)."""
    groups: dict[float, list] = {}
    for item in drawn:
        p = item[4]
        if p is not None and np.isfinite(p) and p != 0:
            groups.setdefault(float(p), []).append(item)
    how = "expected"
    if not groups:  # nothing expected: the rounded observed order of the first line
        for item in drawn:
            p_obs = observed_order(item[1], item[3], last)
            if np.isfinite(p_obs) and not item[5] and round(p_obs) != 0:
                groups[float(round(p_obs))] = [item]
                how = "rounded observed"
                break
    for j, (p, items) in enumerate(sorted(groups.items())):
        anchor = next((it for it in items if not it[5]), None)
        if anchor is None:  # every line expecting p is at round-off: no slope to show
            continue
        _, xs, px, ys, _, _ = anchor
        ok = np.isfinite(ys) & (ys > 0)
        x0, y0 = xs[ok][-1], ys[ok][-1]
        label = f"~ {xdim}^-{p:g} ({how}"
        if len(groups) > 1:
            label += ": " + textwrap.shorten("; ".join(it[0] for it in items), 50, placeholder=" ...")
        ax.plot(px, 0.5 * y0 * (xs / x0) ** (-p), color="k", lw=1,
                ls=REFERENCE_STYLES[j % len(REFERENCE_STYLES)], label=label + ")")


def front_figure(ds: xr.Dataset, var: str, seconds: str, *, along: str = "n", time_index: int | None = None,
                 xlabel: str = "wall time [s]", title: str = "") -> plt.Figure:
    """Time against error: one line per combination of the swept keys other than ``along``
    (each point one value of ``along``, labelled), error on the y axis, seconds on the x
    axis, both logarithmic; a reader sees which method reaches an accuracy soonest.
    ``time_index`` selects an output time for variables along ``time``. ``title`` should
    name ``var`` (default ``"<var> against <seconds>"``)."""
    d0 = ds.isel(time=time_index) if time_index is not None and "time" in ds.dims else ds
    fig, ax = plt.subplots(figsize=(7, 4.5))
    keys = [k for k in _swept(d0) if k in d0.dims and k != along]
    for combo in itertools.product(*(range(d0.sizes[k]) for k in keys)):
        d = d0.isel(dict(zip(keys, combo)))
        label = ", ".join(f"{k}={d0[k].values[i].item()}" for k, i in zip(keys, combo)) or "all"
        err = np.atleast_1d(d[var].values).astype(float)
        sec = np.atleast_1d(d[seconds].values).astype(float)
        ok = np.isfinite(err) & np.isfinite(sec) & (err > 0) & (sec > 0)
        if not ok.any():
            continue
        ax.plot(sec[ok], err[ok], marker="o", label=label)
        if along in d.dims:
            for s_, e, v in zip(sec[ok], err[ok], d[along].values[ok]):
                ax.annotate(str(v), (s_, e), fontsize=6, xytext=(2, 2), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(var if time_index is None else f"{var} at t = {float(ds['time'].values[time_index]):g}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(textwrap.shorten(title or f"{var} against {seconds}", 110)
                 + f" (labels: {along})", fontsize=9)
    fig.tight_layout()
    return fig


def _scalar_vars(ds: xr.Dataset, prefix: str = "err_") -> list[str]:
    keys = set(_swept(ds))
    return [str(v) for v in ds.data_vars if str(v).startswith(prefix) and set(ds[v].dims) <= keys]


def save_figures(figures: dict[str, plt.Figure], out_dir: Path) -> list[Path]:
    """Save each ``{name: figure}`` as ``name.png`` and ``name.pdf`` (:func:`save_figure`)."""
    written: list[Path] = []
    for name, fig in figures.items():
        written += save_figure(fig, out_dir, name)
    return written


def derivatives_figure_set(ds: xr.Dataset, stem: str) -> dict[str, plt.Figure]:
    """The figures of a ``derivatives`` summary, ``{file name: Figure}``: error vs N =
    n**dim (if n is swept), error vs h (if h has > 1 value) and, with ``time_build``, the
    front of build time against err_fxx and err_lap."""
    from pipeline.scenes import SCENES

    variables = _scalar_vars(ds)
    if not variables:
        raise PlotError("the summary has no err_* variables along the swept keys")
    fixed = _fixed(ds)
    scene = SCENES.get("derivatives")

    def order_of(var: str, coords: dict) -> float | None:
        if scene is None:
            return None
        case = {**fixed, **coords}
        try:
            return scene.expected_order(case, var)
        except Exception:  # noqa: BLE001 - a reference line is optional
            return None

    def dim_of(coords: dict) -> int | None:
        d = coords.get("dim", fixed.get("dim"))
        return int(d) if d is not None else None

    figures: dict[str, plt.Figure] = {}
    title = str(ds.attrs.get("description", "")) or stem
    if "n" in ds.dims and ds.sizes["n"] > 1:
        dims = {dim_of({})} if "dim" not in ds.dims else set()
        has_dim = None not in dims
        figures[f"{stem}_err_vs_N"] = convergence_figure(
            ds, variables, "n",
            x_of=(lambda n, c: n ** dim_of(c)) if has_dim else None,
            xlabel="number of particles N = n^dim" if has_dim else "particles per side n",
            order_of=order_of, title=title)
    if "h" in ds.dims and ds.sizes["h"] > 1:
        figures[f"{stem}_err_vs_h"] = convergence_figure(
            ds, variables, "h", xlabel="smoothing length h / spacing", reference=False,
            show_order=False, xscale="linear", title=title)
    if "n" in ds.dims and ds.sizes["n"] > 1 and "time_build" in ds:
        for var in [v for v in ("err_fxx", "err_lap") if v in ds]:
            # the spec's description names what the spec is about (often one target);
            # this figure shows one variable, so its title names that one
            figures[f"{stem}_time_vs_{var}"] = front_figure(
                ds, var, "time_build",
                xlabel="wall time of building the operators [s] (neighbour search + "
                       "stencils, time_build)",
                title=f"{stem}: {var} against build time")
    if not figures:
        raise PlotError("nothing to plot: sweep n (error vs N) or h with more than one "
                        "value (error vs h)")
    return figures


@register_plot("derivatives")
def derivatives_figures(ds: xr.Dataset, out_dir: Path, stem: str) -> list[Path]:
    """Draw and save :func:`derivatives_figure_set`."""
    return save_figures(derivatives_figure_set(ds, stem), out_dir)
