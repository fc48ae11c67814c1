"""The figure of a conductivity jump, drawn from the stored summary.

``<name>_jump`` (convection summaries with ``conductivity != 1``, e.g.
``experiments/conductivity.toml``): the top row shows, at the largest deformation (the
first output time, P/2 in ``time_unit = "period"``), the largest n and the first
conductivity swept, the reference T with the exact material's outline, then for each
method (every ``method`` swept: the grid, marker-in-cell, the particles) its error
``T − T_ref`` at its points, the exact interface (the start's curve carried by the flow),
and its own points on the wrong side of it in black; the bottom row err_T at the first and the last output time and the larger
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


def _interface(ds: xr.Dataset, t: float) -> np.ndarray | None:
    """The exact interface at output time t (the start's curve carried by the flow), or None."""
    from mmsph_core.convection import Flow, Material
    from mmsph_core.convection.materials import DISK_CENTRE, DISK_RADIUS, label_curve

    fp = fixed_params(ds)
    shape = fp.get("label")
    if shape not in ("disk", "layer", True):
        return None
    flow = Flow(float(fp.get("peclet", 0.0)), float(fp.get("period", 0.0)))
    t_abs = t * flow.period if fp.get("time_unit") == "period" else t
    s = np.linspace(0.0, 1.0, 721)
    if Material("layer" if shape is True else shape).shape == "disk":
        start = np.c_[DISK_CENTRE[0] + DISK_RADIUS * np.cos(2 * np.pi * s), DISK_CENTRE[1] + DISK_RADIUS * np.sin(2 * np.pi * s)]
    else:
        start = np.c_[s, label_curve(s)]
    return flow.advect(start, 0.0, t_abs, 0.01)[0]


def _outline(ax, curve) -> None:
    if curve is not None:
        ax.plot(curve[:, 0], curve[:, 1], "k-", lw=0.8)


def _top_row(axes, d: xr.Dataset, methods, title_t: str, k_text: str, curve) -> None:
    """The reference T, then each method's T − T_ref with the material (module docstring)."""
    first = d.isel(method=0) if methods else d
    x, z = first["px"].values, first["pz"].values
    _field(axes[0], x, z, first["T_ref"].values, f"reference T ({k_text}) at {title_t}")
    _outline(axes[0], curve)
    for i, (ax, m) in enumerate(zip(axes[1:], methods or [None])):
        dm = d.isel(method=i) if m is not None else d  # by position: a label's sel keeps a 'str' index's dim
        x, z = dm["px"].values, dm["pz"].values
        exact = dm["label_exact"].values if "label_exact" in dm else None
        _field(ax, x, z, dm["T"].values - dm["T_ref"].values,
               f"{m or 'the run'}: T - T_ref, err_T = {float(dm['err_T']):.2e}", cmap="coolwarm", symmetric=True)
        _outline(ax, curve)
        if exact is not None and "label_carried" in dm:
            wrong = dm["label_carried"].values != exact
            ax.scatter(x[wrong], z[wrong], s=4, c="k", linewidths=0)


def jump_figure(ds: xr.Dataset) -> plt.Figure:
    """The figure of the module docstring."""
    unit = " P" if fixed_params(ds).get("time_unit") == "period" else ""
    t0, t1 = float(ds["time"].values[0]), float(ds["time"].values[-1])
    keys = [k for k in swept_keys(ds) if k in ds.dims and k not in ("n", "time", "particle")]
    sel = {"n": int(ds["n"].values.max())} if "n" in ds.dims else {}
    methods = [str(m) for m in ds["method"].values] if "method" in ds.dims else []
    d = ds.sel(sel).isel(time=0)
    d = d.isel({k: 0 for k in d.dims if k not in ("particle", "method")})
    k_text = f"k = {fixed_params(ds).get('conductivity', d['conductivity'].values if 'conductivity' in d else '')}"
    cols = max(3, 1 + max(len(methods), 1))
    fig, grid = plt.subplots(2, cols, figsize=(5 * cols, 9.5))
    _top_row(grid[0], d, methods, f"t = {t0:g}{unit}, n = {sel.get('n', '')}", k_text, _interface(ds, t0))
    for ax in grid[0][1 + max(len(methods), 1):]:
        ax.axis("off")
    for ax in grid[1][3:]:
        ax.axis("off")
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
