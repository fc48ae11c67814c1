"""The figure of a conductivity jump, drawn by ``mmx plot`` from a swept summary."""
from __future__ import annotations

from support.cli import mmx

SPEC = """name = "jump"
scene = "convection"
[sweep]
n = [6, 8]
method = ["fd", "sph"]
[params]
regularise = "none"
peclet = 10.0
period = 0.04
time_unit = "period"
output_times = [0.5]
label = "disk"
conductivity = 10.0
reference_h = 0.08
reference_steps = 500
"""


def test_sweep_and_plot_the_jump(tmp_path):
    spec = tmp_path / "jump.toml"
    spec.write_text(SPEC)
    res = mmx("sweep", spec, "--out", tmp_path / "out")
    assert res.exit_code == 0, res.output
    res = mmx("plot", tmp_path / "out")
    assert res.exit_code == 0, res.output
    assert (tmp_path / "out" / "figures" / "jump_jump.png").stat().st_size > 10_000
    # the top row: the reference, then every method's error with the exact interface
    import xarray as xr

    from pipeline.plots.conductivity import jump_figure

    with xr.open_dataset(tmp_path / "out" / "summary.nc") as ds:
        fig = jump_figure(ds.load())
    titles = [ax.get_title() for ax in fig.axes]
    assert any(t.startswith("reference T") for t in titles)
    assert any(t.startswith("fd: T - T_ref") for t in titles) and any(t.startswith("sph: T - T_ref") for t in titles)
    assert sum(len(ax.lines) for ax in fig.axes if ax.get_title().endswith("at t = 0.5 P, n = 8")) == 1
