"""Figures drawn from stored summaries only (never from solver objects).

Plotting dispatches on the summary's ``scene`` attribute through :data:`PLOTS`: the figure
function of scene ``NAME`` is registered with ``@register_plot("NAME")``, by the module
``pipeline.plots.NAME`` for the built-in scenes (imported on first use, so that running a
case never imports matplotlib) or by any other module that registers before
:func:`make_figures` is called. A figure function is ``fn(ds, out_dir, stem) ->
list[Path]`` and writes each figure as PNG and PDF; the built-in ones draw through a
function returning ``{file name: Figure}`` (e.g.
:func:`pipeline.plots.derivatives.derivatives_figure_set`) that tests can inspect.
"""
from __future__ import annotations

import importlib
import importlib.util
from pathlib import Path
from typing import Callable

import matplotlib

from pipeline.store import StoreError, ensure_writable, find_summary, open_summary

matplotlib.use("Agg")  # before any module of the package imports pyplot: figures go to files

__all__ = ["PLOTS", "register_plot", "make_figures", "default_figures_dir", "COMMITTED_FIGURES", "PlotError"]

COMMITTED_FIGURES = Path("results") / "figures"
"""The figures committed with the stored results; ``mmx plot DIR --out results/figures``
rewrites them."""
PlotFn = Callable[..., list[Path]]  # fn(ds: xarray.Dataset, out_dir: Path, stem: str)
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


def make_figures(dir_or_file: str | Path, out: str | Path | None = None,
                 skipped: list[str] | None = None) -> list[Path]:
    """Draw the figures of a stored summary (run folder or ``.nc`` file) into ``out``
    (default :func:`default_figures_dir`: ``figures/`` next to the summary); returns the
    files written. A figure the summary cannot give is left out with a note ``"NAME: why"``
    in ``skipped`` and the others are drawn; :class:`PlotError` if none could be."""
    from pipeline.plots.common import skipped_into

    ds = open_summary(dir_or_file)
    scene = ds.attrs["scene"]
    fn = PLOTS.get(scene)
    if fn is None and importlib.util.find_spec(f"{__name__}.{scene}") is not None:
        importlib.import_module(f"{__name__}.{scene}")  # registers the built-in scene's figures
        fn = PLOTS.get(scene)
    if fn is None:
        raise PlotError(f"no figures are registered for scene {scene!r} "
                        f"(registered: {', '.join(sorted(PLOTS)) or 'none'})")
    folder = ensure_writable(Path(out) if out is not None else default_figures_dir(dir_or_file))
    notes: list[str] = []
    try:
        with skipped_into(notes):
            paths = fn(ds, folder, str(ds.attrs.get("title", scene)))
    except PlotError:
        raise
    except Exception as e:  # a summary the figures cannot read: one paragraph, no traceback
        raise PlotError(f"the figures of {find_summary(dir_or_file)} could not be drawn "
                        f"({type(e).__name__}: {e})") from None
    if skipped is not None:
        skipped.extend(notes)
    if not paths and notes:
        raise PlotError(f"no figure could be drawn from {find_summary(dir_or_file)}: " + "; ".join(notes))
    return paths
