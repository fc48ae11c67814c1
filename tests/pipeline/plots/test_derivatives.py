"""What the figures say: titles, labels, legends and reference slopes, read from the
matplotlib Figures that the figure functions return (no files)."""
from __future__ import annotations

import json

import matplotlib.pyplot as plt
from matplotlib.colors import to_rgb
import numpy as np
import pytest
import xarray as xr

from pipeline.plots.common import at_roundoff, order_text
from pipeline.plots.derivatives import derivatives_figure_set
from pipeline.plots.convection import convection_figure_set, profiles_figure

N = np.array([5, 10, 20, 40, 80])


def _attrs(title: str, swept: list[str], fixed: dict, scene: str = "derivatives") -> dict:
    return {"scene": scene, "title": title, "spec": "", "description": "error of f_xx",
            "swept_keys": json.dumps(swept), "fixed_params": json.dumps(fixed)}


def fake_derivatives(dim: int = 3) -> xr.Dataset:
    """fd (expected order 4) and lsq, mado at orders 4 and 5 (expected 3 and 4) on f_xx;
    the interior error only at the finest n (as in 3-D at small n); err_lap at growing
    round-off level (an exactness test)."""
    methods, orders = ["fd", "lsq", "mado"], np.array([4, 5])
    shape = (len(methods), len(N), len(orders))
    err, t = np.empty(shape), np.empty(shape)
    for i, m in enumerate(methods):
        for k, p in enumerate(orders):
            err[i, :, k] = 0.3 * N ** -float(4 if m == "fd" else p - 1)
            t[i, :, k] = 1e-4 * N ** 2 * (i + 1)
    interior = err.copy()
    interior[:, :-1, :] = np.nan
    lap = np.broadcast_to((1e-16 * N ** 2.0)[None, :, None], shape).copy()
    dims = ("method", "n", "order")
    ds = xr.Dataset({"err_fxx": (dims, err, {"units": "1", "long_name": "fxx"}),
                     "err_fxx_interior": (dims, interior, {"units": "1", "long_name": "interior"}),
                     "err_lap": (dims, lap, {"units": "1", "long_name": "lap"}),
                     "time_build": (dims, t, {"units": "s", "long_name": "build time"})},
                    coords={"method": methods, "n": N, "order": orders})
    ds.attrs = _attrs("fake", list(dims), {"dim": dim})
    return ds


@pytest.fixture(scope="module")
def figures():
    figs = derivatives_figure_set(fake_derivatives(), "fake")
    yield figs
    for f in figs.values():
        plt.close(f)


def _panel(fig, ylabel: str):
    return next(ax for ax in fig.axes if ax.get_ylabel() == ylabel)


def _legend(ax) -> list[str]:
    return ax.get_legend_handles_labels()[1]


def test_front_figure_titles_name_their_variable_and_the_spec(figures):
    assert sorted(figures) == ["fake_err_vs_N", "fake_time_vs_err_fxx", "fake_time_vs_err_lap"]
    for var in ("err_fxx", "err_lap"):
        (ax,) = figures[f"fake_time_vs_{var}"].axes
        title = ax.get_title()
        assert var in title and "fake" in title, title
        assert "f_xx" not in title  # the spec's description is not this figure's subject
        assert ax.get_ylabel() == var


def test_legend_has_no_nan_order(figures):
    labels = _legend(_panel(figures["fake_err_vs_N"], "err_fxx_interior"))
    lines = [x for x in labels if not x.startswith("~")]
    assert len(lines) == 6
    assert not any("nan" in x for x in labels)
    assert not any("(order" in x for x in lines)  # one point per line: no order at all


def test_roundoff_errors_get_no_order(figures):
    labels = _legend(_panel(figures["fake_err_vs_N"], "err_lap"))
    assert len(labels) == 6 and all(x.endswith(" (round-off)") for x in labels), labels
    assert not any("(order" in x for x in labels)  # and no reference slope anchored on them


def test_one_reference_line_per_distinct_expected_order(figures):
    ax = _panel(figures["fake_err_vs_N"], "err_fxx")
    refs = {line.get_label(): line for line in ax.get_lines() if line.get_label().startswith("~")}
    assert sorted(refs) == [
        "~ n^-3 (expected: method=lsq, order=4; method=mado, order=4)",
        "~ n^-4 (expected: method=fd, order=4; method=fd, order=5; ...)"], sorted(refs)
    for p, label in ((3, "~ n^-3"), (4, "~ n^-4")):
        line = next(v for k, v in refs.items() if k.startswith(label))
        x, y = np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)
        # plotted against N = n^3: the slope in N is -p / dim
        assert np.polyfit(np.log(x), np.log(y), 1)[0] == pytest.approx(-p / 3)
    lines = [x for x in _legend(ax) if not x.startswith("~")]
    assert "method=lsq, order=4 (order 3.00)" in lines and "method=fd, order=5 (order 4.00)" in lines


def test_single_expected_order_gives_one_plain_reference_line():
    ds = fake_derivatives(dim=2).sel({"method": ["fd"]})
    fig = derivatives_figure_set(ds, "fake")["fake_err_vs_N"]
    refs = [x for x in _legend(_panel(fig, "err_fxx")) if x.startswith("~")]
    assert refs == ["~ n^-4 (expected)"]
    plt.close("all")


def test_roundoff_and_order_texts():
    assert order_text(N, 0.3 * N ** -4.0) == " (order 4.00)"
    assert order_text(N, 1e-16 * N ** 2.0) == " (round-off)"  # small and growing
    assert order_text(N, np.full(5, 3e-13)) == " (round-off)"  # flat below 1e-12
    assert order_text(N, [np.nan] * 4 + [1e-3]) == ""  # one point: no order, no "nan"
    # a diverging method (classic SPH's Laplacian on jittered points) keeps its order
    assert order_text(N, 0.1 * N ** 0.7) == " (order -0.70)"
    assert not at_roundoff(N, 0.1 * N ** 0.7)
    # a converging line that reaches 1e-10 is still converging
    assert not at_roundoff(N, 1e-3 * (N / 5.0) ** -4)
    # round-off reached: the last points no longer fall
    assert at_roundoff(N, [1e-5, 1e-7, 3e-10, 2e-10, 4e-10])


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


# ------------------------------------------------------------------ readable axes
def _tick_labels(fig, ax):
    fig.canvas.draw()
    major = [t for t in ax.get_xticklabels() if t.get_text()]
    minor = [t.get_text() for t in ax.xaxis.get_minorticklabels() if t.get_text()]
    return major, minor


@pytest.mark.parametrize("n", [[16, 24], [5, 10, 20, 40, 80], list(range(8, 41, 2))])
def test_err_vs_n_ticks_are_the_swept_values_in_plain_numbers_and_never_overlap(n):
    """With two values of n the default log ticks were 1.6x10^1 ... 2.4x10^1, drawn on top
    of one another; now the ticks are the swept values (plain integers), thinned where
    they would touch, the minor ticks unlabelled."""
    n = np.array(n)
    err = 0.3 * np.array([1.0, 2.0])[:, None] * (n[None, :] / n[0]) ** -4.0
    ds = xr.Dataset({"err_fxx": (("method", "n"), err, {"units": "1", "long_name": "fxx"})},
                    coords={"method": ["lsq", "mado"], "n": n})
    ds.attrs = _attrs("ticks", ["method", "n"], {"dim": 2})
    fig = derivatives_figure_set(ds, "ticks")["ticks_err_vs_N"]
    ax = _panel(fig, "err_fxx")
    major, minor = _tick_labels(fig, ax)
    texts = [t.get_text() for t in major]
    assert minor == [] and texts[0] == str(n[0] ** 2) and texts[-1] == str(n[-1] ** 2)
    assert set(texts) <= {str(v ** 2) for v in n} and all("10" not in t or t.isdigit() for t in texts)
    if len(n) <= 5:
        assert texts == [str(v ** 2) for v in n]  # every value when there is room
    boxes = [t.get_window_extent() for t in major]
    assert all(a.x1 < b.x0 for a, b in zip(boxes, boxes[1:])), texts  # no two labels touch
    plt.close(fig)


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


# ------------------------------------------------------------------ odd materials runs
ODD_SWEEPS = {
    # one method, purely Lagrangian (no reset), only jittered starts, one output time, two seeds
    "lagrangian": ('[sweep]\nseed = [0, 1]\n[params]\nmethod = "mado"\nregularise = "none"\nnoise = 0.2\n'
                   "period = 0.04\noutput_times = [0.5]\n"),
    # a grid and a particle method, no reset case, jittered only, two periods
    "periods": ('[sweep]\nmethod = ["ido", "mado"]\nperiod = [0.02, 0.04]\n[params]\nregularise = "none"\n'
                "noise = 0.2\noutput_times = [0.5, 1.0]\n"),
    # one grid method on the lattice, reset (ignored by it), one time
    "grid": '[sweep]\nn = [6, 8]\n[params]\nmethod = "ido"\nperiod = 0.04\noutput_times = [0.5]\n',
}


@pytest.fixture(scope="module")
def odd_runs(tmp_path_factory):
    from pipeline.runner import run_sweep
    from pipeline.spec import parse_spec

    base = tmp_path_factory.mktemp("odd")
    runs = {}
    for name, body in ODD_SWEEPS.items():
        head = (f'name = "{name}"\nscene = "convection"\n')
        text = head + body.replace("[params]\n", '[params]\nlabel = "disk"\ntime_unit = "period"\npeclet = 100.0\n')
        if "n = [" not in text:
            text = text.replace("[params]\n", "[params]\nn = 6\n")
        run_sweep(parse_spec(text, base / f"{name}.toml"), base / name)
        runs[name] = base / name
    return runs


def _plot(run, monkeypatch=None):
    from typer.testing import CliRunner

    from pipeline.cli import app

    return CliRunner().invoke(app, ["plot", str(run)])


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


def test_times_in_periods_are_labelled_as_periods(odd_runs):
    from pipeline.store import open_summary

    figs = convection_figure_set(open_summary(odd_runs["periods"]), "periods")
    ax, err_ax = figs["periods_nusselt"].axes
    assert ax.get_xlabel() == err_ax.get_xlabel() == "t / P (periods of the reversing flow)"
    assert "profiles at t = 1 P" in figs["periods_profiles"]._suptitle.get_text()
    plt.close("all")


def test_a_figure_that_cannot_be_drawn_is_skipped_with_a_line_and_the_others_are_written(
        odd_runs, monkeypatch, tmp_path):
    import pipeline.plots.convection as conv

    def broken(ds):
        raise RuntimeError("no Nusselt numbers here")

    monkeypatch.setattr(conv, "nusselt_figure", broken)
    res = _plot(odd_runs["lagrangian"])
    assert res.exit_code == 0, res.output
    assert ("skipped lagrangian_nusselt: it could not be drawn from this summary (RuntimeError: no Nusselt "
            "numbers here)") in res.output
    assert "wrote" in res.output and "lagrangian_materials.png" in res.output and "Traceback" not in res.output
    assert plt.get_fignums() == []  # the half-drawn figure was closed too
