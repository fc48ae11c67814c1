"""The figure of a material carried through a reversing flow (pipeline.plots.materials): the
panels it has, left to right, and which start."""
from __future__ import annotations

import matplotlib.pyplot as plt
import pytest


def _top_row(fig):
    return [ax for ax in fig.axes[:4]]


@pytest.mark.parametrize("name,panels", [("lagrangian", ["IDO-SPH, purely Lagrangian", "exact"]),
                                         ("periods", ["grid IDO", "IDO-SPH, purely Lagrangian", "exact"]),
                                         ("grid", ["grid IDO", "exact"])])
def test_materials_figure_draws_the_panels_it_has_left_to_right_and_says_which_start(odd_runs, name, panels):
    from pipeline.plots.materials import materials_figures
    from pipeline.store import open_summary

    ds = open_summary(odd_runs[name])
    figures = {k: fn() for k, fn in materials_figures(ds, name).items()}
    for key, fig in figures.items():
        top = _top_row(fig)
        shown = [ax.get_title() for ax in top if ax.get_visible()]
        assert [ax.get_visible() for ax in top] == [True] * len(panels) + [False] * (4 - len(panels))
        assert [t.split(" (")[0].split(" at ")[0] for t in shown] == panels, shown
        period = float(key.rpartition("_P")[2]) if "_P" in key else (0.04 if name != "periods" else 0.04)
        assert f"P = {period:g}" in fig._suptitle.get_text()
        start = "lattice start" if name == "grid" else "jittered start (noise 0.2"
        assert start in fig._suptitle.get_text(), fig._suptitle.get_text()
        if name == "lagrangian":
            assert "seed = 0" in shown[0]
        assert all(" P" in t for t in shown)  # the time in periods
    if name == "periods":
        assert sorted(figures) == ["periods_materials", "periods_materials_P0.02"]
    plt.close("all")
