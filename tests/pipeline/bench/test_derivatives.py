"""``mmx bench derivatives`` (pipeline.bench.derivatives): a peer that is not installed is
skipped and the CSV left alone."""
from __future__ import annotations

from pipeline import peers
from pipeline.cli import app

from support.cli import runner


def test_a_peer_that_is_not_installed_is_skipped_and_the_csv_left_alone(tmp_path, monkeypatch):
    monkeypatch.setattr(peers, "have_pycompadre", lambda: False)
    out = tmp_path / "peer.csv"
    out.write_text("stored\n")
    for args in (["derivatives", "--methods", "pycompadre,pycompadre_knn", "--n", "10"],
                 ["derivatives3d", "--methods", "pycompadre_knn", "--n", "6", "--orders", "4"]):
        res = runner.invoke(app, ["bench", *args, "--repeats", "1", "--out", str(out)])
        assert res.exit_code == 0 and "pycompadre is not installed" in res.output, res.output
        assert out.read_text() == "stored\n"
