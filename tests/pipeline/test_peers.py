"""Benchmark plumbing: peak memory, the pycompadre peer, skipping unavailable values, the front figure."""
from __future__ import annotations

import numpy as np
import pytest
import xarray as xr
from typer.testing import CliRunner

from pipeline import peers
from pipeline.cli import app
from pipeline.memory import PeakMemory
from pipeline.cases import run_case
from pipeline.registry import SCENES

runner = CliRunner()

SPEC = """
name = "peer"
scene = "derivatives"
[sweep]
method = {methods}
n = [12, 16]
[params]
noise = 0.2
order = 4
targets = ["fxx", "lap"]
"""


def test_peak_memory_sees_a_block_allocation():
    with PeakMemory() as m:
        a = np.ones(25_000_000)  # 200 MB
        a[::1000] = 2.0
        del a
    if not m.reset_ok:
        pytest.skip("no /proc/self/clear_refs here")
    assert 150 < m.extra_mb < 400, m.extra_mb
    with PeakMemory() as m2:
        np.ones(10)
    assert m2.extra_mb < 50, m2.extra_mb  # the earlier 200 MB peak is not counted again


def test_unavailable_peer_is_skipped_with_a_message(tmp_path, monkeypatch):
    monkeypatch.setattr(peers, "have_pycompadre", lambda: False)
    spec = tmp_path / "s.toml"
    spec.write_text(SPEC.format(methods='["lsq", "pycompadre"]'))
    res = runner.invoke(app, ["sweep", str(spec), "--out", str(tmp_path / "run")])
    assert res.exit_code == 0, res.output
    assert "skipping the cases with method = 'pycompadre'" in res.output
    assert "pip install -e '.[peers]'" in res.output
    ds = xr.open_dataset(tmp_path / "run" / "summary.nc")
    assert list(ds["method"].values) == ["lsq"]
    assert np.all(np.isfinite(ds["err_fxx"].values))
    val = runner.invoke(app, ["validate", str(spec)])
    assert val.exit_code == 0 and "will be skipped" in val.output


def test_only_unavailable_values_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setattr(peers, "have_pycompadre", lambda: False)
    spec = tmp_path / "s.toml"
    spec.write_text(SPEC.format(methods='["pycompadre"]'))
    res = runner.invoke(app, ["sweep", str(spec), "--out", str(tmp_path / "run")])
    assert res.exit_code == 2
    assert "method" in res.output and "pycompadre is not installed" in res.output
    assert "Traceback" not in res.output
    assert not (tmp_path / "run").exists()


@pytest.mark.skipif(not peers.have_pycompadre(), reason="pycompadre (the optional peer) is not installed")
def test_pycompadre_peer_is_exact_on_polynomials_and_matches_lsq():
    scene = SCENES["derivatives"]
    base = {k: p.default for k, p in scene.params.items()}
    case = {**base, "n": 16, "order": 4, "function": "poly:4", "targets": ["fxx", "lap"]}
    pc = run_case("derivatives", {**case, "method": "pycompadre"})
    assert float(pc.err_fxx) < 1e-8 and float(pc.err_lap) < 1e-8
    # same points, order, weight and neighbour lists: errors on a smooth field agree closely
    s = {**case, "function": "sinsin", "order": 5}
    a = run_case("derivatives", {**s, "method": "pycompadre"})
    b = run_case("derivatives", {**s, "method": "lsq"})
    assert 0.5 < float(a.err_lap_interior) / float(b.err_lap_interior) < 2.0


def test_front_figure_draws_one_line_per_method(tmp_path):
    from pipeline.plots.common import front_figure
    ds = xr.Dataset({"err_fxx": (("method", "n"), [[1e-3, 1e-4], [1e-4, np.nan]]),
                     "time_build": (("method", "n"), [[0.1, 0.5], [0.2, 1.0]])},
                    coords={"method": ["lsq", "mado"], "n": [10, 20]},
                    attrs={"swept_keys": '["method", "n"]'})
    fig = front_figure(ds, "err_fxx", "time_build")
    lines = fig.axes[0].get_lines()
    assert [len(line.get_xdata()) for line in lines] == [2, 1]  # the NaN point is left out
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == ["method=lsq", "method=mado"]


@pytest.mark.parametrize("scene, params", [
    ("derivatives", {"method": "lsq", "n": 24}),
    ("convection", {"method": "mado", "n": 8, "peclet": 100.0, "output_times": [0.004]}),
])
def test_profile_categories_do_not_double_count(scene, params):
    from pipeline.bench.profile import profile_case
    got = profile_case(scene, params)
    parts = {k: v for k, v in got.items() if k != "total"}
    assert all(v >= -1e-3 for v in parts.values()), parts  # "other" < 0 would mean nested double counting
    assert abs(sum(parts.values()) - got["total"]) < 1e-9
    assert got["stencils"] > 0
    if scene == "convection":
        assert got["solve"] > 0 and got["advect"] > 0


def test_derivatives_scene_on_the_k_nearest():
    # k > 0: lsq and mado on the k nearest neighbours, the same operators as fit on those lists,
    # and exact on a polynomial of the order
    from mmsph_core import find_neighbors, fit, jitter, lattice
    scene = SCENES["derivatives"]
    base = {k: p.default for k, p in scene.params.items()}
    case = {**base, "n": 20, "order": 4, "k": 20, "targets": ["fxx", "lap"]}
    for method, sampling in (("lsq", "value"), ("mado", "value+gradient")):
        ds = run_case("derivatives", {**case, "method": method})
        assert float(ds.mean_neighbors) == pytest.approx(20, abs=0.5)
        pts = jitter(lattice(20, 2), 0.2, 1 / 20, np.random.default_rng(0))
        op = fit(pts, ["fxx"], 4, sampling, neighbors=find_neighbors(pts, k=20))
        assert float(ds.max_cond) == pytest.approx(op.diagnostics.max_cond, rel=1e-9)
        poly = run_case("derivatives", {**case, "method": method, "function": "poly:4"})
        assert float(poly.err_fxx) < 1e-9 and float(poly.err_lap) < 1e-9
    radius = run_case("derivatives", {**case, "method": "lsq", "k": 0})
    assert float(radius.mean_neighbors) != pytest.approx(20, abs=0.5)  # k = 0 is the radius search


@pytest.mark.skipif(not peers.have_pycompadre(), reason="pycompadre (the optional peer) is not installed")
def test_pycompadre_peer_on_the_k_nearest_matches_lsq():
    scene = SCENES["derivatives"]
    base = {k: p.default for k, p in scene.params.items()}
    s = {**base, "n": 24, "k": 27, "targets": ["fxx", "lap"]}
    a = run_case("derivatives", {**s, "method": "pycompadre"})
    b = run_case("derivatives", {**s, "method": "lsq"})
    assert 0.5 < float(a.err_lap_interior) / float(b.err_lap_interior) < 2.0


@pytest.mark.skipif(not peers.have_pycompadre(), reason="pycompadre (the optional peer) is not installed")
def test_pycompadre_peer_in_3d_is_exact_on_polynomials():
    # the layout check (f_xx column, Laplacian) and the operator work in 3-D too
    scene = SCENES["derivatives"]
    base = {k: p.default for k, p in scene.params.items()}
    case = {**base, "dim": 3, "n": 8, "order": 4, "function": "poly:4", "targets": ["fxx", "lap"]}
    pc = run_case("derivatives", {**case, "method": "pycompadre"})
    assert float(pc.err_fxx) < 1e-8 and float(pc.err_lap) < 1e-8
    assert peers.fxx_column(3) == 4 and peers.fxx_column(2) == 3
    assert "time_compile" in pc.attrs


def test_mmx_bench_is_the_front_door(tmp_path):
    """`mmx bench` lists every benchmark; a bad value is one line and exit 2, nothing written."""
    from typer.testing import CliRunner

    from pipeline.cli import app
    runner = CliRunner()
    res = runner.invoke(app, ["bench", "--help"])
    assert res.exit_code == 0
    for name in ("derivatives", "derivatives3d", "pair", "warm", "core", "reach", "profile", "dask"):
        assert name in res.output
    out = tmp_path / "x.csv"
    res = runner.invoke(app, ["bench", "core", "--repeats", "0", "--out", str(out)])
    assert res.exit_code == 2 and "--repeats" in res.output and not out.exists()
    res = runner.invoke(app, ["bench", "derivatives3d", "--n", "2x", "--repeats", "1", "--out", str(out)])
    assert res.exit_code == 2 and "2x" in res.output and "Traceback" not in res.output and not out.exists()
    for args in (["derivatives", "--methods", "lsq,lsq_q3"], ["warm", "--cases", "3d-nothing"],
                 ["profile", "--cases", "nothing"], ["derivatives3d", "--orders", "7"],
                 ["pair", "--spec", str(tmp_path / "none.toml")], ["pair", "--checkout", str(tmp_path)]):
        res = runner.invoke(app, ["bench", *args, "--repeats", "1", "--out", str(out)])
        assert res.exit_code == 2 and "Traceback" not in res.output and not out.exists(), (args, res.output)
        assert f"mmx bench {args[0]}: error:" in res.output, res.output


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


@pytest.mark.parametrize("label, variant", [
    ("lsq", {"method": "lsq"}),
    ("mado_s3.0", {"method": "mado", "support": 3.0}),
    ("lsq_k27", {"method": "lsq", "k": 27}),
    ("lsq_k27_lists", {"method": "lsq", "k": 27, "lists_first": True}),
    ("pycompadre", {"method": "pycompadre"}),
    ("pycompadre_knn", {"method": "pycompadre", "own_search": True}),
])
def test_a_variant_is_named_by_its_label(label, variant):
    """The label is the CSVs' method column and the --methods spelling: it names one variant."""
    from pipeline.bench.build import Variant
    assert Variant.parse(label) == Variant(**variant) and Variant(**variant).label == label


@pytest.mark.parametrize("label", ["lsq_q3", "lsq_s", "lsq_k0", "lsq_knn", "lsq_s3.0_lists", "fd", "lsqq"])
def test_a_label_that_names_no_variant_is_refused(label):
    from pipeline.bench.build import Variant
    with pytest.raises(ValueError):
        Variant.parse(label)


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


def test_the_benchmarks_build_through_the_method_registry():
    """No benchmark module imports a builder (fit, sph_operators, ...) past get_method(...).build."""
    import ast
    from pathlib import Path

    import pipeline.bench
    builders = {"fit", "sph_operators", "fd_operators", "ido_operators"}
    for path in Path(pipeline.bench.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("mmsph_core"):
                assert not builders & {a.name for a in node.names}, f"{path.name}:{node.lineno}"
            assert not (isinstance(node, ast.Attribute) and node.attr in builders), f"{path.name}:{node.lineno}"


def test_a_peer_that_is_not_installed_is_skipped_and_the_csv_left_alone(tmp_path, monkeypatch):
    monkeypatch.setattr(peers, "have_pycompadre", lambda: False)
    out = tmp_path / "peer.csv"
    out.write_text("stored\n")
    for args in (["derivatives", "--methods", "pycompadre,pycompadre_knn", "--n", "10"],
                 ["derivatives3d", "--methods", "pycompadre_knn", "--n", "6", "--orders", "4"]):
        res = runner.invoke(app, ["bench", *args, "--repeats", "1", "--out", str(out)])
        assert res.exit_code == 0 and "pycompadre is not installed" in res.output, res.output
        assert out.read_text() == "stored\n"
