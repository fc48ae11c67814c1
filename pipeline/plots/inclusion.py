"""Figures of the ``inclusion`` scene, drawn from the stored summary alone: ``err_T_max``
against n (log-log) and against the run time ``time_build + time_solve``, one panel per
conductivity k (columns) and per noise (rows: the lattice, jittered points), one line per
method and interface treatment, the grid baseline drawn thick and black."""
from __future__ import annotations

import itertools
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import xarray as xr

from mmsph_core.inclusion import SOLVERS, treatments
from pipeline.plots import register_plot
from pipeline.plots.common import Skip, draw, fixed_params, save_figures, swept_keys, swept_ticks

__all__ = ["inclusion_figure_set", "inclusion_figures", "baseline", "curve_label"]

#: the keys of the panels: columns, rows
COLUMNS, ROWS = "conductivity", "noise"
ERROR = "err_T_max"


def baseline() -> tuple[str, str]:
    """The grid baseline: the core's first lattice solver with its own treatment (fd harmonic)."""
    name = next(name for name, entry in SOLVERS.items() if entry.lattice)
    return name, treatments(name)[0]


def _treatment(method: str, interface: str) -> str:
    """``interface`` as the solve ran it: ``auto`` is the method's own treatment."""
    if interface != "auto" or method not in SOLVERS:
        return interface
    return treatments(method)[0]


def curve_label(method: str, interface: str) -> str:
    """``lsq one-sided``, ``fd harmonic (grid baseline)``, ``mado none``."""
    treatment = _treatment(method, interface)
    text = f"{method} {treatment}"
    return text + " (grid baseline)" if (method, treatment) == baseline() else text


def _values(ds: xr.Dataset, key: str) -> list:
    """The values ``key`` takes in the summary: its coordinate, or its one fixed value."""
    if key in ds.dims:
        return [v.item() for v in ds[key].values]
    fixed = fixed_params(ds)
    return [fixed[key]] if key in fixed else [None]


def _pick(da: xr.DataArray, key: str, value) -> xr.DataArray:
    return da.sel({key: value}) if key in da.dims else da


def _lines(da: xr.DataArray, ds: xr.Dataset, along: str):
    """``(method, interface, other coords, 1-d line along ``along``)`` for every line of ``da``."""
    keys = [k for k in swept_keys(ds) if k in da.dims and k != along]
    for combo in itertools.product(*(range(da.sizes[k]) for k in keys)):
        line = da.isel(dict(zip(keys, combo)))
        coords = {k: line[k].item() for k in keys}
        method = str(coords.pop("method", fixed_params(ds).get("method", "?")))
        interface = str(coords.pop("interface", fixed_params(ds).get("interface", "auto")))
        yield method, interface, coords, line


def _style(method: str, interface: str) -> dict:
    """Colour by method, dashed when untreated, the baseline thick and black."""
    if (method, _treatment(method, interface)) == baseline():
        return {"color": "k", "lw": 2.6, "ls": "-", "zorder": 5}
    names = list(SOLVERS)
    colour = plt.cm.tab10(names.index(method) % 10) if method in names else "grey"
    return {"color": colour, "lw": 1.4, "ls": "--" if interface == "none" else "-", "zorder": 3}


def _panel_title(k, noise) -> str:
    where = "lattice (noise 0)" if not noise else f"jittered, noise {noise:g}"
    return f"k = {k:g}, {where}" if k is not None else where


def _grid(ds: xr.Dataset):
    """The panels: ``(figure, axes, column values, row values)``."""
    cols, rows = _values(ds, COLUMNS), _values(ds, ROWS)
    fig, axes = plt.subplots(len(rows), len(cols), figsize=(4.6 * len(cols), 3.9 * len(rows) + 0.9),
                             squeeze=False, sharey=True)
    return fig, axes, cols, rows


def _legend(fig, axes) -> None:
    handles, labels = {}, []
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in handles:
                handles[lab] = h
                labels.append(lab)
    fig.legend([handles[k] for k in labels], labels, loc="lower center", ncol=min(5, max(1, len(labels))),
               fontsize=7, frameon=False)


def err_vs_n_figure(ds: xr.Dataset, title: str) -> plt.Figure:
    """``err_T_max`` against n, log-log, one panel per k and noise, one legend for all."""
    if ERROR not in ds or "n" not in ds.dims or ds.sizes["n"] < 2:
        raise Skip(f"it needs {ERROR} along a swept n with at least two values")
    fig, axes, cols, rows = _grid(ds)
    for (i, noise), (j, k) in itertools.product(enumerate(rows), enumerate(cols)):
        ax = axes[i, j]
        da = _pick(_pick(ds[ERROR], COLUMNS, k), ROWS, noise)
        ns = np.asarray(ds["n"].values, dtype=float)
        for method, interface, coords, line in _lines(da, ds, "n"):
            ys = np.asarray(line.values, dtype=float)
            if not np.any(np.isfinite(ys) & (ys > 0)):
                continue
            extra = "".join(f", {key}={v}" for key, v in coords.items())
            ax.plot(ns, ys, marker="o", ms=3.5, label=curve_label(method, interface) + extra,
                    **_style(method, interface))
        ax.set_xscale("log")
        ax.set_yscale("log")
        swept_ticks(ax, ns)
        ax.set_xlabel("n (points per side, dx = 1/n)")
        ax.set_title(_panel_title(k, noise), fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_ylabel(f"{ERROR} (largest |T - T_exact|)")
    _legend(fig, axes)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    return fig


def time_vs_err_figure(ds: xr.Dataset, title: str) -> plt.Figure:
    """``err_T_max`` against ``time_build + time_solve`` (log-log), one line per method and
    treatment through its n (the points labelled with n), one panel per k and noise."""
    need = [v for v in (ERROR, "time_build", "time_solve") if v not in ds]
    if need or "n" not in ds.dims:
        raise Skip(f"it needs {', '.join(need) or 'a swept n'}")
    seconds = ds["time_build"] + ds["time_solve"]
    fig, axes, cols, rows = _grid(ds)
    for (i, noise), (j, k) in itertools.product(enumerate(rows), enumerate(cols)):
        ax = axes[i, j]
        err = _pick(_pick(ds[ERROR], COLUMNS, k), ROWS, noise)
        sec = _pick(_pick(seconds, COLUMNS, k), ROWS, noise)
        for (method, interface, coords, e), (_, _, _, s) in zip(_lines(err, ds, "n"), _lines(sec, ds, "n")):
            ys, xs = np.asarray(e.values, dtype=float), np.asarray(s.values, dtype=float)
            ok = np.isfinite(ys) & np.isfinite(xs) & (ys > 0) & (xs > 0)
            if not ok.any():
                continue
            extra = "".join(f", {key}={v}" for key, v in coords.items())
            ax.plot(xs[ok], ys[ok], marker="o", ms=3.5, label=curve_label(method, interface) + extra,
                    **_style(method, interface))
            for x, y, n in zip(xs[ok], ys[ok], np.asarray(ds["n"].values)[ok]):
                ax.annotate(str(n), (x, y), fontsize=5, xytext=(2, 2), textcoords="offset points")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("time_build + time_solve [s]")
        ax.set_title(_panel_title(k, noise), fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_ylabel(ERROR)
    _legend(fig, axes)
    fig.suptitle(title + " (points labelled with n)", fontsize=10)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    return fig


def inclusion_figure_set(ds: xr.Dataset, stem: str) -> dict[str, plt.Figure]:
    """The figures of an ``inclusion`` summary, ``{file name: Figure}``: ``<stem>_err_vs_n``
    and ``<stem>_time_vs_err`` (each skipped, with a note, when the summary cannot give it)."""
    figures: dict[str, plt.Figure] = {}
    name = str(ds.attrs.get("title", stem))
    draw(figures, f"{stem}_err_vs_n", err_vs_n_figure, ds, f"{name}: {ERROR} against n")
    draw(figures, f"{stem}_time_vs_err", time_vs_err_figure, ds, f"{name}: {ERROR} against the run time")
    return figures


@register_plot("inclusion")
def inclusion_figures(ds: xr.Dataset, out_dir: Path, stem: str) -> list[Path]:
    """Draw and save :func:`inclusion_figure_set`."""
    return save_figures(inclusion_figure_set(ds, stem), out_dir)
