"""``mmx bench`` (pipeline.cli_bench): the front door lists every benchmark; bad values exit 2."""
from __future__ import annotations


def test_mmx_bench_is_the_front_door(tmp_path):
    """`mmx bench` lists every benchmark; a bad value is one line and exit 2, nothing written."""
    from typer.testing import CliRunner

    from pipeline.cli import app
    runner = CliRunner()
    res = runner.invoke(app, ["bench", "--help"])
    assert res.exit_code == 0
    for name in ("derivatives", "derivatives3d", "pair", "warm", "core", "reach", "profile", "dask", "convection"):
        assert name in res.output
    out = tmp_path / "x.csv"
    res = runner.invoke(app, ["bench", "core", "--repeats", "0", "--out", str(out)])
    assert res.exit_code == 2 and "--repeats" in res.output and not out.exists()
    res = runner.invoke(app, ["bench", "derivatives3d", "--n", "2x", "--repeats", "1", "--out", str(out)])
    assert res.exit_code == 2 and "2x" in res.output and "Traceback" not in res.output and not out.exists()
    for args in (["derivatives", "--methods", "lsq,lsq_q3"], ["warm", "--cases", "3d-nothing"],
                 ["profile", "--cases", "nothing"], ["derivatives3d", "--orders", "7"],
                 ["convection", "--cases", "u10-defaults,u1000"], ["convection", "--set", "n=3"],
                 ["convection", "--set", "speed=3"], ["convection", "--set", "n"],
                 ["pair", "--spec", str(tmp_path / "none.toml")], ["pair", "--checkout", str(tmp_path)]):
        res = runner.invoke(app, ["bench", *args, "--repeats", "1", "--out", str(out)])
        assert res.exit_code == 2 and "Traceback" not in res.output and not out.exists(), (args, res.output)
        assert f"mmx bench {args[0]}: error:" in res.output, res.output
