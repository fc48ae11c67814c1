"""``mmx bench warm`` (pipeline.bench.warm): the same case twice in one fresh process."""
from __future__ import annotations


def test_warm_case_twice_in_one_fresh_process(tmp_path):
    """The warm benchmark's task through the fresh-process protocol into its CSV: the second
    call of the same case compiles nothing."""
    import csv

    from pipeline.bench import warm
    out = tmp_path / "warm.csv"
    (row,) = warm.run(cases=("2d-lsq-p5-n20",), repeats=1, label="test", out=out)
    assert row["time_compile_2"] == 0.0 and row["time_import"] > 0 and row["err_lap"] < 1e-2
    with open(out, newline="") as fh:
        assert next(csv.reader(fh)) == list(warm.COLUMNS)
