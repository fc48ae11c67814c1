"""The figure of a material carried through a reversing flow, drawn from the stored summary.

``<name>_materials`` (convection summaries with a material and a reversing flow, e.g.
``experiments/materials.toml``): the top row shows the material at the largest
deformation (the first output time, P/2 in ``time_unit = "period"``) for grid IDO, reset
and purely Lagrangian IDO-SPH, those of them the summary has, left to right, beside the
exact one (points coloured by their label, misclassified ones in black), at the largest
n and the lattice start (noise 0; without one, the smallest noise swept, said in the
titles); the bottom row the misclassified area at that time and at the last one (P),
on the common 512² lattice (``area_error``; the count at the method's own points,
``label_error``, in summaries without it),
and err_T at P, against the run time, one line per method and regularisation over n
(labels: n). One figure per period: with several periods swept the middle one is
``<name>_materials`` and every other period P its own ``<name>_materials_P<P>``
(:func:`materials_figures`).
"""
from __future__ import annotations

import itertools
from typing import Callable

import matplotlib.pyplot as plt
import numpy as np
import xarray as xr

from mmsph_core.methods import get_method
from pipeline.plots.common import LABEL_FLOOR, fixed_params, label_drawn, swept_keys, unit_box_axes

__all__ = ["has_materials", "materials_figure", "materials_figures"]

#: the panels of the top row: (title, selection of method and regularise)
PANELS = (("grid IDO", {"method": "ido"}), ("IDO-SPH, reset", {"method": "mado", "regularise": "reset"}),
          ("IDO-SPH, purely Lagrangian", {"method": "mado", "regularise": "none"}))


def _param(ds: xr.Dataset, key: str, default=None):
    """A parameter of the run: its coordinate values when swept, else the fixed value."""
    if key in ds.dims:
        return list(ds[key].values)
    return [fixed_params(ds).get(key, default)]


def has_materials(ds: xr.Dataset) -> bool:
    """Whether the summary carries a material in a reversing flow (the figure applies)."""
    return "label_carried" in ds and "particle" in ds.dims and max(float(p) for p in _param(ds, "period", 0.0)) > 0


def _select(ds: xr.Dataset, want: dict) -> xr.Dataset | None:
    """The cases of ``want`` (swept keys to values; a fixed key must match its value)."""
    fixed = fixed_params(ds)
    sel = {}
    for key, value in want.items():
        if key in ds.dims:
            if value not in list(ds[key].values):
                return None
            sel[key] = value
        elif key in fixed and fixed[key] != value:
            return None
    return ds.sel(sel)


def _ignored(case: dict, ds: xr.Dataset, keys) -> bool:
    """A grid method's case with another regularisation than the first swept (grids ignore it:
    the same run twice)."""
    method = case.get("method", fixed_params(ds).get("method"))
    if "regularise" not in keys or method is None or not get_method(str(method)).lattice:
        return False
    return case["regularise"] != ds["regularise"].values[0]


def _middle(values):
    values = sorted(values)
    return values[len(values) // 2]


def materials_figures(ds: xr.Dataset, stem: str) -> dict[str, Callable[[], plt.Figure]]:
    """``{file name: draw}``, one figure per period of the summary (module docstring): the
    middle period is ``<stem>_materials``, every other period P ``<stem>_materials_P<P>``."""
    periods = sorted(float(p) for p in _param(ds, "period", 0.0))
    middle = _middle(periods)
    out = {f"{stem}_materials": lambda: materials_figure(ds, middle)}
    for p in periods:
        if p != middle:
            out[f"{stem}_materials_P{p:g}"] = (lambda p=p: materials_figure(ds, p))
    return out


def _material_panel(ax, d: xr.Dataset, title: str, exact: bool = False):
    ok = np.isfinite(d["label_carried"].values)
    x, z = d["px"].values[ok], d["pz"].values[ok]
    carried, truth = d["label_carried"].values[ok], d["label_exact"].values[ok]
    shown = truth if exact else carried
    size = max(3.0, 6000.0 / max(len(x), 1))
    ax.scatter(x, z, c=shown, s=size, cmap="coolwarm", vmin=0, vmax=1, linewidths=0)
    if not exact:
        wrong = carried != truth
        ax.scatter(x[wrong], z[wrong], marker="x", c="k", s=2 * size, linewidths=0.8,
                   label=f"misclassified: {float(d['label_error']):.2e} of the area")
        area = f"; {float(d['area_error']):.2e} on the 512² lattice" if "area_error" in d else ""
        ax.legend(fontsize=7, loc="lower left", title=None)
        if area:
            ax.text(0.02, 0.98, area.lstrip("; "), transform=ax.transAxes, fontsize=7, va="top")
    unit_box_axes(ax, title)


def materials_figure(ds: xr.Dataset, period: float | None = None) -> plt.Figure:
    """The figure of the module docstring for one ``period`` (default: the middle one swept)."""
    t0, t1 = float(ds["time"].values[0]), float(ds["time"].values[-1])
    unit = " P" if fixed_params(ds).get("time_unit") == "period" else ""
    n_max = max(int(v) for v in _param(ds, "n", 0))
    if period is None:
        period = _middle(float(p) for p in _param(ds, "period", 0.0))
    noise = min(float(v) for v in _param(ds, "noise", 0.0))  # the lattice start if there is one
    start = "lattice start" if noise == 0 else f"jittered start (noise {noise:g}, the smallest in the summary)"
    base = {"n": n_max, "period": period, "noise": noise}
    fig, grid = plt.subplots(2, 4, figsize=(18, 9.2))
    shown = None
    top = iter(grid[0])  # the panels the summary has, left to right: no empty slot
    for title, want in PANELS:
        d = _select(ds, {**base, **want})
        if d is None or "label_carried" not in d:
            continue
        d = d.isel(time=0).squeeze(drop=True)
        first = ""
        others = [dim for dim in d["label_carried"].dims if dim != "particle"]
        if others:  # another swept key (e.g. seed): its first value
            first = ", " + ", ".join(f"{dim} = {d[dim].values[0]}" for dim in others)
            d = d.isel({dim: 0 for dim in others})
        _material_panel(next(top), d, f"{title} (n = {n_max}, P = {period:g}{first}) at t = {t0:g}{unit}")
        shown = d if shown is None else shown
    if shown is not None:
        _material_panel(next(top), shown, f"exact at t = {t0:g}{unit}", exact=True)
    for ax in top:
        ax.set_visible(False)
    seconds = "time_run" if "time_run" in ds else "time_total"
    keys = [k for k in swept_keys(ds) if k in ds.dims and k not in ("n", "time", "particle", "period", "noise")]
    sub = _select(ds, {"period": period, "noise": noise})
    area = "area_error" if "area_error" in ds else "label_error"  # the common lattice's, where measured
    for ax, ti, t, var in ((grid[1][0], 0, t0, area), (grid[1][1], -1, t1, area), (grid[1][2], -1, t1, "err_T")):
        for k, combo in enumerate(itertools.product(*(list(sub[key].values) for key in keys))):
            case = dict(zip(keys, combo))
            if _ignored(case, sub, keys):
                continue
            d = sub.sel(case).isel(time=ti)
            err = np.atleast_1d(d[var].values).astype(float)
            if var != "err_T":
                err = label_drawn(err)
            sec = np.atleast_1d(d[seconds].values).astype(float)
            ok = np.isfinite(err) & np.isfinite(sec) & (sec > 0) & (err > 0)
            if not ok.any():
                continue
            name = ", ".join(f"{key}={v}" for key, v in zip(keys, combo))
            ax.plot(sec[ok], err[ok], marker="o", color=f"C{k % 10}", label=name)
            for s_, e, v in zip(sec[ok], err[ok], np.atleast_1d(d["n"].values)[ok] if "n" in d.dims else []):
                ax.annotate(str(v), (s_, e), fontsize=6, xytext=(2, 2), textcoords="offset points")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(f"run time [s] ({seconds}; labels: n)")
        what = {"area_error": "misclassified area (512² lattice)", "label_error": "misclassified area"}.get(var, var)
        ax.set_ylabel(f"{what} at t = {t:g}{unit}" + (f" (0 drawn at {LABEL_FLOOR:g})" if var != "err_T" else ""))
        ax.set_title(f"{what} against cost", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=6)
    grid[1][3].set_visible(False)
    fig.suptitle(f"{ds.attrs.get('title', '')}: a material in a reversing flow, P = {period:g}, {start}",
                 fontsize=10)
    fig.tight_layout()
    return fig
