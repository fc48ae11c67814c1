"""Figures from stored summaries (pipeline.plots: the dispatch on the scene, where figures go by
default): ``mmx plot`` of the toy scene."""
from __future__ import annotations

from pathlib import Path

from support.cli import mmx, sweep


def test_plot_toy_writes_png_and_pdf(toy_spec, tmp_path):
    sweep(toy_spec, tmp_path / "run")
    res = mmx("plot", tmp_path / "run", "--out", tmp_path / "figs")
    assert res.exit_code == 0, res.output
    names = sorted(p.name for p in (tmp_path / "figs").iterdir())
    assert names == ["toyrun_err_vs_a.pdf", "toyrun_err_vs_a.png"]
    assert (tmp_path / "figs" / "toyrun_err_vs_a.png").read_bytes()[:4] == b"\x89PNG"


def test_plot_default_is_next_to_the_run_not_the_committed_figures(toy_spec, tmp_path,
                                                                   monkeypatch):
    monkeypatch.chdir(tmp_path)  # the checkout, as far as `results/figures` goes
    sweep(toy_spec, tmp_path / "run")
    res = mmx("plot", tmp_path / "run")
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in (tmp_path / "run" / "figures").iterdir()) == [
        "toyrun_err_vs_a.pdf", "toyrun_err_vs_a.png"]
    assert not (tmp_path / "results").exists()
    # a summary file: figures/ in the file's folder
    (tmp_path / "copy").mkdir()
    (tmp_path / "copy" / "s.nc").write_bytes((tmp_path / "run" / "summary.nc").read_bytes())
    res = mmx("plot", tmp_path / "copy" / "s.nc")
    assert res.exit_code == 0, res.output
    assert (tmp_path / "copy" / "figures" / "toyrun_err_vs_a.png").is_file()
    assert not (tmp_path / "results").exists()
    # only an explicit --out writes the committed figures
    res = mmx("plot", tmp_path / "run", "--out", Path("results") / "figures")
    assert res.exit_code == 0, res.output
    assert (tmp_path / "results" / "figures" / "toyrun_err_vs_a.png").is_file()
    assert "results/figures" in mmx("plot", "--help").output.replace("\n", " ")
