"""The figure of a conductivity jump, drawn from the stored summary.

``<name>_jump`` (convection summaries with ``conductivity != 1``, e.g.
``experiments/conductivity.toml``): the top row shows, at the largest deformation (the
first output time, P/2 in ``time_unit = "period"``) and the largest n, each method's T (the
first conductivity swept), the reference T at the same points, and the error
``T − T_ref``; the bottom row err_T at the first and the last output time and the larger
plate's Nusselt error at the first, against the run time: one line per method and
conductivity over n (labels: n).
"""
from __future__ import annotations

import itertools

import matplotlib.pyplot as plt
import numpy as np
import xarray as xr

from pipeline.plots.common import fixed_params, swept_keys, unit_box_axes

__all__ = ["has_jump", "jump_figure"]


def has_jump(ds: xr.Dataset) -> bool:
    """Whether the summary is of a conductivity jump (judged against the finite-element reference)."""
    return "err_nu_top" in ds and "particle" in ds.dims and "T_ref" in ds


def _field(ax, x, z, v, title, cmap="viridis", symmetric=False):
    size = max(3.0, 6000.0 / max(len(x), 1))
    lim = float(np.nanmax(np.abs(v))) if symmetric else None
    sc = ax.scatter(x, z, c=v, s=size, cmap=cmap, linewidths=0, vmin=-lim if symmetric else None,
                    vmax=lim if symmetric else None)
    plt.colorbar(sc, ax=ax, fraction=0.046)
    unit_box_axes(ax, title)


def _one(d: xr.Dataset) -> xr.Dataset:
    """The first value of every swept key left (other than time and particle)."""
    extra = [k for k in d.dims if k not in ("time", "particle")]
    return d.isel({k: 0 for k in extra}) if extra else d


def jump_figure(ds: xr.Dataset) -> plt.Figure:
    """The figure of the module docstring."""
    unit = " P" if fixed_params(ds).get("time_unit") == "period" else ""
    t0, t1 = float(ds["time"].values[0]), float(ds["time"].values[-1])
    keys = [k for k in swept_keys(ds) if k in ds.dims and k not in ("n", "time", "particle")]
    sel = {"n": int(ds["n"].values.max())} if "n" in ds.dims else {}
    d = _one(ds.sel(sel).isel(time=0))
    what = ", ".join(f"{k} = {d[k].values}" for k in keys if k in d.coords) or fixed_params(ds).get("method", "")
    k_text = f"k = {fixed_params(ds).get('conductivity', d['conductivity'].values if 'conductivity' in d else '')}"
    x, z = d["px"].values, d["pz"].values
    fig, grid = plt.subplots(2, 3, figsize=(15, 9.5))
    n_text = f"n = {sel.get('n', '')}"
    _field(grid[0][0], x, z, d["T"].values, f"T ({what}, {n_text}) at t = {t0:g}{unit}")
    _field(grid[0][1], x, z, d["T_ref"].values, f"reference T ({k_text}) at t = {t0:g}{unit}")
    _field(grid[0][2], x, z, d["T"].values - d["T_ref"].values, f"T - T_ref, err_T = {float(d['err_T']):.2e}",
           cmap="coolwarm", symmetric=True)
    seconds = "time_run" if "time_run" in ds else "time_total"
    for ax, ti, t, var in ((grid[1][0], 0, t0, "err_T"), (grid[1][1], -1, t1, "err_T"), (grid[1][2], 0, t0, "err_nu")):
        for k, combo in enumerate(itertools.product(*(list(ds[key].values) for key in keys))):
            case = dict(zip(keys, combo))
            sub = ds.sel(case).isel(time=ti)
            err = np.atleast_1d(sub[var].values).astype(float)
            sec = np.atleast_1d(sub[seconds].values).astype(float)
            ok = np.isfinite(err) & np.isfinite(sec) & (sec > 0) & (err > 0)
            if not ok.any():
                continue
            ax.plot(sec[ok], err[ok], marker="o", color=f"C{k % 10}",
                    label=", ".join(f"{key}={v}" for key, v in case.items()) or "the run")
            for s_, e, v in zip(sec[ok], err[ok], np.atleast_1d(sub["n"].values)[ok] if "n" in sub.dims else []):
                ax.annotate(str(v), (s_, e), fontsize=6, xytext=(2, 2), textcoords="offset points")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(f"run time [s] ({seconds}; labels: n)")
        ax.set_ylabel(f"{var} at t = {t:g}{unit}" + (" (the larger plate's)" if var == "err_nu" else ""))
        ax.set_title(f"{var} against cost", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.suptitle(f"{ds.attrs.get('title', '')}: a conductivity jump in a reversing flow", fontsize=10)
    fig.tight_layout()
    return fig
