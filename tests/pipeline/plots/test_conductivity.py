"""The figure of a conductivity jump, drawn by ``mmx plot`` from a swept summary."""
from __future__ import annotations

from support.cli import mmx

SPEC = """name = "jump"
scene = "convection"
[sweep]
n = [6, 8]
[params]
method = "fd"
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
