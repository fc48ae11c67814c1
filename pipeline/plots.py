"""Figures drawn from stored summaries only (never from solver objects), Agg backend.

Plotting dispatches on the summary's ``scene`` attribute through :data:`PLOTS`; a scene
registers its figure function with ``@register_plot("<scene>")``. A figure function is
``fn(ds, out_dir, stem) -> list[Path]`` and writes each figure as PNG and PDF.

The ``derivatives`` figures are registered here: error vs N (log-log, one line per
combination of the other swept keys, a reference slope line, and the observed order in
the legend), error vs h when h is swept with more than one value, and the time-against-
error front (:func:`front_figure`, build time of the operators) when n is swept.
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
           "save_figure", "default_figures_dir", "COMMITTED_FIGURES", "PlotError"]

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
    x = np.asarray(x, dtype=float)
    e = np.asarray(err, dtype=float)
    ok = np.isfinite(e) & (e > 0) & np.isfinite(x) & (x > 0)
    x, e = x[ok][-last:], e[ok][-last:]
    if len(x) < 2:
        return float("nan")
    slope = np.polyfit(np.log(x), np.log(e), 1)[0]
    return float(-slope)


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
    coords)`` (default the ``xdim`` values), one line per combination of the other dims,
    the observed order (:func:`observed_order` against ``xdim``) in the legend and a
    dashed reference line ``~ xdim^-p`` with ``p = order_of(variable, line coords)`` or,
    if that is None, the rounded observed order of the first line."""
    ncols = min(2, len(variables))
    nrows = -(-len(variables) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(6.0 * ncols, 4.6 * nrows), squeeze=False)
    for ax in axes.flat[len(variables):]:
        ax.set_visible(False)
    for ax, var in zip(axes.flat, variables):
        da = ds[var]
        varying = {d for d in da.dims if d != xdim and da.sizes[d] > 1}
        ref_drawn = False
        for k, (coords, line) in enumerate(_lines(da, xdim)):
            xs = np.asarray(line[xdim].values, dtype=float)
            ys = np.asarray(line.values, dtype=float)
            if not np.any(np.isfinite(ys) & (ys > 0)):
                continue
            px = x_of(xs, coords) if x_of else xs
            p_obs = observed_order(xs, ys, last)
            label = _label(coords, varying) + (f" (order {p_obs:.2f})" if show_order else "")
            style = ("-", "--", ":", "-.")[(k // 10) % 4]
            # earlier lines wider, so a line hidden under an identical later one still shows
            ax.plot(px, ys, marker="o", ls=style, ms=4, lw=max(1.2, 4.0 - 1.0 * k), label=label)
            if reference and not ref_drawn:
                p_ref = order_of(var, coords) if order_of else None
                how = "expected"
                if p_ref is None and np.isfinite(p_obs):
                    p_ref, how = float(round(p_obs)), "rounded observed"
                if p_ref is not None and p_ref != 0:
                    ok = np.isfinite(ys) & (ys > 0)
                    x0, y0 = xs[ok][-1], ys[ok][-1]
                    yref = 0.5 * y0 * (xs / x0) ** (-p_ref)
                    ax.plot(px, yref, "k--", lw=1, label=f"~ {xdim}^-{p_ref:g} ({how})")
                    ref_drawn = True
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


def front_figure(ds: xr.Dataset, var: str, seconds: str, *, along: str = "n", time_index: int | None = None,
                 xlabel: str = "wall time [s]", title: str = "") -> plt.Figure:
    """Time against error: one line per combination of the swept keys other than ``along``
    (each point one value of ``along``, labelled), error on the y axis, seconds on the x
    axis, both logarithmic; a reader sees which method reaches an accuracy soonest.
    ``time_index`` selects an output time for variables along ``time``."""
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
    ax.set_title(textwrap.shorten(title, 110) + f" (labels: {along})", fontsize=9)
    fig.tight_layout()
    return fig


def _scalar_vars(ds: xr.Dataset, prefix: str = "err_") -> list[str]:
    keys = set(_swept(ds))
    return [str(v) for v in ds.data_vars if str(v).startswith(prefix) and set(ds[v].dims) <= keys]


@register_plot("derivatives")
def derivatives_figures(ds: xr.Dataset, out_dir: Path, stem: str) -> list[Path]:
    """Error vs N = n**dim (if n is swept) and error vs h (if h has > 1 value)."""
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

    written: list[Path] = []
    title = str(ds.attrs.get("description", "")) or stem
    if "n" in ds.dims and ds.sizes["n"] > 1:
        dims = {dim_of({})} if "dim" not in ds.dims else set()
        has_dim = None not in dims
        fig = convergence_figure(
            ds, variables, "n",
            x_of=(lambda n, c: n ** dim_of(c)) if has_dim else None,
            xlabel="number of particles N = n^dim" if has_dim else "particles per side n",
            order_of=order_of, title=title)
        written += save_figure(fig, out_dir, f"{stem}_err_vs_N")
    if "h" in ds.dims and ds.sizes["h"] > 1:
        fig = convergence_figure(ds, variables, "h", xlabel="smoothing length h / spacing",
                                 reference=False, show_order=False, xscale="linear",
                                 title=title)
        written += save_figure(fig, out_dir, f"{stem}_err_vs_h")
    if "n" in ds.dims and ds.sizes["n"] > 1 and "time_build" in ds:
        for var in [v for v in ("err_fxx", "err_lap") if v in ds]:
            fig = front_figure(ds, var, "time_build", xlabel="wall time of building the operators [s]"
                               " (neighbour search + stencils, time_build)", title=title)
            written += save_figure(fig, out_dir, f"{stem}_time_vs_{var}")
    if not written:
        raise PlotError("nothing to plot: sweep n (error vs N) or h with more than one "
                        "value (error vs h)")
    return written
