"""Each measurement in a fresh process (pipeline.bench.fresh): a real build measured, and the
worker runs benchmark tasks only."""
from __future__ import annotations

import pytest

from pipeline import peers


def test_one_measurement_in_a_fresh_process():
    """A real (small) build measured in a fresh process, with errors on sin sin."""
    from pipeline.bench.build import Build, Variant
    from pipeline.bench.fresh import measure
    rec = measure(Build(Variant("mado"), n=16, order=4))
    assert rec["n_points"] == 256 and rec["time"] > 0 and 0 < rec["err_fxx"] < 1e-2
    # the k nearest searched inside the fit, and from lists found first: the same operators
    a, b = (measure(Build(Variant("lsq", k=20, lists_first=first), n=16, order=4)) for first in (False, True))
    assert a["mean_neighbors"] == b["mean_neighbors"] == pytest.approx(20, abs=0.5)
    assert a["err_fxx"] == pytest.approx(b["err_fxx"], rel=1e-9)


def test_the_worker_runs_benchmark_tasks_only():
    from pipeline.bench import fresh
    with pytest.raises(TypeError, match="not a benchmark task"):
        fresh.measure(peers.Pycompadre("x", "y", "z"))
    with pytest.raises(SystemExit, match="tasks of pipeline.bench"):
        fresh.main(['{"task": "os:system", "fields": {}, "started": 0}'])
