"""Figures of the ``derivatives`` scene (pipeline.plots.derivatives): titles, labels, legends and
reference slopes, read from the matplotlib Figures that the figure functions return (no
files), readable ticks, and ``mmx plot`` of a summary file alone."""
from __future__ import annotations

import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
import xarray as xr

from pipeline.plots.derivatives import derivatives_figure_set

from support.cli import mmx
from support.figures import N, _attrs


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


def _fake_derivatives_summary(path: Path) -> Path:
    n = np.array([10, 20, 40, 80])
    h = np.array([1.1, 1.3, 1.6])
    methods = ["lsq", "mado"]
    p = np.array([4.0, 5.0])
    err = 0.3 * h[None, None, :] * n[None, :, None] ** -p[:, None, None]
    ds = xr.Dataset({"err_fxx": (("method", "n", "h"), err, {"units": "1", "long_name": "err"}),
                     "err_lap": (("method", "n", "h"), 2 * err, {"units": "1", "long_name": "err"})},
                    coords={"method": methods, "n": n, "h": h})
    ds.attrs = {"scene": "derivatives", "title": "fake", "spec": "", "description": "fake",
                "swept_keys": json.dumps(["method", "n", "h"]), "fixed_params": json.dumps({"dim": 2})}
    ds.to_netcdf(path)
    return path


def test_plot_derivatives_figures_from_netcdf_alone(tmp_path):
    nc = _fake_derivatives_summary(tmp_path / "fake.nc")
    res = mmx("plot", nc, "--out", tmp_path / "figs")
    assert res.exit_code == 0, res.output
    names = sorted(p.name for p in (tmp_path / "figs").iterdir())
    assert names == ["fake_err_vs_N.pdf", "fake_err_vs_N.png", "fake_err_vs_h.pdf",
                     "fake_err_vs_h.png"]
