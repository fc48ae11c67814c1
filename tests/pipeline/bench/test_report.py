"""The one CSV writer of ``mmx bench`` (pipeline.bench.report): one header, its column order,
rows that do not fit refused."""
from __future__ import annotations

import pytest


def test_the_csv_writer_keeps_one_header_and_its_column_order(tmp_path):
    import csv

    from pipeline.bench.report import write_csv
    out = tmp_path / "sub" / "t.csv"
    cols = ("what", "time", "err")
    write_csv(out, [{"err": 1e-3, "what": "a", "time": 0.5}], cols, append=True)  # keys in any order
    write_csv(out, [{"what": "b", "time": 0.25}], cols, optional=("err",), append=True)
    with open(out, newline="") as fh:
        lines = list(csv.reader(fh))
    assert lines == [["what", "time", "err"], ["a", "0.5", "0.001"], ["b", "0.25", ""]]  # header once
    write_csv(out, [{"what": "c", "time": 1.0, "err": 0.0}], cols)  # without append: replaced
    assert out.read_text().splitlines() == ["what,time,err", "c,1.0,0.0"]
    # appending follows the file's own order when the same columns come in another order
    write_csv(out, [{"what": "d", "time": 2.0, "err": 1.0}], ("err", "what", "time"), append=True)
    assert out.read_text().splitlines()[-1] == "d,2.0,1.0"


@pytest.mark.parametrize("row, columns, message", [
    ({"what": "a", "time": 1.0, "speed": 2.0}, ("what", "time"), "unknown ['speed']"),
    ({"what": "a"}, ("what", "time"), "missing ['time']"),
    ({"what": "a", "time": 1.0, "err": 0.0}, ("what", "time", "err"), "cannot append"),  # the file has no err
])
def test_the_csv_writer_refuses_rows_that_do_not_fit_and_writes_nothing(tmp_path, row, columns, message):
    from pipeline.bench.report import write_csv
    out = tmp_path / "t.csv"
    write_csv(out, [{"what": "x", "time": 0.0}], ("what", "time"))
    before = out.read_text()
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        write_csv(out, [row], columns, append=True)
    assert out.read_text() == before
