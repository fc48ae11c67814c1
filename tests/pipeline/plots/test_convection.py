"""Figures of the ``convection`` scene (pipeline.plots.convection): the profiles, the front's
title, the regularise and Nusselt figures, times in periods, and every figure of the odd
materials runs."""
from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest
import xarray as xr
from matplotlib.colors import to_rgb

from pipeline.plots.convection import convection_figure_set, profiles_figure

from support.cli import _plot
from support.figures import ODD_SWEEPS, _attrs


# ------------------------------------------------------------------ convection
def fake_convection() -> xr.Dataset:
    rng = np.random.default_rng(0)
    methods, n_list, t = ["mado", "sph"], np.array([8, 16]), np.array([0.01, 0.05])
    P = 64
    pz = np.broadcast_to(rng.random(P), (2, 2, 2, P)).copy()
    px = np.broadcast_to(rng.random(P), (2, 2, 2, P)).copy()
    T_ref = 1 - pz
    lap_ref = -np.pi ** 2 * np.sin(np.pi * pz)
    d4 = ("method", "n", "time", "particle")
    d3 = ("method", "n", "time")
    m = {"units": "1", "long_name": "x"}
    err = np.full((2, 2, 2), 1e-3)
    ds = xr.Dataset({"T": (d4, T_ref + 1e-3, m), "T_ref": (d4, T_ref, m),
                     "lapT": (d4, lap_ref + 0.1, m), "lapT_ref": (d4, lap_ref, m),
                     "px": (d4, px, m), "pz": (d4, pz, m),
                     "lapT_scatter": (d3, err, m), "err_T": (d3, err, m), "err_lapT": (d3, err, m),
                     "nu_top": (d3, err + 6, m), "nu_bot": (d3, err + 6, m),
                     "nu_ref": (d3, err * 0 + 6, m),
                     "time_run": (("method", "n"), np.array([[1.0, 2.0], [3.0, 4.0]]), m)},
                    coords={"method": methods, "n": n_list, "time": t})
    ds.attrs = _attrs("fakeconv", ["method", "n"], {"peclet": 100.0}, scene="convection")
    return ds


def test_profiles_figure_labels_and_reference_on_top():
    fig = profiles_figure(fake_convection())
    panels = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
    bars = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
    assert len(panels) == 2 * 2 * 3 and len(bars) == 4  # a row per case
    for row in range(4):
        lap_ax, t_ax, field_ax = panels[3 * row: 3 * row + 3]
        assert (field_ax.get_xlabel(), field_ax.get_ylabel()) == ("x", "z")
        assert field_ax.collections[0].colorbar.ax.get_ylabel() == "T"
        for ax in (lap_ax, t_ax):
            lines = {line.get_label(): line for line in ax.get_lines()}
            ref, part = lines["reference"], lines["particles"]
            assert ref.get_zorder() > part.get_zorder()  # drawn on top ...
            assert ref.get_markersize() < part.get_markersize()  # ... and smaller
            r, g, b = to_rgb(ref.get_color())
            assert r == g == b and 0 < r < 1  # grey
    assert [bar.get_ylabel() for bar in bars] == ["T"] * 4
    plt.close(fig)


def test_convection_front_title_names_err_t():
    figs = convection_figure_set(fake_convection(), "fakeconv")
    assert sorted(figs) == ["fakeconv_err_vs_N", "fakeconv_nusselt", "fakeconv_profiles",
                            "fakeconv_time_vs_err"]
    (ax,) = figs["fakeconv_time_vs_err"].axes
    assert "err_T" in ax.get_title() and "fakeconv" in ax.get_title()
    plt.close("all")


def test_regularise_figure_draws_fronts_and_the_label_with_misclassified_particles():
    ds = fake_convection()
    exact = (ds["pz"] < 0.5).astype(float)
    carried = exact.copy()
    carried[0, 1, -1, :5] = 1 - carried[0, 1, -1, :5]  # mado, n = 16, last time: 5 wrong
    ds["label_exact"], ds["label_carried"] = exact, carried
    ds["label_error"] = (carried != exact).mean("particle")
    ds["label_error"][1] = np.nan  # sph: a grid-like case without a label error
    figs = convection_figure_set(ds, "fakeconv")
    fig = figs["fakeconv_regularise"]
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert len(visible) == 2 + 2  # two fronts, a label panel for each method at n = 16
    front, label_front = visible[:2]
    assert len(front.get_lines()) == 2 and len(label_front.get_lines()) == 1  # sph has no label error
    panel = visible[2]
    (wrong,) = [ln for ln in panel.get_lines() if ln.get_label() == "misclassified"]
    assert len(wrong.get_xdata()) == 5 and "0.078" in panel.get_title()  # 5 of 64 particles
    plt.close("all")


def test_nusselt_figure_has_an_error_panel_and_a_legend_that_matches_its_markers():
    ds = fake_convection()
    ds["nu_top"] = ds["nu_ref"] * (1 + xr.DataArray([1e-3, 1e-2], dims="method"))
    ds["nu_bot"] = ds["nu_ref"] * (1 + xr.DataArray([2e-3, 2e-2], dims="method"))
    fig = convection_figure_set(ds, "fakeconv")["fakeconv_nusselt"]
    ax, err_ax = fig.axes
    assert err_ax.get_yscale() == "log" and "Nu_ref" in err_ax.get_ylabel()
    handles, labels = ax.get_legend_handles_labels()
    legend = {t.get_text(): h for t, h in zip(ax.get_legend().get_texts(), ax.get_legend().legend_handles)}
    assert {"top plate", "bottom plate", "reference (Galerkin)"} <= set(legend)
    assert {f"method={m}, n={n}" for m in ("mado", "sph") for n in (8, 16)} <= set(legend)
    # the markers the legend names are the markers drawn
    drawn = {(line.get_marker(), line.get_linestyle()) for line in ax.get_lines() if line.get_marker() != "None"}
    assert drawn == {(legend["top plate"].get_marker(), legend["top plate"].get_linestyle()),
                     (legend["bottom plate"].get_marker(), legend["bottom plate"].get_linestyle())}
    # the error panel shows the relative errors themselves
    errors = sorted({round(float(y), 6) for line in err_ax.get_lines() for y in line.get_ydata()})
    assert errors == [1e-3, 2e-3, 1e-2, 2e-2]
    assert "o top" not in ax.get_ylabel()
    plt.close(fig)


@pytest.mark.parametrize("name", sorted(ODD_SWEEPS))
def test_plot_draws_every_figure_of_an_odd_materials_run_and_exits_0(odd_runs, name):
    """mmx plot used to end in a TypeError on a materials run without a lattice start
    (noise = 0), losing every figure; each odd run now gives all its figures."""
    res = _plot(odd_runs[name])
    assert res.exit_code == 0, res.output
    assert "skipped" not in res.output and "Traceback" not in res.output, res.output
    written = {p.stem for p in (odd_runs[name] / "figures").glob("*.png")}
    want = {f"{name}_profiles", f"{name}_nusselt", f"{name}_materials"}
    if name == "periods":
        want.add(f"{name}_materials_P0.02")  # one figure per period; the middle one has the plain name
    if name == "grid":
        want |= {f"{name}_err_vs_N", f"{name}_time_vs_err"}
    assert written == want, written


def test_times_in_periods_are_labelled_as_periods(odd_runs):
    from pipeline.store import open_summary

    figs = convection_figure_set(open_summary(odd_runs["periods"]), "periods")
    ax, err_ax = figs["periods_nusselt"].axes
    assert ax.get_xlabel() == err_ax.get_xlabel() == "t / P (periods of the reversing flow)"
    assert "profiles at t = 1 P" in figs["periods_profiles"]._suptitle.get_text()
    plt.close("all")
