"""Figures of the ``convection`` scene, drawn from the stored summary alone.

* ``<name>_profiles``: the paper's Figs. 2-3 — for each case at one time, ∇²T of every
  particle against its depth z over the reference values at the same particles, T against
  z likewise, and the T field (particles coloured by T).
* ``<name>_nusselt``: Nu(t) on both plates for every case against the reference, and
  beside it their relative error on a log axis (the curves lie on one another).
* ``<name>_err_vs_N``: err_T, err_lapT, err_nu and lapT_scatter at the last output time
  against N, one line per method (and other swept keys), with observed orders.
* ``<name>_time_vs_err``: wall time against err_T at the last output time (the
  time-against-error front: which method reaches an accuracy soonest).
* ``<name>_materials`` (a material in a reversing flow): :mod:`pipeline.plots.materials`.
* ``<name>_jump`` (a conductivity jump): :mod:`pipeline.plots.conductivity`.
* ``<name>_regularise`` (other summaries with a carried label, e.g. ``experiments/regularise.toml``):
  err_T and the misclassified label area against wall time, one line per method and
  regularisation over n, and the label field of the finest particle cases at the last
  output time, misclassified particles marked.
"""
from __future__ import annotations

import itertools
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import xarray as xr

from pipeline.plots import register_plot
from pipeline.plots.common import (LABEL_FLOOR, convergence_figure, draw, front_figure, label_drawn, save_figures,
                                   swept_keys, time_label, time_text)
from pipeline.plots.conductivity import has_jump, jump_figure
from pipeline.plots.materials import has_materials, materials_figures

MAX_PROFILE_ROWS = 8


def _cases(ds: xr.Dataset, skip=("time", "particle")):
    keys = [k for k in swept_keys(ds) if k in ds.dims and k not in skip]
    for combo in itertools.product(*(range(ds.sizes[k]) for k in keys)):
        sel = dict(zip(keys, combo))
        coords = {k: ds[k].values[i].item() for k, i in sel.items()}
        yield coords, ds.isel(sel)


def _label(coords, varying):
    return ", ".join(f"{k}={v}" for k, v in coords.items() if k in varying) or "case"


def _varying(ds):
    return {k for k in swept_keys(ds) if k in ds.dims and ds.sizes[k] > 1}


def profiles_figure(ds: xr.Dataset, time_index: int = -1):
    """One row per case (at most :data:`MAX_PROFILE_ROWS`) at output ``time_index``:
    ∇²T and T of every particle against its depth z, and the T field (particles at
    (x, z) coloured by T, colour bar "T").

    In the two profile panels the reference values at the same particles are drawn *on
    top of* the particles' values, in grey with smaller markers, so they stay visible
    where the two agree (the particles are not made transparent)."""
    cases = [(c, d) for c, d in _cases(ds) if np.isfinite(d["T"].isel(time=time_index).values).any()]
    if len(cases) > MAX_PROFILE_ROWS:  # keep the finest resolution of each other combination
        if "n" in ds.dims:
            nmax = ds["n"].values.max()
            cases = [(c, d) for c, d in cases if c.get("n") == nmax][:MAX_PROFILE_ROWS]
        else:
            cases = cases[:MAX_PROFILE_ROWS]
    varying = _varying(ds)
    t = time_text(ds, float(ds["time"].values[time_index]))
    fig, axes = plt.subplots(len(cases), 3, figsize=(13, 3.4 * len(cases)), squeeze=False)
    for row, (coords, d) in enumerate(cases):
        d = d.isel(time=time_index)
        ok = np.isfinite(d["T"].values)
        z, x = d["pz"].values[ok], d["px"].values[ok]
        ax = axes[row, 0]
        ax.plot(d["lapT"].values[ok], z, ".", ms=2.5, color="C3", label="particles", zorder=2)
        ax.plot(d["lapT_ref"].values[ok], z, ".", ms=1, color="0.45", label="reference", zorder=3)
        ax.set_xlabel("∇²T")
        ax.set_ylabel("z")
        ax.set_title(f"{_label(coords, varying)}: ∇²T, scatter {float(d['lapT_scatter']):.2e}", fontsize=9)
        ax.legend(fontsize=7, markerscale=4)
        lo, hi = np.percentile(d["lapT_ref"].values[ok], [0.5, 99.5])
        pad = 0.5 * (hi - lo)
        ax.set_xlim(lo - pad, hi + pad)
        ax = axes[row, 1]
        ax.plot(d["T"].values[ok], z, ".", ms=2.5, color="C0", label="particles", zorder=2)
        ax.plot(d["T_ref"].values[ok], z, ".", ms=1, color="0.45", label="reference", zorder=3)
        ax.set_xlabel("T")
        ax.set_title(f"T, err_T {float(d['err_T']):.2e}", fontsize=9)
        ax.legend(fontsize=7, markerscale=4)
        ax = axes[row, 2]
        sc = ax.scatter(x, z, c=d["T"].values[ok], s=4, cmap="coolwarm", vmin=0, vmax=1)
        ax.set_aspect("equal")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_xlabel("x")
        ax.set_ylabel("z")
        ax.set_title(f"T field, Nu {float(d['nu_top']):.4f} (ref {float(d['nu_ref']):.4f})", fontsize=9)
        fig.colorbar(sc, ax=ax, fraction=0.046).set_label("T")
    fig.suptitle(f"{ds.attrs.get('title', '')}: profiles at {t} (paper Figs. 2-3)")
    fig.tight_layout()
    return fig


def nusselt_figure(ds: xr.Dataset):
    """Left: Nu(t) of every case on both plates (top: open circles, solid; bottom: crosses,
    dotted; one colour per case) and the reference (black, dashed). The curves of good
    methods lie on one another there, so the right panel shows their relative error
    ``|Nu - Nu_ref| / Nu_ref`` on a log axis, same colours and markers."""
    from matplotlib.lines import Line2D

    varying = _varying(ds)
    fig, (ax, ax_err) = plt.subplots(1, 2, figsize=(12, 4.6))
    refs = {}  # one reference curve per peclet
    cases = []
    for k, (coords, d) in enumerate(_cases(ds)):
        color = f"C{k % 10}"
        t = np.asarray(d["time"].values, dtype=float)
        ref = np.asarray(d["nu_ref"].values, dtype=float)
        for var, marker, ls in (("nu_top", "o", "-"), ("nu_bot", "x", ":")):
            nu = np.asarray(d[var].values, dtype=float)
            # open circles: a bottom-plate cross stays visible inside an equal top value
            ax.plot(t, nu, marker=marker, ms=5, ls=ls, color=color, mfc="none")
            with np.errstate(divide="ignore", invalid="ignore"):
                err = np.abs(nu - ref) / np.abs(ref)
            ok = np.isfinite(err) & (err > 0)
            if ok.any():
                ax_err.plot(t[ok], err[ok], marker=marker, ms=5, ls=ls, color=color, mfc="none")
        refs.setdefault(coords.get("peclet"), (t, ref))
        cases.append(Line2D([], [], color=color, lw=2, label=_label(coords, varying)))
    for peclet, (t, ref) in refs.items():
        ax.plot(t, ref, color="k", ls="--", lw=1.2, zorder=5)
        if len(refs) > 1:
            ax.annotate(f"U={peclet:g}", (t[-1], ref[-1]), fontsize=7, xytext=(3, 0),
                        textcoords="offset points")
    keys = [Line2D([], [], color="0.35", marker="o", mfc="none", ls="-", label="top plate"),
            Line2D([], [], color="0.35", marker="x", ls=":", label="bottom plate"),
            Line2D([], [], color="k", ls="--", label="reference (Galerkin)")]
    ax.set_xlabel(time_label(ds))
    ax.set_ylabel("Nu")
    ax.grid(alpha=0.3)
    ax.legend(handles=cases + keys, fontsize=7, ncol=2)
    ax.set_title("Nusselt numbers", fontsize=9)
    ax_err.set_yscale("log")
    ax_err.set_xlabel(time_label(ds))
    ax_err.set_ylabel("|Nu - Nu_ref| / Nu_ref")
    ax_err.grid(True, which="both", alpha=0.3)
    ax_err.legend(handles=cases + keys[:2], fontsize=7, ncol=2)
    ax_err.set_title("relative error of Nu on each plate", fontsize=9)
    fig.suptitle(f"{ds.attrs.get('title', '')}: Nusselt numbers", fontsize=10)
    fig.tight_layout()
    return fig


def _finite_cases(ds, var):
    return [(c, d) for c, d in _cases(ds) if np.isfinite(np.atleast_1d(d[var].values)).any()]


def regularise_figure(ds: xr.Dataset, time_index: int = -1):
    """Reset against shifting against the grid (module docstring): two front panels and
    one label panel per particle case at the largest n (at most four)."""
    last = ds.isel(time=time_index)
    t = time_text(ds, float(ds["time"].values[time_index]))
    seconds = "time_run" if "time_run" in ds else "time_total"
    keys = [k for k in swept_keys(last) if k in last.dims and k != "n"]
    label_cases = []  # the largest n at which each particle case still has a label
    for coords, d in _cases(last, skip=("time", "particle", "n")):
        if "label_carried" not in d:
            continue
        ns = range(d.sizes["n"] - 1, -1, -1) if "n" in d.dims else [None]
        for i in ns:
            di = d if i is None else d.isel(n=i)
            if np.isfinite(di["label_carried"].values).any():
                label_cases.append((coords, di))
                break
    label_cases = label_cases[:3]
    ncol = max(2, len(label_cases))
    fig, grid = plt.subplots(2, ncol, figsize=(5.0 * ncol, 9.4), squeeze=False)
    axes = list(grid[0][:2]) + list(grid[1][:len(label_cases)])
    for ax in list(grid[0][2:]) + list(grid[1][len(label_cases):]):
        ax.set_visible(False)
    seen = set()
    for k, (coords, d) in enumerate(_cases(last, skip=("time", "particle", "n"))):
        sec = np.atleast_1d(d[seconds].values).astype(float)
        lattice = bool(np.all(np.isnan(np.atleast_1d(d["label_error"].values)))) if "label_error" in d else True
        name = ", ".join(f"{k_}={v}" for k_, v in coords.items()
                         if not (lattice and k_ in ("regularise", "shift_correction", "shift_law")))
        if name in seen:  # grid methods ignore the regularisation: draw them once
            continue
        seen.add(name)
        for ax, var in zip(axes[:2], ("err_T", "label_error")):
            if var not in d:
                continue
            err = np.atleast_1d(d[var].values).astype(float)
            if var == "label_error":
                err = label_drawn(err)
            ok = np.isfinite(err) & np.isfinite(sec) & (err > 0) & (sec > 0)
            if ok.any():
                ax.plot(sec[ok], err[ok], marker="o", color=f"C{k % 10}", label=name)
                for s_, e, v in zip(sec[ok], err[ok], np.atleast_1d(d["n"].values)[ok] if "n" in d.dims else []):
                    ax.annotate(str(v), (s_, e), fontsize=6, xytext=(2, 2), textcoords="offset points")
    for ax, var in zip(axes[:2], ("err_T", "misclassified label area")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(f"wall time [s] ({seconds}; labels: n)")
        ax.set_ylabel(f"{var} at {t}" + (f" (0 drawn at {LABEL_FLOOR:g})" if "label" in var else ""))
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_title("temperature error against cost", fontsize=9)
    axes[1].set_title("Lagrangian fidelity: label error against cost", fontsize=9)
    for ax, (coords, d) in zip(axes[2:], label_cases):
        ok = np.isfinite(d["label_carried"].values)
        x, z = d["px"].values[ok], d["pz"].values[ok]
        carried, exact = d["label_carried"].values[ok], d["label_exact"].values[ok]
        ax.scatter(x, z, c=carried, s=5, cmap="coolwarm", vmin=0, vmax=1)
        wrong = carried != exact
        ax.plot(x[wrong], z[wrong], "k.", ms=2.5, label="misclassified")
        ax.set_aspect("equal")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_xlabel("x")
        ax.set_ylabel("z")
        ax.legend(fontsize=7, loc="upper right")
        name = ", ".join(f"{k_}={v}" for k_, v in coords.items() if k_ in keys)
        ax.set_title(f"{name}, n={int(d['n']) if 'n' in d.coords else ''}: label at {t}, "
                     f"misclassified {float(d['label_error']):.3f}", fontsize=8)
    fig.suptitle(f"{ds.attrs.get('title', '')}: reset, shifting and the grid", fontsize=10)
    fig.tight_layout()
    return fig


def convection_figure_set(ds: xr.Dataset, stem: str) -> dict[str, plt.Figure]:
    """The figures of a ``convection`` summary, ``{file name: Figure}`` (module docstring);
    one that this summary cannot give is left out with a note (:func:`~pipeline.plots.common.draw`)."""
    figures = {}
    if "particle" in ds.dims and "T" in ds:
        draw(figures, f"{stem}_profiles", profiles_figure, ds)
    draw(figures, f"{stem}_nusselt", nusselt_figure, ds)
    last = ds.isel(time=-1)
    t_last = time_text(ds, float(ds["time"].values[-1]))
    if "n" in ds.dims and ds.sizes["n"] > 1:
        variables = [v for v in ("err_T", "err_lapT", "err_nu", "lapT_scatter") if v in last]
        draw(figures, f"{stem}_err_vs_N", convergence_figure,
             last, variables, "n", xlabel="particles per side n", reference=False,
             title=f"{ds.attrs.get('title', '')}: errors at {t_last}")
        draw(figures, f"{stem}_time_vs_err", front_figure,
             ds, "err_T", "time_run" if "time_run" in ds else "time_total", time_index=-1,
             xlabel="wall time of the simulation [s] (time_run: scoring and reference excluded)",
             title=f"{ds.attrs.get('title', '')}: err_T at {t_last} against wall time")
    if has_jump(ds):
        draw(figures, f"{stem}_jump", jump_figure, ds)
    if has_materials(ds):
        for name, fn in materials_figures(ds, stem).items():
            draw(figures, name, fn)
    elif "label_carried" in ds and "particle" in ds.dims:
        draw(figures, f"{stem}_regularise", regularise_figure, ds)
    return figures


@register_plot("convection")
def convection_figures(ds: xr.Dataset, out_dir: Path, stem: str) -> list[Path]:
    """Draw and save :func:`convection_figure_set`."""
    return save_figures(convection_figure_set(ds, stem), out_dir)
