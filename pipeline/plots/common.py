"""Building blocks of the figures: observed orders, convergence and time-against-error
panels, saving as PNG and PDF (Agg backend). Figures are drawn from stored summaries only,
never from solver objects."""
from __future__ import annotations

import contextvars
import itertools
import json
import textwrap
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import matplotlib.pyplot as plt
import numpy as np
import xarray as xr


__all__ = ["observed_order", "at_roundoff", "order_text", "Convergence", "convergence_figure", "front_figure",
           "save_figure", "save_figures", "swept_keys", "fixed_params", "scalar_vars", "swept_ticks",
           "Skip", "draw", "skipped_into", "time_text", "time_label"]

#: where :func:`draw` notes the figures it skipped (``"NAME: why"``); None: a warning
_SKIPPED: contextvars.ContextVar[list | None] = contextvars.ContextVar("mmx_skipped_figures", default=None)


class Skip(Exception):
    """Raised by a figure function: this summary cannot give the figure (the reason, in words)."""


@contextmanager
def skipped_into(notes: list) -> Iterator[list]:
    """Within the block, the notes of the figures :func:`draw` skips go to ``notes``."""
    token = _SKIPPED.set(notes)
    try:
        yield notes
    finally:
        _SKIPPED.reset(token)


def draw(figures: dict, name: str, fn: Callable[..., plt.Figure], *args, **kwargs) -> None:
    """``figures[name] = fn(*args, **kwargs)``; a figure that cannot be drawn from the summary
    (:class:`Skip`, or any error of ``fn``) is left out with one note ``"NAME: why"`` (to the
    collector of :func:`skipped_into`, else a warning), so that the other figures are still drawn."""
    before = set(plt.get_fignums())
    try:
        figures[name] = fn(*args, **kwargs)
        return
    except Skip as e:
        why = str(e)
    except Exception as e:  # noqa: BLE001 - one figure must not cost the others
        why = f"it could not be drawn from this summary ({type(e).__name__}: {e})"
    for num in set(plt.get_fignums()) - before:  # the half-drawn figure
        plt.close(num)
    notes = _SKIPPED.get()
    if notes is None:
        warnings.warn(f"figure {name} skipped: {why}", stacklevel=2)
    else:
        notes.append(f"{name}: {why}")


def _in_periods(ds: xr.Dataset) -> bool:
    return fixed_params(ds).get("time_unit") == "period"


def time_text(ds: xr.Dataset, t: float) -> str:
    """``t = 0.05``, or ``t = 0.5 P`` when the summary's times are in periods (``time_unit = "period"``)."""
    return f"t = {t:g} P" if _in_periods(ds) else f"t = {t:g}"


def time_label(ds: xr.Dataset) -> str:
    """The label of a time axis: ``t``, or ``t / P (periods of the reversing flow)``."""
    return "t / P (periods of the reversing flow)" if _in_periods(ds) else "t"


def unit_box_axes(ax, title: str) -> None:
    """A panel of the unit box: equal aspect, [0, 1]², axes x and z, the title small."""
    ax.set_aspect("equal")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_xlabel("x")
    ax.set_ylabel("z")
    ax.set_title(title, fontsize=9)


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
LABEL_FLOOR = 1e-5
"""Where a misclassified area of exactly 0 (a label carried exactly) is drawn on a log axis."""


def label_drawn(err: np.ndarray) -> np.ndarray:
    """Misclassified areas as drawn on a log axis: an exactly carried label (0) at :data:`LABEL_FLOOR`."""
    return np.where(err == 0, LABEL_FLOOR, err)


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


def fixed_params(ds: xr.Dataset) -> dict[str, Any]:
    try:
        return json.loads(ds.attrs.get("fixed_params", "{}"))
    except ValueError:
        return {}


def swept_keys(ds: xr.Dataset) -> list[str]:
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


@dataclass(frozen=True)
class Convergence:
    """How :func:`convergence_figure` draws: the x values of a line (``x_of(xdim values,
    line coords)``, default the values), the x label, the expected order of a variable on
    a line (``order_of(variable, line coords)``), the points an observed order is fitted
    on (``last``), whether to draw reference slopes and observed orders, the x scale and
    the title."""

    x_of: Callable[[np.ndarray, dict[str, Any]], np.ndarray] | None = None
    xlabel: str | None = None
    order_of: Callable[[str, dict], float | None] | None = None
    last: int = 3
    reference: bool = True
    show_order: bool = True
    xscale: str = "log"
    title: str = ""


def convergence_figure(ds: xr.Dataset, variables: Sequence[str], xdim: str, style: Convergence | None = None,
                       **given) -> plt.Figure:
    """One panel per variable (log y; ``style.xscale`` x): value vs ``x_of(xdim values, line
    coords)`` (default the ``xdim`` values), one line per combination of the other dims;
    ``style`` is a :class:`Convergence`, or its fields are ``given`` by name.

    The legend gives each line's observed order (:func:`observed_order` against
    ``xdim``; :func:`order_text`: none when there are too few points, "round-off" for
    errors at round-off level). With ``reference``, each panel gets one dashed black
    reference line ``~ xdim^-p`` per distinct expected order ``p = order_of(variable,
    line coords)`` among its lines, each labelled with its order (and, when a panel has
    several, the lines expecting it), anchored below the last point of the first such
    line not at round-off. If no line has an expected order, one line of the rounded
    observed order of the first line that has one is drawn instead."""
    st = style if style is not None else Convergence(**given)
    if style is not None and given:
        st = replace(style, **given)
    ncols = min(2, len(variables))
    nrows = -(-len(variables) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(6.0 * ncols, 4.6 * nrows), squeeze=False)
    for ax in axes.flat[len(variables):]:
        ax.set_visible(False)
    for ax, var in zip(axes.flat, variables):
        _convergence_panel(ax, ds[var], var, xdim, st)
    if st.title:
        fig.suptitle(st.title)
    fig.tight_layout()
    return fig


def _convergence_panel(ax, da: xr.DataArray, var: str, xdim: str, st: Convergence) -> None:
    """One panel of :func:`convergence_figure`: the lines of ``da`` against ``xdim``."""
    varying = {d for d in da.dims if d != xdim and da.sizes[d] > 1}
    drawn = []  # (label, xs, px, ys, expected order or None, at round-off)
    for k, (coords, line) in enumerate(_lines(da, xdim)):
        xs = np.asarray(line[xdim].values, dtype=float)
        ys = np.asarray(line.values, dtype=float)
        if not np.any(np.isfinite(ys) & (ys > 0)):
            continue
        px = st.x_of(xs, coords) if st.x_of else xs
        name = _label(coords, varying)
        label = name + (order_text(xs, ys, st.last) if st.show_order else "")
        style = ("-", "--", ":", "-.")[(k // 10) % 4]
        # earlier lines wider, so a line hidden under an identical later one still shows
        ax.plot(px, ys, marker="o", ls=style, ms=4, lw=max(1.2, 4.0 - 1.0 * k), label=label)
        expected = st.order_of(var, coords) if (st.order_of and st.reference) else None
        drawn.append((name, xs, px, ys, expected, at_roundoff(xs, ys, st.last)))
    if st.reference:
        _reference_lines(ax, drawn, xdim, st.last)
    ax.set_xscale(st.xscale)
    if st.xscale == "log":
        swept_ticks(ax, [v for item in drawn for v in np.asarray(item[2], dtype=float)])
    ax.set_yscale("log")
    ax.set_xlabel(st.xlabel or xdim)
    units = da.attrs.get("units", "")
    ax.set_ylabel(f"{var}{' [' + units + ']' if units not in ('', '1') else ''}")
    ax.set_title(textwrap.fill(str(da.attrs.get("long_name", var)), 60), fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)


def _tick_text(v: float) -> str:
    """``16``, ``102400``, ``0.5``: a swept value as one writes it."""
    return str(int(round(v))) if abs(v - round(v)) < 1e-9 * max(1.0, abs(v)) else f"{v:g}"


def swept_ticks(ax, values: Sequence[float], *, min_gap: float = 0.12) -> None:
    """Ticks of a logarithmic x axis at the swept values themselves, with plain labels
    (``16  24``, not ``1.6×10¹``), minor tick labels off. Values closer than ``min_gap``
    of the axis's decades (log10 span) to the last kept tick are skipped, so that no two
    labels overlap however many values are swept."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter

    xs = np.unique([v for v in np.asarray(values, dtype=float) if np.isfinite(v) and v > 0])
    if len(xs) == 0:
        return
    span = max(np.log10(xs[-1] / xs[0]), 0.3)
    kept = [xs[0]]
    for v in xs[1:]:
        if np.log10(v / kept[-1]) >= min_gap * span:
            kept.append(v)
    if len(kept) > 1 and np.log10(xs[-1] / kept[-1]) < min_gap * span:
        kept[-1] = xs[-1]  # the finest point is labelled
    else:
        kept = kept if kept[-1] == xs[-1] else kept + [xs[-1]]
    ax.xaxis.set_major_locator(FixedLocator(kept))
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _pos: _tick_text(v)))
    ax.xaxis.set_minor_formatter(NullFormatter())
    if len(xs) == 1 or span <= 0.3:  # one value, or a narrow range: some room either side
        lo, hi = xs[0], xs[-1]
        ax.set_xlim(lo / 10 ** (0.15 if hi > lo else 0.3), hi * 10 ** (0.15 if hi > lo else 0.3))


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
    keys = [k for k in swept_keys(d0) if k in d0.dims and k != along]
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
    ax.set_ylabel(var if time_index is None else f"{var} at {time_text(ds, float(ds['time'].values[time_index]))}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(textwrap.shorten(title or f"{var} against {seconds}", 110)
                 + f" (labels: {along})", fontsize=9)
    fig.tight_layout()
    return fig


def scalar_vars(ds: xr.Dataset, prefix: str = "err_") -> list[str]:
    keys = set(swept_keys(ds))
    return [str(v) for v in ds.data_vars if str(v).startswith(prefix) and set(ds[v].dims) <= keys]


def save_figures(figures: dict[str, plt.Figure], out_dir: Path) -> list[Path]:
    """Save each ``{name: figure}`` as ``name.png`` and ``name.pdf`` (:func:`save_figure`)."""
    written: list[Path] = []
    for name, fig in figures.items():
        written += save_figure(fig, out_dir, name)
    return written
