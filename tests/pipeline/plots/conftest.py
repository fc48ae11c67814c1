"""The odd materials runs that the figure tests of several modules plot (run once per session)."""
from __future__ import annotations

import pytest

from support.figures import ODD_SWEEPS


@pytest.fixture(scope="session")  # was module-scoped in one file; its tests only read and plot the runs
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
