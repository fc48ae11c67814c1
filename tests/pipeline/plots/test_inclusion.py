"""The inclusion figures (pipeline/plots/inclusion.py), drawn from a tiny real sweep: err_T_max
against n and against the run time, one panel per k, one line per method and treatment,
the grid baseline black; figures the summary cannot give are skipped with a note."""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.plots import make_figures
from pipeline.plots.inclusion import baseline, curve_label, inclusion_figure_set
from pipeline.runner import run_sweep
from pipeline.spec import parse_spec
from pipeline.store import open_summary

TINY = """name = "tiny"
scene = "inclusion"
[sweep]
method = ["fd", "sph"]
interface = ["auto", "none"]
n = [8, 12]
conductivity = [0.1, 10.0]
[params]
spectrum = false
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    folder = tmp_path_factory.mktemp("inclusion_plots") / "tiny"
    run_sweep(parse_spec(TINY), folder)
    return folder


def test_the_labels_name_the_treatment_a_case_ran():
    assert baseline() == ("fd", "harmonic")
    assert curve_label("fd", "auto") == "fd harmonic (grid baseline)"
    assert curve_label("lsq", "auto") == "lsq one-sided"
    assert curve_label("mado", "none") == "mado none"


def test_err_vs_n_draws_every_line_with_the_summarys_numbers(tiny):
    ds = open_summary(tiny)
    figures = inclusion_figure_set(ds, "tiny")
    assert sorted(figures) == ["tiny_err_vs_n", "tiny_time_vs_err"]
    axes = [ax for ax in figures["tiny_err_vs_n"].axes if ax.get_lines()]
    assert [ax.get_title() for ax in axes] == ["k = 0.1, lattice (noise 0)", "k = 10, lattice (noise 0)"]
    for ax, k in zip(axes, (0.1, 10.0)):
        lines = {line.get_label(): line for line in ax.get_lines()}
        assert sorted(lines) == ["fd harmonic (grid baseline)", "fd none", "sph harmonic", "sph none"]
        base = lines["fd harmonic (grid baseline)"]
        assert base.get_color() == "k" and base.get_linewidth() > 2
        assert lines["sph none"].get_linestyle() == "--"
        want = ds["err_T_max"].sel({"method": "sph", "interface": "none", "conductivity": k}).values
        assert np.array_equal(lines["sph none"].get_ydata(), want)
        assert np.array_equal(lines["sph none"].get_xdata(), [8, 12])
        assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    time_axes = [ax for ax in figures["tiny_time_vs_err"].axes if ax.get_lines()]
    line = next(li for li in time_axes[1].get_lines() if li.get_label() == "fd none")
    sel = {"method": "fd", "interface": "none", "conductivity": 10.0}
    assert np.allclose(line.get_xdata(), (ds["time_build"] + ds["time_solve"]).sel(sel).values)
    assert np.array_equal(line.get_ydata(), ds["err_T_max"].sel(sel).values)
    for fig in figures.values():
        fig.clf()


def test_mmx_plot_writes_both_figures_and_skips_what_it_cannot_draw(tiny, tmp_path):
    paths = make_figures(tiny, tmp_path / "figs")
    assert sorted(p.name for p in paths) == ["tiny_err_vs_n.pdf", "tiny_err_vs_n.png", "tiny_time_vs_err.pdf",
                                             "tiny_time_vs_err.png"]
    one_n = open_summary(tiny).isel(n=[0])
    notes = []
    from pipeline.plots.common import skipped_into

    with skipped_into(notes):
        figures = inclusion_figure_set(one_n, "one")
    assert "one_err_vs_n" not in figures and "one_time_vs_err" in figures
    assert notes == ["one_err_vs_n: it needs err_T_max along a swept n with at least two values"]
