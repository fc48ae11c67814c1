"""Figures of the ``stability`` scene, drawn from the stored summary alone: one panel per
measure (err_lap, max_real_eig, dt_pred/dx², max_cond) against the swept keys."""
from __future__ import annotations

import itertools
from pathlib import Path

import matplotlib.pyplot as plt
import matplotlib.ticker
import numpy as np
import xarray as xr

from pipeline.plots import register_plot
from pipeline.plots.common import save_figure, swept_keys

__all__ = ["stability_figures"]


NUMERIC_X = ("hyperviscosity", "order", "n", "h", "noise", "support")


@register_plot("stability")
def stability_figures(ds: xr.Dataset, out_dir: Path, stem: str) -> list[Path]:
    """One panel per measure (err_lap, max_real_eig, dt_pred/dx², max_cond), panels sharing
    the x axis. If a numeric key (hyperviscosity, order, n, h, noise, support) is swept with
    more than two values it is the x axis and every other combination (method first) is a
    line; otherwise the combinations are a categorical x axis and each method a marker set."""
    measures = [v for v in ("err_lap", "max_real_eig", "dt_pred_dx2", "max_cond") if v in ds]
    swept = [k for k in swept_keys(ds) if k in ds.dims]
    xkey = next((k for k in NUMERIC_X if k in swept and ds.sizes[k] > 2), None)
    if xkey is not None:
        others = [k for k in swept if k != xkey]
        combos = list(itertools.product(*(range(ds.sizes[k]) for k in others)))
        xs = np.asarray(ds[xkey].values, dtype=float)
        fig, axes = plt.subplots(len(measures), 1, figsize=(8, 2.4 * len(measures) + 1), sharex=True, squeeze=False)
        colors = plt.cm.tab20(np.arange(len(combos)) % 20) if len(combos) > 10 else [None] * len(combos)
        styles = ["-", "--", ":", "-."]
        for ax, var in zip(axes[:, 0], measures):
            for j, c in enumerate(combos):
                d = ds[var].isel(dict(zip(others, c))) if others else ds[var]
                label = ", ".join(f"{k}={ds[k].values[i].item()}" for k, i in zip(others, c)) or var
                ax.plot(xs, np.asarray(d.values, dtype=float), marker="o", ms=3, label=label, color=colors[j],
                        ls=styles[(c[0] if c else 0) % len(styles)])
            _stability_axis(ax, var)
        ax = axes[-1, 0]
        if xkey in ("hyperviscosity",) and np.any(xs == 0):
            ax.set_xscale("symlog", linthresh=max(float(np.min(xs[xs > 0])), 1e-12) if np.any(xs > 0) else 1.0)
            ax.set_xlim(left=0)
        elif xkey == "n":
            ax.set_xscale("log")
        ax.set_xlabel(xkey)
        handles, labels = axes[0, 0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="lower center", ncol=min(4, max(1, len(labels))), fontsize=6, frameon=False)
        fig.suptitle(f"{ds.attrs.get('title', '')}: stability measures against {xkey}", fontsize=10)
        fig.tight_layout(rect=(0, 0.04 + 0.012 * ((len(labels) + 3) // 4), 1, 1))
        return save_figure(fig, out_dir, f"{stem}_measures")
    keys = [k for k in swept if k != "method"]
    combos = list(itertools.product(*(range(ds.sizes[k]) for k in keys)))
    labels = [", ".join(f"{k}={ds[k].values[i].item()}" for k, i in zip(keys, c)) for c in combos]
    fig, axes = plt.subplots(len(measures), 1, figsize=(max(7, 0.3 * len(combos) + 3), 2.4 * len(measures) + 1.5),
                             sharex=True, squeeze=False)
    for ax, var in zip(axes[:, 0], measures):
        for m in (ds["method"].values if "method" in ds.dims else [None]):
            d = ds[var] if m is None else ds[var].sel({"method": m})
            vals = [float(d.isel(dict(zip(keys, c)))) if keys else float(d) for c in combos]
            ax.plot(range(len(combos)), vals, marker="o", ls="", label=str(m))
        _stability_axis(ax, var)
        ax.legend(fontsize=7)
    ax = axes[-1, 0]
    ax.set_xticks(range(len(combos)))
    ax.set_xticklabels(labels, rotation=60, ha="right", fontsize=7)
    fig.suptitle(f"{ds.attrs.get('title', '')}: stability measures", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, out_dir, f"{stem}_measures")


def _stability_axis(ax, var):
    if var == "max_real_eig":
        ax.axhline(0, color="k", lw=0.8)
        ax.set_yscale("symlog", linthresh=10)
        ax.yaxis.set_major_locator(matplotlib.ticker.SymmetricalLogLocator(base=100, linthresh=10))
        lo = min((float(np.nanmin(line.get_ydata())) for line in ax.get_lines()
                  if np.isfinite(np.asarray(line.get_ydata(), dtype=float)).any()), default=-10.0)
        ax.set_ylim(bottom=min(-20.0, 3 * lo))
    elif var != "dt_pred_dx2":
        ax.set_yscale("log")
    ax.set_ylabel(var, fontsize=8)
    ax.grid(alpha=0.3)
