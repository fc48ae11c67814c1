"""``mmx bench convection`` (pipeline.bench.convection): each side of a case is the scene's
defaults plus what the pair sets; a measurement in a fresh process gives the warm time loop
and the errors, and the particle row the ratio to the grid row of the same repeat."""
from __future__ import annotations

import csv

import numpy as np
import pytest

from pipeline.bench import convection as bench


def test_each_side_is_the_defaults_plus_the_pairs_parameters():
    p = bench._case("u100-reset", "particles")
    g = bench._case("u100-reset", "grid")
    assert (p["method"], p["n"], g["method"], g["n"]) == ("mado", 48, "ido", 32)
    assert p["peclet"] == g["peclet"] == 100.0 and p["dt"] == g["dt"] == 0.0  # the automatic step on both
    lag = bench._case("lagrangian-p0.04", "particles", (("n", 16),))
    assert lag["regularise"] == "none" and lag["period"] == 0.04 and lag["n"] == 16
    with pytest.raises(ValueError, match="unknown convection case"):
        bench.run(cases=("u10-defaults", "nothing"), repeats=1, out=None)


def test_overrides_are_read_as_toml_and_checked_like_a_spec():
    assert bench.overrides(["n=16", "output_times=[0.01, 0.02]", 'method="lsq"']) == {
        "n": 16, "output_times": [0.01, 0.02], "method": "lsq"}
    for bad, words in (("n=2", "n"), ("speed=1", "no parameter 'speed'"), ("n=1x", "not a TOML value"),
                       ("n", "KEY=VALUE"), ('method="madoo"', "Did you mean 'mado'")):
        with pytest.raises(ValueError, match=words):
            bench.overrides([bad])


def test_a_measured_pair_gives_the_ratio_of_the_same_repeat(tmp_path):
    """A small version of the U = 10 case (n = 8, to t = 0.05), one repeat: both sides run,
    their errors are those of the scene, the ratio is the quotient of the two time loops."""
    out = tmp_path / "ratio.csv"
    rows = bench.run(cases=("u10-defaults",), repeats=1, out=out,
                     overrides={"n": 8, "output_times": [0.02, 0.05]})
    assert [r["side"] for r in rows] == ["particles", "grid"]
    p, g = rows
    assert p["time_run"] > 0 and g["time_run"] > 0
    assert p["ratio"] == pytest.approx(p["time_run"] / g["time_run"]) and np.isnan(g["ratio"])
    assert 0 < g["err_T"] < 1e-2 and 0 < p["err_T"] < 1e-1 and g["n_refits"] == 1
    with open(out) as fh:
        assert len(list(csv.DictReader(fh))) == 2
