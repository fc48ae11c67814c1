"""Building blocks of the figures (pipeline.plots.common): observed orders, round-off, the
time-against-error front, and a figure that cannot be drawn skipped with a line."""
from __future__ import annotations

import math

import matplotlib.pyplot as plt
import numpy as np
import pytest
import xarray as xr

from pipeline.plots.common import at_roundoff, observed_order, order_text

from support.cli import _plot
from support.figures import N


def test_observed_order_is_least_squares_slope_of_last_points():
    n = np.array([5, 10, 20, 40, 80])
    err = n ** -3.0
    err[0] = 1.0  # pre-asymptotic point outside the last 3
    assert observed_order(n, err, last=3) == pytest.approx(3.0)
    assert math.isnan(observed_order([1, 2], [np.nan, 1.0]))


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


def test_front_figure_draws_one_line_per_method(tmp_path):
    from pipeline.plots.common import front_figure
    ds = xr.Dataset({"err_fxx": (("method", "n"), [[1e-3, 1e-4], [1e-4, np.nan]]),
                     "time_build": (("method", "n"), [[0.1, 0.5], [0.2, 1.0]])},
                    coords={"method": ["lsq", "mado"], "n": [10, 20]},
                    attrs={"swept_keys": '["method", "n"]'})
    fig = front_figure(ds, "err_fxx", "time_build")
    lines = fig.axes[0].get_lines()
    assert [len(line.get_xdata()) for line in lines] == [2, 1]  # the NaN point is left out
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == ["method=lsq", "method=mado"]
