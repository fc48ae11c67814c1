"""Figures of the ``derivatives`` scene: error against N = n**dim (one reference slope per
distinct expected order, the observed order in the legend), error against h when h is
swept, and the time-against-error fronts (build time of the operators) when n is swept."""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import xarray as xr

from pipeline.plots import PlotError, register_plot
from pipeline.plots.common import convergence_figure, fixed_params, front_figure, save_figures, scalar_vars

__all__ = ["derivatives_figure_set", "derivatives_figures"]


def derivatives_figure_set(ds: xr.Dataset, stem: str) -> dict[str, plt.Figure]:
    """The figures of a ``derivatives`` summary, ``{file name: Figure}``: error vs N =
    n**dim (if n is swept), error vs h (if h has > 1 value) and, with ``time_build``, the
    front of build time against err_fxx and err_lap."""
    from pipeline.registry import SCENES

    variables = scalar_vars(ds)
    if not variables:
        raise PlotError("the summary has no err_* variables along the swept keys")
    fixed = fixed_params(ds)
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
